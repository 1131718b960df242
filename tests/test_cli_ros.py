"""The ROS flags of `stereotrack run` (--source BAG, --topics, --mcap, --viewer foxglove) and `stereotrack ros2`."""

from __future__ import annotations

import sys
import types
from pathlib import Path
from typing import Any

import pytest

from pipeline_helpers import CAM, textured_frame
from ros_helpers import ZED, write_bag
from stereotrack import StereoFrame
from stereotrack.cli import main

pytest.importorskip("rosbags")
pytest.importorskip("mcap")

N = 4


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    frames = []
    for i in range(N):
        f = textured_frame(i)
        frames.append(StereoFrame(f.left, f.right, CAM, i, f.timestamp, depth=f.gt.depth))
    return write_bag(tmp_path_factory.mktemp("cli") / "take", frames, ZED, "mcap")


def test_run_on_a_bag_writes_the_run_folder_and_an_mcap(bag: Path, tmp_path: Path) -> None:
    from mcap.reader import make_reader

    from stereotrack.sinks.recorder import read_results

    out, mcap = tmp_path / "run", tmp_path / "out.mcap"
    argv = ["run", "--source", str(bag), "--box", "1:50,40,80,70", "--depth", "camera", "--quiet"]
    assert main([*argv, "--out", str(out), "--mcap", str(mcap)]) == 0
    assert [r["index"] for r in read_results(out)] == list(range(N))
    with mcap.open("rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert set(stats.channel_message_counts.values()) == {N} and len(stats.channel_message_counts) == 8


def test_topics_flag_and_a_bag_without_right_images(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    frames = [textured_frame(i) for i in range(2)]
    custom = {"left": "/l/img", "right": "/r/img", "left_info": "/l/info", "right_info": "/r/info"}
    bag = write_bag(tmp_path / "custom", frames, custom, "sqlite3")
    base = ["run", "--source", str(bag), "--box", "1:50,40,80,70", "--quiet"]
    assert main([*base, "--topics", "left=/l/img,right=/r/img,left_info=/l/info,right_info=/r/info"]) == 0
    capsys.readouterr()
    assert main([*base, "--topics", "left=/l/img,left_info=/l/info"]) == 2  # bad input (#13: exit 2)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "right image is missing" in err[0] and "/l/img [sensor_msgs/msg/Image]" in err[0]


def test_viewer_foxglove_serves_on_localhost(bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("foxglove")
    argv = ["run", "--source", str(bag), "--box", "1:50,40,80,70", "--depth", "camera", "--quiet"]
    assert main([*argv, "--viewer", "foxglove", "--viewer-port", "0"]) == 0
    line = next(ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("Foxglove:"))
    assert "ws://127.0.0.1:" in line and "foxglove_layout.json" in line


def test_ros2_without_rclpy_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "rclpy", None)
    monkeypatch.delitem(sys.modules, "stereotrack.ros2_node", raising=False)
    assert main(["ros2", "--ros-args", "-p", "prefix:=/st"]) == 2  # a missing extra is bad input (#13)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rclpy" in err[0] and "source /opt/ros" in err[0]


def test_ros2_passes_ros_args_and_the_config_to_the_node(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[list[str], Any]] = []
    fake = types.ModuleType("stereotrack.ros2_node")
    fake.main = lambda args, config: calls.append((args, config)) or 0  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "stereotrack.ros2_node", fake)
    argv = ["ros2", "--depth", "camera", "--set", "sgbm.block_size=7", "--ros-args", "-p", "depth_topic:=/d"]
    assert main(argv) == 0
    ((args, config),) = calls
    assert args == ["stereotrack", "--ros-args", "-p", "depth_topic:=/d"]
    assert config.depth == "camera" and config.sgbm.block_size == 7
    with pytest.raises(SystemExit):
        main(["run", "--source", "x", "--ros-args", "-p", "a:=b"])
