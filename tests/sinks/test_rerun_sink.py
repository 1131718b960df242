from pathlib import Path

import pytest

from pipeline_helpers import CAM, ReplayTracker, textured_frame
from stereotrack.depth import GroundTruthDepth
from stereotrack.pipeline import Pipeline, PipelineConfig
from stereotrack.prompt import Prompt
from stereotrack.sinks.rerun_sink import RerunSink

rr = pytest.importorskip("rerun")


class ListSource:
    is_live = False

    def __init__(self, frames):
        self.camera, self.frames = CAM, frames

    def __iter__(self):
        return iter(self.frames)

    def close(self) -> None:
        pass


def test_rrd_file_holds_images_segmentation_and_objects(tmp_path) -> None:
    path = tmp_path / "run.rrd"
    _run_into(RerunSink(save=path), 3)
    chunk_reader = pytest.importorskip("rerun.chunk", reason="reading .rrd files needs rerun-sdk >= 0.40")
    chunks = list(chunk_reader.RrdReader(path).stream())
    entities = {str(c.entity_path) for c in chunks}
    expected = {"/world/camera", "/world/camera/image", "/world/camera/depth", "/world/camera/segmentation"}
    assert expected | {"/world/objects/1", "/world/centroids"} <= entities
    # the pinhole is logged once (static), the images once per frame on the 'frame' timeline
    camera = [c for c in chunks if str(c.entity_path) == "/world/camera"]
    assert all(c.is_static for c in camera)
    images = [c for c in chunks if str(c.entity_path) == "/world/camera/image"]
    assert sum(c.num_rows for c in images) == 3 and "frame" in images[0].timeline_names


def _frames_in(path) -> int:
    chunk_reader = pytest.importorskip("rerun.chunk", reason="reading .rrd files needs rerun-sdk >= 0.40")
    chunks = list(chunk_reader.RrdReader(path).stream())
    return sum(c.num_rows for c in chunks if str(c.entity_path) == "/world/camera/image")


def _run_into(sink: RerunSink, n: int = 3) -> None:
    frames = [textured_frame(i) for i in range(n)]
    config = PipelineConfig(prompts=(Prompt(1, box=(50, 40, 80, 70), label="box"),))
    with Pipeline(
        config,
        source=ListSource(frames),
        tracker=ReplayTracker(frames),
        depth=GroundTruthDepth(),
        sinks=[sink],
    ) as p:
        assert len(list(p)) == n
    rr.disconnect()


def test_viewer_without_display_falls_back_to_rrd(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("stereotrack.sinks.rerun_sink.sys.platform", "linux")
    with pytest.warns(UserWarning, match=r"no display .* writing the viewer log to .*viewer\.rrd"):
        sink = RerunSink(mode="spawn", fallback=tmp_path / "viewer.rrd")
    assert sink.mode == "save" and sink._process is None
    _run_into(sink)
    assert _frames_in(tmp_path / "viewer.rrd") == 3  # every frame kept


@pytest.mark.slow
def test_viewer_that_dies_at_start_falls_back_to_rrd(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A DISPLAY that names no X server: the real viewer exits at once; its reason is reported."""
    monkeypatch.setenv("DISPLAY", ":97")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.warns(UserWarning, match=r"the viewer exited at start"):
        sink = RerunSink(mode="spawn", fallback=tmp_path / "viewer.rrd", port=_free_port(), start_timeout_s=5)
    _run_into(sink)
    assert _frames_in(tmp_path / "viewer.rrd") == 3


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening_addresses(port: int) -> set[str]:
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.rsplit(":", 1)
            if state == "0A" and int(p, 16) == port:
                out.add(addr)
    return out


@pytest.mark.slow
def test_serve_binds_localhost_only(tmp_path) -> None:
    port = _free_port()
    sink = RerunSink(mode="serve", port=port, start_timeout_s=3)
    try:
        assert sink.url == f"rerun+http://127.0.0.1:{port}/proxy"
        assert _listening_addresses(port) == {"0100007F"}  # 127.0.0.1, not 0.0.0.0
        _run_into(sink, 2)
    finally:
        sink.close()
    assert sink._process is None


def test_viewer_specs() -> None:
    from stereotrack.sinks.rerun_sink import parse_viewer

    assert parse_viewer("rerun") == ("spawn", None)
    assert parse_viewer("rerun+serve") == ("serve", None)
    assert parse_viewer("rerun:out/x.rrd") == ("save", "out/x.rrd")
    with pytest.raises(ValueError, match=r"rerun:FILE\.rrd"):
        parse_viewer("rerun:")
