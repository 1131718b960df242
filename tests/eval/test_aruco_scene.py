"""The ArUco protocol on the synthetic `aruco` / `charuco` scenes: with GT depth the error is the pose
error alone (checked against the scene's true marker geometry), with SGBM it grows with distance."""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pybullet")

from stereotrack.cli import main
from stereotrack.eval.aruco import ArucoConfig, evaluate_aruco
from stereotrack.eval.aruco_fits import bin_errors
from stereotrack.sources.synthetic import SCENARIOS, SynthConfig, render_recording


@pytest.fixture(scope="module")
def aruco_rec(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("aruco") / "rec"
    render_recording(SynthConfig("aruco", frames=8, resolution=(640, 360)), out, progress=False)
    return out


def true_points(rec: Path) -> dict[str, np.ndarray]:
    """World corners (any order) + centre of every marker, from meta.json's scene facts."""
    meta = json.loads((rec / "meta.json").read_text())
    truth = {}
    for obj in meta["scene"]["objects"]:
        m = re.match(r"aruco (\S+) id (\d+) (\d+)mm", obj["label"])
        assert m, obj["label"]
        c, s = np.array(obj["position_m"]), int(m.group(3)) / 2000
        corners = [c + np.array([dx, dy, 0.0]) for dx, dy in ((-s, -s), (s, -s), (s, s), (-s, s))]
        truth[f"{m.group(1)}:{m.group(2)}"] = np.array([*corners, c])
    return truth


def pose_errors(rec: Path, samples: list[dict]) -> tuple[list[float], list[float]]:
    """||P_aruco - P_true|| per sample, P_true in the left camera of that frame."""
    meta = json.loads((rec / "meta.json").read_text())
    truth = true_points(rec)
    z, err = [], []
    for smp in samples:
        T_cam_world = np.linalg.inv(np.array(meta["T_world_cam"][str(smp["frame"])]))
        pts = truth[smp["target"]] @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        est = np.array(smp["aruco_xyz"])
        p = pts[4] if smp["point"] == "centre" else pts[np.argmin(np.linalg.norm(pts[:4] - est, axis=1))]
        z.append(est[2])
        err.append(float(np.linalg.norm(p - est)))
    return z, err


def test_scenarios_registered() -> None:
    assert {"aruco", "charuco"} <= set(SCENARIOS)


@pytest.mark.parametrize("dictionary,size", [("DICT_6X6_250", 0.06), ("DICT_7X7_250", 0.15)])
def test_gt_depth_error_is_the_pose_error(aruco_rec: Path, dictionary: str, size: float) -> None:
    cfg = ArucoConfig(dictionary=dictionary, marker_size_m=size, bin_m=0.1)
    r = evaluate_aruco(aruco_rec, cfg, depth="gt", samples=True)
    assert r["depth"] == "gt" and r["frames"] == 8
    assert r["frames_with_detections"] >= 7
    expected_targets = 3 if dictionary == "DICT_6X6_250" else 1
    assert len(r["targets"]) == expected_targets
    z, pose = pose_errors(aruco_rec, r["samples"])
    reference = bin_errors(z, pose, 0.1, 0.0, cfg.max_depth_m)
    assert [b["n"] for b in reference] == [b["n"] for b in r["bins"]]
    for got, want in zip(r["bins"], reference, strict=True):
        # GT depth adds only its 1 mm quantisation and the sub-pixel corner error (<~0.3 mm here).
        assert abs(got["rmse_m"] - want["rmse_m"]) <= 0.0003 + 0.1 * want["rmse_m"], (got, want)
    # ...and the pose error itself is real (mm), so the comparison above is not trivially 0 == 0.
    assert max(b["rmse_m"] for b in reference) > 0.001
    # The marker's own error dominates: the output must say so.
    assert any("small for this range" in w for w in r["warnings"])


def test_sgbm_error_grows_with_distance(aruco_rec: Path) -> None:
    cfg = ArucoConfig(dictionary="DICT_6X6_250", marker_size_m=0.06, bin_m=0.1)
    r = evaluate_aruco(aruco_rec, cfg, depth="sgbm")
    assert r["depth"] == "sgbm"
    rmse = [b["rmse_m"] for b in r["bins"]]
    assert len(rmse) >= 5
    assert np.mean(rmse[-2:]) > 2 * np.mean(rmse[:2])
    assert min(rmse) > 0.0002 and max(rmse) < 0.05  # mm-level near, cm-level at most far away
    poly, expo = r["fits"]["poly"], r["fits"]["exp"]
    assert poly is not None and expo is not None
    assert poly["r2"] > 0.6 and expo["r2"] > 0.6 and expo["b"] > 0


def test_cli_json_and_plot(aruco_rec: Path, tmp_path: Path) -> None:
    plot = tmp_path / "aruco.png"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(
            [
                "eval",
                "aruco",
                str(aruco_rec),
                "--dict",
                "DICT_6X6_250",
                "--marker-size",
                "0.06",
                "--bin",
                "0.1",
                "--depth",
                "gt",
                "--plot",
                str(plot),
                "--json",
            ]
        )
    assert rc == 0
    data = json.loads(buf.getvalue())
    assert set(data["bins"][0]) >= {"z_m", "rmse_m", "n"}
    assert set(data["fits"]["poly"]) == {"a", "b", "c", "r2"} and set(data["fits"]["exp"]) == {"a", "b", "r2"}
    assert plot.stat().st_size > 5000 and plot.read_bytes()[:4] == b"\x89PNG"


def test_wrong_dictionary_is_reported(aruco_rec: Path) -> None:
    r = evaluate_aruco(aruco_rec, ArucoConfig(dictionary="DICT_4X4_50"), depth="gt", frames=[0, 1])
    assert r["frames_with_detections"] == 0 and r["bins"] == []
    assert "no marker of DICT_4X4_50" in r["warnings"][0]


@pytest.mark.slow
def test_charuco_board_is_far_more_accurate(tmp_path: Path) -> None:
    rec = tmp_path / "charuco"
    render_recording(SynthConfig("charuco", frames=4, resolution=(640, 360)), rec, progress=False)
    cfg = ArucoConfig(
        dictionary="DICT_5X5_250", marker_size_m=0.022, charuco=(7, 5), square_m=0.03, bin_m=0.2
    )
    r = evaluate_aruco(rec, cfg, depth="gt")
    # At 640x360 the 22 mm markers are resolved from ~0.45 m on (2 of the 4 frames).
    assert r["targets"][0]["target"] == "charuco" and r["frames_with_detections"] >= 2
    assert r["overall"]["n"] >= 40
    # A 60 mm marker's pose error reaches several mm (tests above); the board's stays below ~1 mm
    # (the GT depth's 1 mm quantisation included).
    assert r["overall"]["rmse_m"] < 0.0012


def test_keyframes_select_frames(aruco_rec: Path, tmp_path: Path) -> None:
    import shutil

    rec = tmp_path / "rec"
    shutil.copytree(aruco_rec, rec)
    lines = [json.loads(line) for line in (rec / "frames.jsonl").read_text().splitlines() if line.strip()]
    for line in lines:
        line["keyframe"] = line["index"] in (2, 5)
    (rec / "frames.jsonl").write_text("\n".join(json.dumps(line) for line in lines) + "\n")
    r = evaluate_aruco(rec, ArucoConfig(), depth="gt", frames="keyframes")
    assert r["frames"] == 2 and r["frames_with_detections"] == 2
