"""Tracker3D on simulated stereo measurements: noise model, velocity, world frame, gate, absence, predict."""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack.camera import StereoCamera
from stereotrack.track3d import Track3D, Track3DConfig, Tracker3D, measurement_covariance

CAM = StereoCamera.from_fov(640, 360, 350.0, 0.063)
FPS = 30.0


def _pose(t: np.ndarray | list[float], yaw: float = 0.0) -> np.ndarray:
    """A camera looking down +z of the world (world = camera axes at yaw 0), at position t."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    T[:3, 3] = t
    return T


def _noisy(p_cam: np.ndarray, rng: np.random.Generator, cfg: Track3DConfig) -> np.ndarray:
    return rng.multivariate_normal(p_cam, measurement_covariance(p_cam, CAM, cfg))


def test_measurement_covariance_matches_disparity_noise_monte_carlo() -> None:
    cfg = Track3DConfig(disparity_noise_px=0.3, pixel_noise_px=0.0, min_sigma_m=0.0)
    rng = np.random.default_rng(0)
    for z in (0.5, 1.0):
        p = np.array([0.1, -0.05, z])
        u, v = CAM.project(p[None])[0]
        d = CAM.focal_baseline / z + rng.normal(0, 0.3, 20000)  # noisy disparity, fixed pixel
        zz = CAM.focal_baseline / d
        pts = np.stack([(u - CAM.cx) * zz / CAM.fx, (v - CAM.cy) * zz / CAM.fy, zz], 1)
        model = measurement_covariance(p, CAM, cfg)
        np.testing.assert_allclose(model, np.cov(pts.T), rtol=0.06, atol=1e-9)
    # depth error grows with Z^2: 4x the sigma at twice the distance
    s1 = np.sqrt(measurement_covariance(np.array([0, 0, 0.5]), CAM, cfg)[2, 2])
    s2 = np.sqrt(measurement_covariance(np.array([0, 0, 1.0]), CAM, cfg)[2, 2])
    assert s2 / s1 == pytest.approx(4.0)


def test_constant_velocity_is_recovered_and_noise_reduced() -> None:
    cfg = Track3DConfig()
    rng = np.random.default_rng(1)
    v = np.array([0.1, 0.0, 0.03])
    tr = Tracker3D(CAM, cfg)
    errs_v, errs_p, errs_raw = [], [], []
    for k in range(60):
        t = k / FPS
        truth = np.array([-0.1, 0.05, 0.6]) + v * t
        z = _noisy(truth, rng, cfg)
        st = tr.update(t, [7], z[None])
        assert not st.predicted[0] and st.position_world_m is None  # no poses: camera frame
        if k >= 20:
            errs_v.append(np.linalg.norm(st.velocity_mps[0] - v))
            errs_p.append(np.linalg.norm(st.position_m[0] - truth))
            errs_raw.append(np.linalg.norm(z - truth))
    assert np.median(errs_v) < 0.02  # at 4 mm depth noise (Z = 0.6 m): the 2 cm/s
    assert np.median(errs_p) < 0.7 * np.median(errs_raw)


def test_world_frame_removes_camera_motion() -> None:
    cfg = Track3DConfig()
    rng = np.random.default_rng(2)
    obj_w = np.array([0.0, 0.1, 0.7])
    with_pose, without = Tracker3D(CAM, cfg), Tracker3D(CAM, cfg)
    cam_v = np.array([0.2, 0.0, -0.1])
    for k in range(45):
        t = k / FPS
        pose = _pose(cam_v * t, yaw=0.3 * t)
        p_cam = pose[:3, :3].T @ (obj_w - pose[:3, 3])
        z = _noisy(p_cam, rng, cfg)
        a = with_pose.update(t, [1], z[None], T_world_cam=pose)
        b = without.update(t, [1], z[None])
    assert np.linalg.norm(a.velocity_world_mps[0]) < 0.01  # at rest in the world
    assert np.linalg.norm(a.velocity_mps[0]) < 0.01  # the same velocity in camera axes
    np.testing.assert_allclose(a.position_world_m[0], obj_w, atol=0.004)
    np.testing.assert_allclose(a.position_m[0], p_cam, atol=0.004)  # camera-frame output of this frame
    assert np.linalg.norm(b.velocity_mps[0]) > 0.15  # camera frame: camera motion reads as object motion


def test_gate_rejects_an_outlier_then_restarts_after_repeated_jumps() -> None:
    cfg = Track3DConfig(max_rejections=3)
    rng = np.random.default_rng(3)
    tr = Tracker3D(CAM, cfg)
    p = np.array([0.0, 0.0, 0.5])
    for k in range(20):
        tr.update(k / FPS, [1], _noisy(p, rng, cfg)[None])
    before = tr.predict(1, 20 / FPS).position_m
    jump = p + np.array([0.1, 0.0, 0.0])
    st = tr.update(20 / FPS, [1], jump[None])
    assert st.predicted[0]  # rejected: the state is the prediction
    assert np.linalg.norm(st.position_m[0] - before) < 1e-9
    st = tr.update(21 / FPS, [1], jump[None])
    assert st.predicted[0]
    st = tr.update(22 / FPS, [1], jump[None])  # third in a row: it really moved
    assert not st.predicted[0] and tr.tracks[1].updates == 1
    np.testing.assert_allclose(st.position_m[0], jump, atol=1e-9)


def test_absent_object_is_predicted_then_lost_then_restarted_with_its_id() -> None:
    cfg = Track3DConfig(max_predict_s=0.5)
    rng = np.random.default_rng(4)
    tr = Tracker3D(CAM, cfg)
    v = np.array([0.2, 0.0, 0.0])
    for k in range(30):
        t = k / FPS
        tr.update(t, [3], _noisy(np.array([0.0, 0.0, 0.6]) + v * t, rng, cfg)[None])
    last = tr.tracks[3]
    x0, t0 = last.x.copy(), last.t
    st = tr.update(t0 + 0.3, [3], None, present=np.array([False]))
    assert st.predicted[0]
    np.testing.assert_allclose(st.position_m[0], x0[:3] + x0[3:] * 0.3, atol=1e-12)  # constant velocity
    assert np.isnan(tr.update(t0 + 0.6, [3], None).position_m).all()  # lost after max_predict_s
    back = np.array([0.3, 0.0, 0.6])
    st = tr.update(t0 + 0.7, [3], back[None])
    assert not st.predicted[0] and tr.tracks[3].updates == 1  # restarted at the measurement, same id
    np.testing.assert_allclose(st.position_m[0], back)


def test_resume_within_the_prediction_window_continues_the_track() -> None:
    cfg = Track3DConfig(max_predict_s=1.0)
    rng = np.random.default_rng(5)
    tr = Tracker3D(CAM, cfg)
    v = np.array([0.15, 0.0, 0.0])
    truth = lambda t: np.array([-0.1, 0.0, 0.6]) + v * t  # noqa: E731
    for k in range(30):
        tr.update(k / FPS, [2], _noisy(truth(k / FPS), rng, cfg)[None])
    n = tr.tracks[2].updates
    for k in range(30, 50):  # hidden for 0.67 s
        st = tr.update(k / FPS, [2], np.full((1, 3), np.nan))
        assert st.predicted[0] and np.linalg.norm(st.position_m[0] - truth(k / FPS)) < 0.02
    st = tr.update(50 / FPS, [2], _noisy(truth(50 / FPS), rng, cfg)[None])
    assert not st.predicted[0] and tr.tracks[2].updates == n + 1  # same track, resumed


def test_predict_any_time_and_covariance_grows() -> None:
    tr = Tracker3D(CAM)
    rng = np.random.default_rng(6)
    for k in range(15):
        tr.update(k / FPS, [1], _noisy(np.array([0.1 * k / FPS, 0.0, 0.5]), rng, tr.config)[None])
    now = tr.predict(1, 14 / FPS)
    later = tr.predict(1, 14 / FPS + 0.2)
    np.testing.assert_allclose(later.position_m, now.position_m + 0.2 * now.velocity_mps, atol=1e-12)
    assert np.trace(later.covariance) > np.trace(now.covariance)
    assert later.predicted and not now.predicted
    with pytest.raises(KeyError, match=r"tracks: \[1\]"):
        tr.predict(9, 0.0)
    assert tr.mahalanobis2(1, now.position_m, 14 / FPS) < 1e-6
    assert tr.mahalanobis2(1, now.position_m + np.array([0.1, 0, 0]), 14 / FPS) > tr.config.gate_chi2


def test_partly_hidden_measurements_do_not_drag_the_track() -> None:
    cfg = Track3DConfig()
    drag = {}
    for use_visibility in (False, True):
        tr = Tracker3D(CAM, cfg)
        rng = np.random.default_rng(7)
        p = np.array([0.0, 0.0, 0.6])
        errs = []
        for k in range(45):
            # an occluder slides over it from frame 20 and hides it wholly from frame 32 on
            hidden = min(1.0, max(0.0, (k - 20) / 12))
            shift = np.array([-hidden * 0.08 / 2, 0, 0])  # the centroid moves to the visible part
            z = _noisy(p, rng, cfg) + shift if hidden < 0.95 else np.full(3, np.nan)
            npts = np.array([1000 * (1 - hidden)])
            st = tr.update(
                k / FPS, [1], z[None], n_points=npts if use_visibility else None, sizes_m=np.array([0.08])
            )
            errs.append(np.linalg.norm(st.position_m[0] - p))
        drag[use_visibility] = max(errs[20:])  # includes the prediction while hidden
    assert drag[True] < 0.3 * drag[False], drag
    assert drag[True] < 0.01, drag


def test_bad_inputs_name_the_problem() -> None:
    with pytest.raises(ValueError, match="gate_chi2"):
        Track3DConfig(gate_chi2=0)
    with pytest.raises(ValueError, match="accel_noise"):
        Track3DConfig(accel_noise=-1)
    tr = Tracker3D(CAM)
    with pytest.raises(ValueError, match=r"centroids_m has shape \(1, 2\)"):
        tr.update(0.0, [1], np.zeros((1, 2)))
    tr2 = Tracker3D(CAM)
    with pytest.raises(ValueError, match="finite 4x4"):
        tr2.update(0.0, [1], np.array([[0, 0, 0.5]]), T_world_cam=np.eye(3))


def test_poses_arriving_late_switch_the_tracks_to_the_world_frame() -> None:
    # ZED positional tracking gives no pose for the first frames (SEARCHING), then T_world_cam.
    cfg = Track3DConfig()
    rng = np.random.default_rng(8)
    obj_w = np.array([0.05, 0.0, 0.6])
    tr = Tracker3D(CAM, cfg)
    for k in range(40):
        t = k / FPS
        pose = _pose(np.array([0.15 * t, 0.0, 0.0]))  # the camera slides at 15 cm/s
        p_cam = pose[:3, :3].T @ (obj_w - pose[:3, 3])
        st = tr.update(t, [1], _noisy(p_cam, rng, cfg)[None], T_world_cam=pose if k >= 3 else None)
    assert tr.world and st.velocity_world_mps is not None
    assert np.linalg.norm(st.velocity_world_mps[0]) < 0.02  # at rest in the world
    np.testing.assert_allclose(st.position_world_m[0], obj_w, atol=0.005)


def test_motion_gate_waits_for_a_known_motion_and_steps_aside_while_rejecting() -> None:
    """A track gates re-identification only once its motion is measured: a new object rolling in fast
    (fruit-3's apple: 12 cm per frame) is not searched for where a zero-velocity guess puts it."""
    from stereotrack.motion_gate import MotionGate

    tr = Tracker3D(CAM)
    p0 = np.array([[0.10, 0.0, 0.6]])
    far = np.array([-0.02, 0.0, 0.6])  # 12 cm on: far outside a fresh track's 0.5 m/s * 33 ms
    tr.update(0.0, [1], p0)
    gate = MotionGate(tr, 1 / 30)
    assert gate.prediction(1) is None and gate.accepts(1, far)  # one measurement: no motion known
    for k in range(1, Track3DConfig().gate_min_updates):
        tr.update(k / 30, [1], p0)
    t = Track3DConfig().gate_min_updates / 30
    gate = MotionGate(tr, t)
    assert gate.prediction(1) is not None
    assert gate.accepts(1, p0[0]) and not gate.accepts(1, far)  # at rest, measured: the far spot is out
    tr.update(t, [1], far[None])  # the masks say it moved; the track rejects it once
    assert tr.tracks[1].rejections == 1
    assert MotionGate(tr, t + 1 / 30).prediction(1) is None  # a disagreeing track does not gate


def test_support_plane_holds_the_velocity_along_it() -> None:
    # camera frame, table normal along -y (y down): the object slides along x at 10 cm/s while its
    # measured centre rises 1.5 cm/s (a height estimate changing with the view), which is not motion
    cfg = Track3DConfig()
    normal = np.array([0.0, -1.0, 0.0])
    vz = {}
    for use_plane in (False, True):
        tracks = Tracker3D(CAM, cfg)
        rng = np.random.default_rng(3)
        for k in range(30):
            t = k / FPS
            p = np.array([0.1 * t, -0.015 * t, 0.6])
            z = _noisy(p, rng, cfg)[None]
            s = tracks.update(t, np.array([1]), z, plane_normal=normal if use_plane else None)
        vz[use_plane] = s.velocity_mps[0]
        assert tracks.tracks[1].updates == 30  # every measurement taken, no restart
    assert abs(vz[False][1] + 0.015) < 0.006  # without the plane the drift is read as rising
    assert abs(vz[True][1]) < 0.004 and abs(vz[True][0] - 0.1) < 0.02, vz[True]


@pytest.mark.parametrize("dt", [0.0, 1 / 30, 0.25, -0.1])
def test_track_propagation_is_the_constant_velocity_model(dt: float) -> None:
    rng = np.random.default_rng(7)
    a = rng.normal(size=(6, 6))
    track = Track3D(1, rng.normal(size=6), a @ a.T, t=2.0, last_seen=2.0)
    x, P = track.at(2.0 + dt, 0.03)
    dt = (2.0 + dt) - 2.0  # the step the track takes, rounded as it is
    F = np.eye(6)
    F[:3, 3:] = dt * np.eye(3)
    h = abs(dt)  # white-acceleration process noise, per axis [[h^3/3, h^2/2], [h^2/2, h]] q^2
    Q = np.kron(0.03**2 * np.array([[h**3 / 3, h**2 / 2], [h**2 / 2, h]]), np.eye(3))
    assert np.array_equal(x, F @ track.x)
    assert np.array_equal(P, F @ track.P @ F.T + Q)
