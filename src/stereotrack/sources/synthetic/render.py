"""pybullet rendering of a Scene from a StereoCamera: colour, metric z-depth and instance ids.

The view and projection matrices are built from the camera intrinsics exactly (OpenGL clip space,
with each renderer's own pixel sampling position, so ``from_fov``'s (w-1)/2 principal point is the centre),
which makes the renders and the ground truth agree to the pixel with ``StereoCamera.project``.
One pybullet client per renderer; TinyRenderer (CPU) everywhere, EGL when it loads and works.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from types import ModuleType
from typing import Any

import cv2
import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.sources.synthetic.meshes import Mesh, box_mesh
from stereotrack.sources.synthetic.scenes import HIDDEN, TABLE_TILE_M, Scene
from stereotrack.sources.synthetic.table import TableLayer
from stereotrack.sources.synthetic.textures import TEXTURES, save_png

RENDERER_ENV = "STEREOTRACK_SYNTH_RENDERER"
"""Environment variable forcing the renderer: ``tiny`` or ``egl`` (default: auto)."""
NEAR_M, FAR_M = 0.02, 6.0
"""Clip planes; the depth buffer is linearised with these."""
LIGHT: dict[str, Any] = {
    "lightDirection": [0.35, 0.55, 1.0],
    "lightColor": [1.0, 1.0, 1.0],
    "lightAmbientCoeff": 0.55,
    "lightDiffuseCoeff": 0.55,
    "lightSpecularCoeff": 0.35,
}
"""TinyRenderer lighting: a sun from above-behind-right, strong ambient (an indoor lab)."""

_OBJ_BITS = (1 << 24) - 1  # pybullet packs (link + 1) << 24 | object id into segmentation values


@contextmanager
def quiet_stdout(fds: tuple[int, ...] = (1,)) -> Iterator[None]:
    """Silence C-level prints on ``fds`` (pybullet's build banner goes to fd 2, EGL's GL strings to fd 1)
    so --json stays clean and a scene starts without noise."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(fd) for fd in fds]
    except (OSError, ValueError):  # no real stdout (embedded interpreters): nothing to silence
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    for fd in fds:
        os.dup2(devnull, fd)
    try:
        yield
    finally:
        _libc_fflush()  # C stdio buffers what pybullet printf()s: drop it while the fds are still /dev/null
        for fd, old in zip(fds, saved, strict=True):
            os.dup2(old, fd)
            os.close(old)
        os.close(devnull)


def _libc_fflush() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # not glibc-like: at worst a banner leaks to stdout
        pass


def pybullet() -> ModuleType:
    """Import pybullet lazily (optional dependency: the ``sim`` extra), without its stdout banner."""
    try:
        with quiet_stdout((1, 2)):
            import pybullet as p
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(
            "synthetic scenes need pybullet: pip install 'stereotrack[sim]' (or pip install pybullet)"
        ) from err
    return p


# ---- renderer selection ---------------------------------------------------------------------------------
_EGL_PROBE = r"""
import os, sys
os.dup2(2, 1)  # the plugin prints GL_RENDERER etc. on stdout: the caller reads them from stderr
import pkgutil, pybullet as p
c = p.connect(p.DIRECT)
egl = pkgutil.get_loader("eglRenderer")
if egl is None or p.loadPlugin(egl.get_filename(), "_eglRendererPlugin", physicsClientId=c) < 0:
    sys.exit(3)
v = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.1, 0.1, 0.1], physicsClientId=c)
b = p.createMultiBody(0, baseVisualShapeIndex=v, physicsClientId=c)
view = p.computeViewMatrix([0, 0, 1], [0, 0, 0], [0, 1, 0], physicsClientId=c)
proj = p.computeProjectionMatrixFOV(60, 1, 0.05, 3, physicsClientId=c)
img = p.getCameraImage(32, 32, view, proj, renderer=p.ER_BULLET_HARDWARE_OPENGL, physicsClientId=c)
seg = list(img[4]) if not hasattr(img[4], "ravel") else img[4].ravel().tolist()
sys.stderr.write("EGL_OK\n" if seg[16 * 32 + 16] == b and seg[0] == -1 else "EGL_BAD\n")
"""


@lru_cache(maxsize=1)
def _probe_egl(timeout_s: float = 30.0) -> tuple[bool, bool]:
    """(works, hardware): run the probe in a subprocess with a timeout.

    On machines without a usable GL driver the plugin can hang or crash the process, which must
    never happen to the caller.
    """
    try:
        res = subprocess.run(
            [sys.executable, "-c", _EGL_PROBE], capture_output=True, text=True, timeout=timeout_s, check=False
        )
    except (subprocess.TimeoutExpired, OSError):
        return False, False
    works = res.returncode == 0 and "EGL_OK" in res.stderr
    software = any(name in res.stderr.lower() for name in ("llvmpipe", "softpipe", "swrast", "lavapipe"))
    return works, works and not software


def egl_works() -> bool:
    """Whether pybullet's EGL plugin loads and renders a probe scene correctly (GPU or Mesa software)."""
    return _probe_egl()[0]


def egl_is_hardware() -> bool:
    """Whether EGL works on a real GPU (not Mesa's llvmpipe, which is slower here than TinyRenderer)."""
    return _probe_egl()[1]


def resolve_renderer(requested: str = "auto") -> str:
    """``tiny`` or ``egl``: an explicit request wins, then $STEREOTRACK_SYNTH_RENDERER, then auto-detection
    (EGL when it works on a GPU, else TinyRenderer)."""
    choice = requested.lower()
    if choice == "auto":
        choice = os.environ.get(RENDERER_ENV, "auto").strip().lower() or "auto"
    if choice not in ("auto", "tiny", "egl"):
        raise ValueError(
            f"renderer must be 'auto', 'tiny' or 'egl' (also via ${RENDERER_ENV}), got {choice!r}"
        )
    if choice == "egl" and not egl_works():
        raise RuntimeError(
            f"the EGL renderer was requested (renderer='egl' or ${RENDERER_ENV}=egl) but pybullet's EGL plugin "
            "does not load or render here; use 'tiny' (CPU TinyRenderer)"
        )
    if choice == "auto":
        # EGL on Mesa's software rasteriser works but renders this scene ~1.4x slower than TinyRenderer
        # on 2 cores (measured: 34.8 s vs 24.1 s for fruit-1, 20 frames), so auto takes it on a GPU only.
        choice = "egl" if egl_is_hardware() else "tiny"
    return choice


# ---- camera matrices ----------------------------------------------------------------------------------
_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV optical frame -> OpenGL camera (y up, z back)


def view_matrix(T_world_cam: np.ndarray) -> list[float]:
    """pybullet view matrix (column-major) of a camera with OpenCV-frame pose T_world_cam."""
    view = np.linalg.inv(np.asarray(T_world_cam, dtype=np.float64) @ _GL_FROM_CV)
    return view.T.ravel().tolist()


# Where each renderer samples pixel (i, row r), as offsets (x, y) added to (cx, cy) below. OpenGL (EGL)
# samples pixel centres; TinyRenderer samples integer window coordinates (x = i, y_up = H - 1 - r),
# measured with a fronto-parallel face in tests/sources/test_synthetic.py.
_SAMPLE_OFFSET = {"egl": (0.5, 0.5), "tiny": (0.0, 1.0)}


def projection_matrix(
    camera: StereoCamera, near: float = NEAR_M, far: float = FAR_M, renderer: str = "tiny"
) -> list[float]:
    """OpenGL projection (column-major) reproducing ``camera``'s pinhole exactly for ``renderer``.

    Rows count downwards (pybullet returns the top row first); with the renderer's sampling offset,
    pixel (u, v) of the image shows what ``StereoCamera.project`` maps to (u, v).
    """
    ox, oy = _SAMPLE_OFFSET[renderer]
    w, h = camera.width, camera.height
    P = np.zeros((4, 4))
    P[0, 0] = 2 * camera.fx / w
    P[0, 2] = 1 - 2 * (camera.cx + ox) / w
    P[1, 1] = 2 * camera.fy / h
    P[1, 2] = 2 * (camera.cy + oy) / h - 1
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2 * far * near / (far - near)
    P[3, 2] = -1.0
    return P.T.ravel().tolist()


def linearize_depth(buffer: np.ndarray, near: float = NEAR_M, far: float = FAR_M) -> np.ndarray:
    """OpenGL depth buffer in [0, 1] -> z-depth along the optical axis, metres (float32)."""
    d = np.asarray(buffer, dtype=np.float64)
    return (far * near / (far - (far - near) * d)).astype(np.float32)


def right_pose(T_world_cam: np.ndarray, baseline_m: float) -> np.ndarray:
    """The right camera: the left one translated by +baseline along its own x axis (exactly rectified)."""
    shift = np.eye(4)
    shift[0, 3] = baseline_m
    return np.asarray(T_world_cam, dtype=np.float64) @ shift


def _quat_z(yaw: float) -> list[float]:
    return [0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))]


@dataclass(frozen=True, eq=False)
class Render:
    """One rendered view."""

    rgb: np.ndarray
    """(H, W, 3) uint8."""
    depth: np.ndarray
    """(H, W) float32 z-depth, NaN where no surface (beyond the table)."""
    ids: np.ndarray
    """(H, W) uint16 scene object ids (1-based index into Scene.objects), 0 = table/background."""


TMP_PREFIX = "stereotrack-synth-"
"""Temporary folders for generated meshes/textures: ``stereotrack-synth-<pid>-<random>``."""


def remove_stale_tmp_dirs(tmp: str | None = None) -> list[Path]:
    """Delete the temporary folders of synth processes that died without cleaning up (SIGKILL).

    A folder is stale when the pid in its name is no longer running; folders from versions that
    did not put the pid in the name are removed once a day old. Returns the folders removed.
    """
    import shutil
    import time

    removed = []
    for path in Path(tmp or tempfile.gettempdir()).glob(TMP_PREFIX + "*"):
        pid_text = path.name[len(TMP_PREFIX) :].split("-", 1)[0]
        try:
            if pid_text.isdigit():
                try:
                    os.kill(int(pid_text), 0)
                    continue  # alive (or not ours to judge)
                except ProcessLookupError:
                    pass
                except PermissionError:
                    continue
            elif time.time() - path.stat().st_mtime < 86400:
                continue
            if path.is_dir() and not path.is_symlink() and path.stat().st_uid == os.getuid():
                shutil.rmtree(path, ignore_errors=True)
                removed.append(path)
        except OSError:
            continue
    return removed


class SceneRenderer:
    """Builds a Scene in its own pybullet DIRECT client and renders views of it."""

    def __init__(
        self, scene: Scene, renderer: str = "tiny", shadows: bool = False, pybullet_table: bool = False
    ) -> None:
        if renderer not in ("tiny", "egl"):
            raise ValueError(f"renderer must be 'tiny' or 'egl' (resolve 'auto' first), got {renderer!r}")
        self.p = pybullet()
        self.scene = scene
        self.renderer = renderer
        self.shadows = shadows
        self.pybullet_table = pybullet_table
        remove_stale_tmp_dirs()
        self._tmp = tempfile.TemporaryDirectory(prefix=f"{TMP_PREFIX}{os.getpid()}-")
        self._textures: dict[tuple, int] = {}
        self._n_meshes = 0
        self.client = self.p.connect(self.p.DIRECT)
        try:
            if renderer == "egl":
                self._load_egl()
            self._build()
        except BaseException:
            self.close()
            raise

    # ---- construction ---------------------------------------------------------------------------------
    def _load_egl(self) -> None:
        import importlib.util

        egl = importlib.util.find_spec("eglRenderer")  # pybullet's docs: pkgutil.get_loader (gone in 3.14)
        with quiet_stdout():
            ok = (
                egl is not None
                and egl.origin is not None
                and self.p.loadPlugin(egl.origin, "_eglRendererPlugin", physicsClientId=self.client)
            )
        if not ok or ok < 0:
            raise RuntimeError("pybullet's EGL plugin failed to load; set STEREOTRACK_SYNTH_RENDERER=tiny")

    def _texture(self, name: str, args: dict) -> int:
        key = (name, tuple(sorted((k, str(v)) for k, v in args.items())))
        if key not in self._textures:
            kwargs = dict(args)
            rng = np.random.default_rng(int(kwargs.pop("seed", 0)))
            img = TEXTURES[name](rng, **kwargs)
            path = save_png(img, Path(self._tmp.name) / f"tex{len(self._textures):03d}.png")
            self._textures[key] = self.p.loadTexture(str(path), physicsClientId=self.client)
        return self._textures[key]

    def _visual(self, mesh: Mesh) -> int:
        path = mesh.write_obj(Path(self._tmp.name) / f"mesh{self._n_meshes:03d}.obj")
        self._n_meshes += 1
        vid = self.p.createVisualShape(self.p.GEOM_MESH, fileName=str(path), physicsClientId=self.client)
        if vid < 0:
            raise RuntimeError("pybullet could not create a visual shape from a generated mesh")
        return vid

    def _build(self) -> None:
        p, c = self.p, self.client
        table_tex = TEXTURES[self.scene.table_texture](np.random.default_rng(self.scene.table_seed))
        self.table = TableLayer(
            table_tex,
            TABLE_TILE_M,
            self.scene.table_size[:2],
            np.array(LIGHT["lightDirection"]),
            LIGHT["lightAmbientCoeff"],
            LIGHT["lightDiffuseCoeff"],
        )
        tid = -1
        if self.pybullet_table:  # validation only: the same table drawn by pybullet
            table = box_mesh(self.scene.table_size, texels_per_m=1 / TABLE_TILE_M)
            tid = p.createMultiBody(
                0,
                baseVisualShapeIndex=self._visual(table),
                basePosition=[0, 0, -self.scene.table_size[2] / 2],
                physicsClientId=c,
            )
            path = save_png(table_tex, Path(self._tmp.name) / "table.png")
            p.changeVisualShape(
                tid,
                -1,
                textureUniqueId=p.loadTexture(str(path), physicsClientId=c),
                rgbaColor=[1, 1, 1, 1],
                specularColor=[0.0] * 3,
                physicsClientId=c,
            )
        self.bodies: list[int] = []
        self.translucent: dict[tuple[int, int], float] = {}  # (body, link) -> alpha
        for obj in self.scene.objects:
            shapes = [self._visual(part.mesh) for part in obj.parts]
            n = len(shapes) - 1
            body = p.createMultiBody(
                baseMass=0,
                baseVisualShapeIndex=shapes[0],
                basePosition=obj.position_at(0).tolist() if obj.path is None else HIDDEN.tolist(),
                baseOrientation=_quat_z(obj.yaw),
                linkMasses=[0] * n,
                linkCollisionShapeIndices=[-1] * n,
                linkVisualShapeIndices=shapes[1:],
                linkPositions=[[0, 0, 0]] * n,
                linkOrientations=[[0, 0, 0, 1]] * n,
                linkInertialFramePositions=[[0, 0, 0]] * n,
                linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
                linkParentIndices=[0] * n,
                linkJointTypes=[p.JOINT_FIXED] * n,
                linkJointAxis=[[0, 0, 1]] * n,
                physicsClientId=c,
            )
            for link, part in zip(range(-1, n), obj.parts, strict=True):
                p.changeVisualShape(
                    body,
                    link,
                    textureUniqueId=self._texture(part.texture, part.texture_args),
                    rgbaColor=[1, 1, 1, 1],
                    specularColor=[part.specular] * 3,
                    physicsClientId=c,
                )
                if part.alpha < 1.0:
                    self.translucent[(body, link)] = part.alpha
            self.bodies.append(body)
        self._id_lut = np.zeros(max([*self.bodies, tid]) + 2, dtype=np.uint16)
        for k, body in enumerate(self.bodies):
            self._id_lut[body + 1] = k + 1  # +1 shifts pybullet's -1 background to index 0

    # ---- per frame --------------------------------------------------------------------------------
    def set_frame(self, frame: int) -> None:
        """Move the scene's moving objects to their frame-``frame`` positions."""
        for obj, body in zip(self.scene.objects, self.bodies, strict=True):
            if obj.path is not None:
                self.p.resetBasePositionAndOrientation(
                    body, obj.path[frame].tolist(), _quat_z(obj.yaw), physicsClientId=self.client
                )

    def _raw(
        self, camera: StereoCamera, T_world_cam: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = self.p
        kwargs = dict(LIGHT) if self.renderer == "tiny" else {}
        with quiet_stdout() if self.renderer == "egl" else nullcontext():
            _, _, rgba, depth, seg = p.getCameraImage(
                camera.width,
                camera.height,
                view_matrix(T_world_cam),
                projection_matrix(camera, renderer=self.renderer),
                shadow=int(self.shadows),
                renderer=p.ER_TINY_RENDERER if self.renderer == "tiny" else p.ER_BULLET_HARDWARE_OPENGL,
                flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
                physicsClientId=self.client,
                **kwargs,
            )
        h, w = camera.height, camera.width
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[..., :3]
        return (
            rgb,
            np.asarray(depth, dtype=np.float32).reshape(h, w),
            np.asarray(seg, dtype=np.int64).reshape(h, w),
        )

    def render(self, camera: StereoCamera, T_world_cam: np.ndarray, supersample: int = 1) -> Render:
        """Render one view at ``supersample`` x the camera's size (all outputs at that size).

        Translucent parts are alpha-composited over what lies behind them. The table layer is computed
        at the camera's own size (mip-mapped, so already anti-aliased) and upsampled, 4x cheaper than
        computing it at the supersampled size.
        """
        base = camera
        if supersample > 1:
            camera = camera.resized(camera.width * supersample, camera.height * supersample)
        rgb, buf, seg = self._raw(camera, T_world_cam)
        body = np.where(seg >= 0, seg & _OBJ_BITS, -1)
        ids = self._id_lut[body + 1]
        depth = linearize_depth(buf)
        depth[seg < 0] = np.nan
        if not self.pybullet_table:
            rgb, depth = self._with_table(base, camera, T_world_cam, rgb, depth, seg < 0)
        if self.translucent:
            rgb = self._composite(camera, T_world_cam, rgb, seg)
        return Render(rgb, depth, ids)

    def _with_table(
        self,
        table_camera: StereoCamera,
        camera: StereoCamera,
        T_world_cam: np.ndarray,
        rgb: np.ndarray,
        depth: np.ndarray,
        empty: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Fill the pixels no object covers with the analytic table (and NaN depth beyond it)."""
        table_rgb, table_depth = self.table.render(table_camera, T_world_cam)
        table_u8 = np.clip(np.rint(table_rgb), 0, 255).astype(np.uint8)
        if table_camera.size != camera.size:  # supersampled: pixel-centre aligned upsampling
            table_u8 = cv2.resize(table_u8, camera.size, interpolation=cv2.INTER_LINEAR)
            table_depth = cv2.resize(table_depth, camera.size, interpolation=cv2.INTER_LINEAR)
        return np.where(empty[..., None], table_u8, rgb), np.where(empty, table_depth, depth)

    def _composite(
        self, camera: StereoCamera, T_world_cam: np.ndarray, rgb: np.ndarray, seg: np.ndarray
    ) -> np.ndarray:
        """Blend translucent surfaces over a render of the scene without them (cropped to where they are)."""
        link = np.where(seg >= 0, (seg >> 24) - 1, -2)
        body = np.where(seg >= 0, seg & _OBJ_BITS, -1)
        alpha = np.ones(seg.shape, dtype=np.float32)
        for (b, lk), part_alpha in self.translucent.items():
            alpha[(body == b) & (link == lk)] = part_alpha
        clear = alpha < 1.0
        if not clear.any():
            return rgb
        ys, xs = np.nonzero(clear)
        x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
        # Render the background only inside the bounding box: a crop is the same pinhole with the
        # principal point shifted, so it lines up with the full render to the pixel.
        crop = StereoCamera(
            camera.fx, camera.fy, camera.cx - x0, camera.cy - y0, camera.baseline_m, x1 - x0, y1 - y0
        )
        hidden = sorted({b for b, _ in self.translucent})
        saved = {b: self.p.getBasePositionAndOrientation(b, physicsClientId=self.client) for b in hidden}
        for b in hidden:
            self.p.resetBasePositionAndOrientation(
                b, HIDDEN.tolist(), [0, 0, 0, 1], physicsClientId=self.client
            )
        try:
            behind, _, behind_seg = self._raw(crop, T_world_cam)
            if not self.pybullet_table:
                empty = np.zeros(behind_seg.shape, np.float32)
                behind, _ = self._with_table(crop, crop, T_world_cam, behind, empty, behind_seg < 0)
        finally:
            for b, (pos, orn) in saved.items():
                self.p.resetBasePositionAndOrientation(b, pos, orn, physicsClientId=self.client)
        a = alpha[y0:y1, x0:x1]
        # Fresnel-like rim: plastic looks more opaque (and brighter) where it is seen at grazing angles.
        inside = clear[y0:y1, x0:x1].astype(np.uint8)
        rim = np.exp(-cv2.distanceTransform(inside, cv2.DIST_L2, 3) / (0.012 * camera.fx))
        a = np.where(inside > 0, a + (1 - a) * 0.6 * rim, a)[..., None]
        front = rgb[y0:y1, x0:x1].astype(np.float32)
        tint = np.array([0.93, 0.96, 1.0], dtype=np.float32)  # PET absorbs a little red
        mixed = a * front + (1 - a) * behind.astype(np.float32) * tint
        out = rgb.copy()
        out[y0:y1, x0:x1] = np.clip(np.rint(mixed), 0, 255).astype(np.uint8)
        return out

    def close(self) -> None:
        if getattr(self, "client", None) is not None and self.client >= 0:
            try:
                with quiet_stdout():
                    self.p.disconnect(physicsClientId=self.client)
            except Exception:  # already disconnected
                pass
            self.client = -1
        self._tmp.cleanup()
