"""rerun-sdk viewer sink: a live viewer, a gRPC server for remote viewers, or an .rrd file.

Modes (``--viewer rerun``, ``rerun+serve``, ``rerun:FILE.rrd``): ``spawn`` starts a native viewer
bound to 127.0.0.1 (rerun's own spawn listens on every interface, unauthenticated); on a machine
without a display, or when the viewer exits at start, the sink says so once and writes the
``fallback`` .rrd instead (open it later with ``rerun FILE.rrd``), so no frame is lost. ``serve`` runs
rerun's gRPC proxy on ``host:port`` (127.0.0.1 unless the user names another host) for viewers that
connect with ``rerun --connect rerun+http://HOST:PORT/proxy``. ``save`` writes the .rrd only.

Entity layout (OpenCV optical frame, RDF): ``world/camera`` pinhole logged once,
``world/camera/image`` (left RGB), ``.../depth``, ``.../segmentation``; ``world/objects/<id>``
point clouds and ``world/centroids``; with 3-D tracks ``world/boxes3d`` (oriented boxes) and
``world/velocity`` (arrows: 0.5 s of motion); timeline ``frame`` (sequence) and ``time`` (seconds).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from types import ModuleType

import numpy as np

from stereotrack.frame import FrameResult
from stereotrack.registry import register
from stereotrack.safe_io import require_parent
from stereotrack.sinks.video import colour_of


def _require_rerun() -> ModuleType:
    try:
        import rerun as rr
    except ImportError as err:
        raise ImportError("the rerun viewer needs rerun-sdk: pip install 'stereotrack[viewer]'") from err
    return rr


VIEWER_MODES = ("spawn", "serve", "save")


def parse_viewer(spec: str) -> tuple[str, str | None]:
    """``rerun`` -> (spawn, None); ``rerun+serve`` -> (serve, None); ``rerun:FILE.rrd`` -> (save, FILE.rrd)."""
    if spec == "rerun":
        return "spawn", None
    if spec == "rerun+serve":
        return "serve", None
    if spec.startswith("rerun:") and spec[len("rerun:") :]:
        return "save", spec[len("rerun:") :]
    raise ValueError(
        f"viewer {spec!r}: use rerun (a local viewer), rerun+serve (localhost server) or rerun:FILE.rrd"
    )


def has_display() -> bool:
    """A native window can open: always on macOS/Windows; on Linux/BSD only with X11 or Wayland."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


@register("sink", "rerun", help="rerun viewer / .rrd log")
class RerunSink:
    """Logs every FrameResult to rerun (see the module docstring for the modes).

    ``save`` alone (the old form) writes that .rrd; ``spawn=False`` without ``save`` only buffers.
    """

    def __init__(
        self,
        save: str | Path | None = None,
        spawn: bool = True,
        max_points: int = 20000,
        *,
        mode: str | None = None,
        host: str = "127.0.0.1",
        port: int = 9876,
        fallback: str | Path | None = None,
        start_timeout_s: float = 1.0,
    ) -> None:
        self.rr = _require_rerun()
        if mode is None:
            mode = "save" if save is not None else ("spawn" if spawn else "buffer")
        if mode not in (*VIEWER_MODES, "buffer"):
            raise ValueError(f"rerun sink mode {mode!r}: choose one of {list(VIEWER_MODES)}")
        self.max_points = max_points
        self._camera_logged = False
        self._process: subprocess.Popen[bytes] | None = None
        self.rr.init("stereotrack", spawn=False)
        self.mode = mode
        self.url: str | None = None
        self.path: Path | None = None
        if mode == "spawn":
            reason = self._start_viewer(["--expect-data-soon"], host, port, start_timeout_s)
            if reason is not None:
                path = Path(fallback if fallback is not None else "stereotrack.rrd")
                warnings.warn(
                    f"--viewer rerun: {reason}; writing the viewer log to {path} instead "
                    f"(open it with `rerun {path}`, or use --viewer rerun+serve)",
                    stacklevel=2,
                )
                self.mode, save = "save", path
        elif mode == "serve":
            reason = self._start_viewer(["--serve-grpc"], host, port, start_timeout_s)
            if reason is not None:
                raise OSError(f"--viewer rerun+serve: {reason}")
            print(
                f"rerun server on {self.url}: connect a viewer with `rerun --connect {self.url}`",
                file=sys.stderr,
            )
        if self.mode == "save":
            if save is None:
                raise ValueError("rerun sink mode 'save' needs a file path")
            self.path = Path(save)
            require_parent(self.path, "the rerun log")
            self.rr.save(str(self.path))

    def _start_viewer(self, args: list[str], host: str, port: int, timeout_s: float) -> str | None:
        """Start ``rerun ARGS --bind host --port port`` and connect; the reason when it cannot run."""
        if "--serve-grpc" not in args and not has_display():
            return "no display (DISPLAY / WAYLAND_DISPLAY unset)"
        exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
        if not Path(exe).exists():
            return "the rerun viewer executable is not installed (pip install 'stereotrack[viewer]')"
        # stderr to a file, not a pipe: a long-lived viewer would block on a full pipe nobody reads.
        log = tempfile.TemporaryFile()  # noqa: SIM115 - kept open for the viewer's lifetime
        self._process = subprocess.Popen(
            [exe, *args, "--bind", host, "--port", str(port)],
            stdout=subprocess.DEVNULL,
            stderr=log,
            env={**os.environ, "RERUN_ANALYTICS": "0"},
        )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._process.poll() is not None:
                log.seek(0)
                err = log.read().decode(errors="replace")
                last = [line for line in err.strip().splitlines() if line.strip()]
                self._process = None
                return f"the viewer exited at start ({last[-1].strip() if last else 'no message'})"
            time.sleep(0.05)
        shown = f"[{host}]" if ":" in host else host
        self.url = f"rerun+http://{shown}:{port}/proxy"
        self.rr.connect_grpc(self.url)
        return None

    def _set_time(self, result: FrameResult) -> None:
        rr = self.rr
        if hasattr(rr, "set_time"):
            rr.set_time("frame", sequence=int(result.index))
            rr.set_time("time", duration=float(result.timestamp))
        else:  # rerun < 0.23
            rr.set_time_sequence("frame", int(result.index))
            rr.set_time_seconds("time", float(result.timestamp))

    def write(self, result: FrameResult) -> None:
        rr = self.rr
        frame = result.frame
        self._set_time(result)
        if frame is not None:
            cam = frame.camera
            if not self._camera_logged:
                rr.log(
                    "world/camera",
                    rr.Pinhole(image_from_camera=cam.K, resolution=[cam.width, cam.height]),
                    static=True,
                )
                rr.log("world", rr.ViewCoordinates.RDF, static=True)
                self._camera_logged = True
            rr.log("world/camera/image", rr.Image(frame.left))
        if result.depth is not None:
            rr.log("world/camera/depth", rr.DepthImage(np.nan_to_num(result.depth, nan=0.0), meter=1.0))
        if result.masks is not None:
            rr.log("world/camera/segmentation", rr.SegmentationImage(result.instance_map()))
        if result.depth is not None and result.masks is not None and frame is not None:
            rng = np.random.default_rng(0)
            for obj_id, mask in zip(result.ids, result.masks, strict=True):
                pts = frame.camera.backproject(result.depth, mask)
                if len(pts) > self.max_points:
                    pts = pts[rng.choice(len(pts), self.max_points, replace=False)]
                rr.log(
                    f"world/objects/{int(obj_id)}", rr.Points3D(pts, colors=colour_of(obj_id), radii=0.002)
                )
        if result.centroids_m is not None and len(result):
            ok = np.isfinite(result.centroids_m).all(axis=1)
            rr.log(
                "world/centroids",
                rr.Points3D(
                    result.centroids_m[ok],
                    colors=[colour_of(i) for i in result.ids[ok]],
                    labels=[
                        f"{i} {lab}" for i, lab, k in zip(result.ids, result.labels, ok, strict=True) if k
                    ],
                    radii=0.01,
                ),
            )

        self._log_objects3d(result)

    def _log_objects3d(self, result: FrameResult) -> None:
        """Oriented boxes and velocity arrows (0.5 s of motion) of the 3-D tracks (stereotrack.objects3d)."""
        rr, f3 = self.rr, getattr(result, "objects3d", None)
        if f3 is None:
            return
        rows = [r for r, b in enumerate(f3.boxes) if b is not None]
        if rows:
            rr.log(
                "world/boxes3d",
                rr.Boxes3D(
                    centers=[f3.boxes[r].center_m for r in rows],
                    half_sizes=[f3.boxes[r].size_m / 2 for r in rows],
                    quaternions=[rr.Quaternion(xyzw=f3.boxes[r].quaternion_xyzw()) for r in rows],
                    colors=[colour_of(f3.ids[r]) for r in rows],
                    labels=[str(int(f3.ids[r])) for r in rows],
                ),
            )
        st = f3.states
        ok = np.isfinite(st.position_m).all(axis=1) & np.isfinite(st.velocity_mps).all(axis=1)
        if ok.any():
            rr.log(
                "world/velocity",
                rr.Arrows3D(
                    origins=st.position_m[ok], vectors=0.5 * st.velocity_mps[ok],
                    colors=[colour_of(i) for i in f3.ids[ok]],
                ),
            )  # fmt: skip

    def close(self) -> None:
        if hasattr(self.rr, "disconnect"):
            self.rr.disconnect()
        if self._process is not None and self.mode == "serve":
            self._process.terminate()  # the proxy exists for this run only; a spawned viewer stays open
            self._process.wait(timeout=5)
            self._process = None
