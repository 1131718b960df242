"""3-D tracks of objects: a constant-velocity Kalman filter per object id on its robust centroid.

One job: turn each frame's measured centroids (left camera frame) into filtered position, velocity and
covariance per object, kept in the world frame when the source gives camera poses (so camera motion
is not read as object motion) and in the camera frame otherwise. The 2-D tracker owns the ids; this
module follows them:

- measurement noise is the stereo rig's depth error model: along the viewing ray the depth error is
  sigma_Z = Z^2 / (f B) * sigma_disparity, across it Z / f * sigma_pixel, plus a floor for mask jitter;
- a measurement whose Mahalanobis distance to the prediction exceeds the gate is rejected (a bad mask
  does not yank the track); after ``max_rejections`` in a row the track restarts there (the object was
  really moved, e.g. picked up);
- while an object is absent the track keeps predicting (``predicted`` true) for ``max_predict_s``; when
  the same id is seen again it resumes (restarted at the measurement if it was lost longer than that);
- ``predict(obj_id, t)`` gives the state at any timestamp (latency compensation: the planner asks for
  *now*, not for the frame's capture time).

Hand-written rather than filterpy: the filter is four matrix lines and each step needs its own Q and R.

>>> tracks = Tracker3D(camera)                                     # doctest: +SKIP
>>> states = tracks.update(t, ids, centroids_m, present, T_world_cam)
>>> tracks.predict(obj_id, t + 0.2).position_m                      # where it is 200 ms later
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import numpy as np

from stereotrack.camera import StereoCamera
from stereotrack.config import Range

__all__ = [
    "Prediction",
    "Track3D",
    "Track3DConfig",
    "Track3DStates",
    "Tracker3D",
    "measurement_covariance",
]


@dataclass(frozen=True)
class Track3DConfig:
    """Noise model, gate and absence handling of the 3-D tracks."""

    disparity_noise_px: Annotated[float, Range(ge=0, le=100)] = 0.25
    """1-sigma disparity error of the stereo matcher, px (sub-pixel SGBM: 0.2-0.3 px); sets the error
    along the viewing ray, Z^2 / (f B) times this."""
    pixel_noise_px: Annotated[float, Range(ge=0, le=1000)] = 1.0
    """1-sigma error of the centroid across the viewing ray, px (mask boundary jitter)."""
    min_sigma_m: Annotated[float, Range(ge=0, le=10)] = 0.002
    """Floor of the measurement error per axis, m (the centroid of a changing visible surface moves
    a little even with perfect depth)."""
    accel_noise: Annotated[float, Range(ge=0, le=1000)] = 0.01
    """Process noise: spectral density of white acceleration, (m/s^2)^2 per Hz, as sqrt (m/s^2/sqrt(Hz)).
    Larger follows manoeuvres faster, smaller gives smoother velocity. 0.01: the velocity may wander
    ~1 cm/s per second, which is how objects pushed or slid on a table move; a box centre that drifts
    with the view (a clear bottle, a cup whose handle turns away) then is not read as motion (0.03
    doubled |v| at rest, to 1.6 cm/s, in benchmarks/track3d_scenes.py's orbit). A sudden move (picked
    up) fails the gate and restarts the track after ``max_rejections`` frames."""
    initial_velocity_sigma_mps: Annotated[float, Range(ge=0, le=1000)] = 0.5
    """Velocity uncertainty of a new track, m/s (nothing is known about its motion yet)."""
    gate_chi2: Annotated[float, Range(gt=0, le=1e6)] = 16.27
    """Mahalanobis gate (squared distance): 3-dof chi-square at p = 0.001."""
    max_rejections: Annotated[int, Range(ge=1, le=10_000)] = 3
    """Consecutive gated-out measurements after which the track restarts at the measurement."""
    truncation_memory: Annotated[float, Range(ge=0, le=1)] = 0.98
    """Per-frame decay of each track's reference visible size (valid points x depth^2, the largest seen
    recently). A measurement with fewer points than that is of a partly hidden object, whose centroid
    is pulled towards the visible part and whose mask edge takes the occluder's depth: its noise grows
    by ``truncation_gain`` x (1 - visible fraction) x the object's size, so a hand or an edge sliding over an object does not
    drag the track (and its velocity)."""
    truncation_gain: Annotated[float, Range(ge=0, le=1000)] = 2.0
    """Truncation noise (1-sigma) per unit of hidden fraction, in object sizes."""
    min_visible_fraction: Annotated[float, Range(ge=0, le=1)] = 0.75
    """Measurements of an object less visible than this (see ``truncation_memory``) are not used."""
    gate_min_updates: Annotated[int, Range(ge=1, le=10_000)] = 3
    """Accepted measurements a track needs (and no gated-out measurement since the last one) before its
    prediction gates the 2-D tracker's re-identification (``MotionGate``): a new track's velocity is a
    guess, and one that is rejecting measurements disagrees with the masks, so either would search for a
    fast object where it is not (an apple rolling in at 1.7 m/s was lost for 4 frames)."""
    plane_velocity_sigma_mps: Annotated[float, Range(ge=0, le=1000)] = 0.005
    """With a support plane, each accepted measurement also says the object's velocity across the plane is
    0 +- this (m/s; 0 turns it off): a box stands on the table (its bottom is the plane, by construction),
    so its centre moves along the table, and a height estimate that changes with the view (the camera
    approaching a round object) must not be read as the object rising or sinking, which a hidden object's
    prediction would carry on for a second."""
    max_predict_s: Annotated[float, Range(ge=0, le=3600)] = 2.0
    """How long an absent object is still predicted (``predicted`` true); after that it is lost (NaN)
    until its id is seen again, when the track restarts at the measurement."""

    def __post_init__(self) -> None:
        for name in ("disparity_noise_px", "pixel_noise_px", "min_sigma_m", "accel_noise"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"Track3DConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not self.gate_chi2 > 0 or not self.max_predict_s >= 0 or self.max_rejections < 1:
            raise ValueError(
                "Track3DConfig: gate_chi2 must be > 0, max_predict_s >= 0 and max_rejections >= 1, got "
                f"{self.gate_chi2}, {self.max_predict_s}, {self.max_rejections}"
            )


def measurement_covariance(point_cam: np.ndarray, camera: StereoCamera, config: Track3DConfig) -> np.ndarray:
    """(3, 3) covariance of a stereo centroid at ``point_cam`` (left camera frame, m).

    Depth error sigma_Z = Z^2 / (f B) * sigma_d acts along the viewing ray (X and Y scale with Z), the
    lateral error Z / f * sigma_px across it, and ``min_sigma_m`` on every axis.
    """
    p = np.asarray(point_cam, dtype=np.float64)
    z = max(float(p[2]), 1e-3)
    ray = p / z  # d(point)/dZ at fixed pixel
    sigma_z = z * z / camera.focal_baseline * config.disparity_noise_px
    sigma_l = z / camera.fx * config.pixel_noise_px
    return (
        sigma_z**2 * np.outer(ray, ray)
        + np.diag([sigma_l**2, sigma_l**2, 0.0])
        + config.min_sigma_m**2 * np.eye(3)
    )


@dataclass(frozen=True)
class Prediction:
    """A track's state at one timestamp, in the tracking frame (world when poses are known)."""

    position_m: np.ndarray
    """(3,) position."""
    velocity_mps: np.ndarray
    """(3,) velocity."""
    covariance: np.ndarray
    """(3, 3) position covariance, m^2."""
    timestamp: float
    """Time of this state, s."""
    predicted: bool
    """True when no measurement was used at this time (extrapolated)."""


@dataclass(eq=False)
class Track3D:
    """One object's filter: state [position, velocity] and its 6x6 covariance."""

    id: int
    x: np.ndarray
    """(6,) state."""
    P: np.ndarray
    """(6, 6) covariance."""
    t: float
    """Time of the state, s."""
    last_seen: float
    """Time of the last accepted measurement, s."""
    updates: int = 1
    """Accepted measurements so far (since the last restart)."""
    rejections: int = 0
    """Consecutive gated-out measurements."""
    visible_ref: float = 0.0
    """Reference visible size (valid points x depth^2) for the truncation noise."""

    def at(self, t: float, accel_noise: float) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance propagated to ``t`` (backwards too: the model is time-symmetric)."""
        dt = t - self.t
        F = np.eye(6)
        F[:3, 3:] = dt * np.eye(3)
        a = abs(dt)
        q = accel_noise**2 * np.array([a**3 / 3, a**2 / 2, a])
        Q = np.zeros((6, 6))  # np.kron([[q0, q1], [q1, q2]], eye(3)), built directly (kron is slow)
        i = np.arange(3)
        Q[i, i], Q[i, i + 3], Q[i + 3, i], Q[i + 3, i + 3] = q[0], q[1], q[1], q[2]
        return F @ self.x, F @ self.P @ F.T + Q


@dataclass(frozen=True, eq=False)
class Track3DStates:
    """Per-object outputs of one frame, rows aligned with the ids passed to ``update`` (NaN when lost)."""

    ids: np.ndarray
    """(N,) object ids."""
    position_m: np.ndarray
    """(N, 3) filtered position in the left camera frame of this frame."""
    velocity_mps: np.ndarray
    """(N, 3) velocity relative to the world (the camera's own motion removed when poses are known),
    expressed in this frame's left camera axes."""
    covariance: np.ndarray
    """(N, 3, 3) position covariance in the left camera frame, m^2."""
    predicted: np.ndarray
    """(N,) bool: no measurement was accepted this frame (absent or gated out); the state is extrapolated."""
    position_world_m: np.ndarray | None = None
    """(N, 3) filtered position in the world frame (None without camera poses)."""
    velocity_world_mps: np.ndarray | None = None
    """(N, 3) velocity in the world frame (None without camera poses)."""


@dataclass(eq=False)
class Tracker3D:
    """Kalman tracks by object id; call ``update`` once per frame with the measured centroids."""

    camera: StereoCamera
    config: Track3DConfig = field(default_factory=Track3DConfig)
    tracks: dict[int, Track3D] = field(default_factory=dict)
    world: bool | None = None
    """Tracks are in the world frame (poses given), the camera frame (no poses), or None before the first
    update."""
    _pose: np.ndarray | None = None

    def update(
        self,
        t: float,
        ids: np.ndarray,
        centroids_m: np.ndarray | None,
        present: np.ndarray | None = None,
        T_world_cam: np.ndarray | None = None,
        n_points: np.ndarray | None = None,
        sizes_m: np.ndarray | None = None,
        plane_normal: np.ndarray | None = None,
        velocities_mps: np.ndarray | None = None,
        velocity_cov: np.ndarray | None = None,
    ) -> Track3DStates:
        """Fold in one frame's measurements and return every listed object's state at ``t``.

        Args:
            t: frame timestamp, s (non-decreasing per object; an older one is ignored for that object).
            ids: (N,) object ids of this frame's rows.
            centroids_m: (N, 3) measured centroids in the left camera frame; NaN rows = no measurement.
            present: (N,) bool, the 2-D tracker's visibility (absent rows are not measured); None = all.
            T_world_cam: 4x4 left camera pose, when the source knows it. Tracks are in the camera frame
                until the first pose arrives, in the world frame from then on (camera-frame tracks are
                moved there with that pose). In world mode a frame without a pose is predicted only (its
                centroids cannot be placed) and reported with the last known pose.
            n_points: (N,) valid 3-D points per object and
            sizes_m: (N,) object sizes (largest extent), m: with both, a partly hidden object's
                measurement gets the truncation noise (see ``Track3DConfig.truncation_memory``).
            plane_normal: (3,) the support plane's normal in the left camera frame, or None; rows whose
                measurement is ``on_plane`` (None: all) are held to move along it
                (``Track3DConfig.plane_velocity_sigma_mps``).
            velocities_mps: (N, 3) measured velocities in this frame's left camera axes (camera motion
                removed, e.g. ``scene_flow.object_velocity``), NaN rows none, with
            velocity_cov: (N, 3, 3) their covariances: folded in (gated like the positions) after the
                position, also when the position is not used (a partly hidden object's visible points
                still move with it).
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        n = len(ids)
        cen = np.full((n, 3), np.nan) if centroids_m is None else np.asarray(centroids_m, np.float64)
        if cen.shape != (n, 3):
            raise ValueError(f"Tracker3D.update: centroids_m has shape {cen.shape}, expected ({n}, 3)")
        seen = np.ones(n, dtype=bool) if present is None else np.asarray(present, dtype=bool).reshape(-1)
        if self.world is None:
            self.world = T_world_cam is not None
        elif not self.world and T_world_cam is not None:
            self._to_world(np.asarray(T_world_cam, dtype=np.float64))
        pose = self._current_pose(T_world_cam)
        measurable = not self.world or T_world_cam is not None
        R, tr = pose[:3, :3], pose[:3, 3]
        pos_w, vel_w = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
        cov_w = np.full((n, 3, 3), np.nan)
        predicted = np.ones(n, dtype=bool)
        for i, obj_id in enumerate(ids):
            z = cen[i]
            ok = measurable and bool(seen[i]) and bool(np.isfinite(z).all()) and z[2] > 0
            track = self.tracks.get(int(obj_id))
            if ok:
                zw = R @ z + tr
                Rw = R @ measurement_covariance(z, self.camera, self.config) @ R.T
                alive = track is not None and t - track.last_seen <= self.config.max_predict_s
                if track is not None and alive and n_points is not None and sizes_m is not None:
                    extra = self._truncation_var(track, float(n_points[i]), float(z[2]), float(sizes_m[i]))
                    ok = np.isfinite(extra)
                    Rw = Rw + extra * np.eye(3) if ok else Rw
            if ok:
                if track is None or t - track.last_seen > self.config.max_predict_s:
                    track = self._start(int(obj_id), zw, Rw, t)
                    if n_points is not None:
                        track.visible_ref = float(n_points[i]) * float(z[2]) ** 2
                    predicted[i] = False
                elif t >= track.t:
                    predicted[i] = not self._correct(track, zw, Rw, t)
                    track = self.tracks[int(obj_id)]  # a restart replaces it
            vel_ok = (
                velocities_mps is not None
                and velocity_cov is not None
                and measurable
                and bool(seen[i])
                and track is not None
                and t - track.last_seen <= self.config.max_predict_s
                and t >= track.t
                and bool(np.isfinite(velocities_mps[i]).all())
            )
            used = not predicted[i]
            if vel_ok and track is not None and velocities_mps is not None and velocity_cov is not None:
                cov = R @ np.asarray(velocity_cov[i], dtype=np.float64) @ R.T
                if self._correct_velocity(track, R @ np.asarray(velocities_mps[i], np.float64), cov, t):
                    track.last_seen = t
                    used = True
            if track is not None and used and plane_normal is not None:
                self._along_plane(track, R @ np.asarray(plane_normal, dtype=np.float64))
            if track is None or t - track.last_seen > self.config.max_predict_s:
                continue  # never seen, or lost: NaN row
            x, P = track.at(t, self.config.accel_noise)
            pos_w[i], vel_w[i], cov_w[i] = x[:3], x[3:], P[:3, :3]
        # camera frame of this frame: p_cam = R^T (p_world - t); velocities and covariances rotate only
        pos_c = (pos_w - tr) @ R
        vel_c = vel_w @ R
        cov_c = np.einsum("ji,njk,kl->nil", R, cov_w, R)
        return Track3DStates(
            ids=ids,
            position_m=pos_c,
            velocity_mps=vel_c,
            covariance=cov_c,
            predicted=predicted,
            position_world_m=pos_w if self.world else None,
            velocity_world_mps=vel_w if self.world else None,
        )

    def predict(self, obj_id: int, t: float) -> Prediction:
        """State of a track at any timestamp ``t`` (extrapolated by its velocity), in the tracking frame
        (``world``); KeyError naming the known ids when there is no such track."""
        track = self.tracks.get(int(obj_id))
        if track is None:
            raise KeyError(f"no 3-D track for object {obj_id} (tracks: {sorted(self.tracks)})")
        x, P = track.at(float(t), self.config.accel_noise)
        return Prediction(x[:3], x[3:], P[:3, :3], float(t), predicted=float(t) != track.last_seen)

    def predict_camera(self, obj_id: int, t: float, T_world_cam: np.ndarray | None = None) -> Prediction:
        """``predict`` expressed in the left camera frame of ``T_world_cam`` (the latest pose if None)."""
        p = self.predict(obj_id, t)
        pose = self._current_pose(T_world_cam)
        R, tr = pose[:3, :3], pose[:3, 3]
        return Prediction((p.position_m - tr) @ R, p.velocity_mps @ R, R.T @ p.covariance @ R, p.timestamp,
                          p.predicted)  # fmt: skip

    def mahalanobis2(
        self,
        obj_id: int,
        point_cam: np.ndarray,
        t: float,
        T_world_cam: np.ndarray | None = None,
        extra_sigma_m: float = 0.0,
    ) -> float:
        """Squared Mahalanobis distance of a measured centroid (camera frame) to a track's prediction at
        ``t`` (prediction and measurement covariance combined, plus ``extra_sigma_m`` on every axis for a
        point that is not the tracked one, e.g. a visible surface's median against the box centre):
        compare with ``config.gate_chi2``. This is the motion-model gate re-identification uses to tell
        whether a candidate is the lost object (``MotionGate``)."""
        track = self.tracks.get(int(obj_id))
        if track is None:
            raise KeyError(f"no 3-D track for object {obj_id} (tracks: {sorted(self.tracks)})")
        pose = self._current_pose(T_world_cam)
        z = np.asarray(point_cam, dtype=np.float64)
        R = pose[:3, :3]
        zw = R @ z + pose[:3, 3]
        x, P = track.at(float(t), self.config.accel_noise)
        S = P[:3, :3] + R @ measurement_covariance(z, self.camera, self.config) @ R.T
        S = S + extra_sigma_m**2 * np.eye(3)
        r = zw - x[:3]
        return float(r @ np.linalg.solve(S, r))

    def remove(self, obj_id: int) -> None:
        self.tracks.pop(int(obj_id), None)

    def reset(self) -> None:
        self.tracks.clear()
        self.world, self._pose = None, None

    # ---- filter steps --------------------------------------------------------------------------------
    def _current_pose(self, T_world_cam: np.ndarray | None) -> np.ndarray:
        if T_world_cam is not None and self.world:
            pose = np.asarray(T_world_cam, dtype=np.float64)
            if pose.shape != (4, 4) or not np.isfinite(pose).all():
                raise ValueError(f"T_world_cam must be a finite 4x4 matrix, got shape {pose.shape}")
            self._pose = pose
        if not self.world or self._pose is None:
            return np.eye(4)
        return self._pose

    def _truncation_var(self, track: Track3D, n: float, z: float, size: float) -> float:
        """Extra variance of a partly hidden object's centroid; updates the track's reference size."""
        visible = n * z * z
        track.visible_ref = max(visible, track.visible_ref * self.config.truncation_memory)
        if not (track.visible_ref > 0 and np.isfinite(size)):
            return 0.0
        fraction = visible / track.visible_ref
        if fraction < self.config.min_visible_fraction:
            return np.inf
        return float((self.config.truncation_gain * (1.0 - fraction) * size) ** 2)

    def _to_world(self, pose: np.ndarray) -> None:
        """Poses start arriving (e.g. ZED positional tracking after its first frames): move the tracks
        kept in the camera frame into the world, taking the camera-frame tracks as seen from this pose."""
        R, t = pose[:3, :3], pose[:3, 3]
        big = np.kron(np.eye(2), R)
        for track in self.tracks.values():
            track.x = np.r_[R @ track.x[:3] + t, R @ track.x[3:]]
            track.P = big @ track.P @ big.T
        self.world = True

    def _start(self, obj_id: int, zw: np.ndarray, Rw: np.ndarray, t: float) -> Track3D:
        P = np.zeros((6, 6))
        P[:3, :3] = Rw
        P[3:, 3:] = self.config.initial_velocity_sigma_mps**2 * np.eye(3)
        track = Track3D(obj_id, np.r_[zw, 0.0, 0.0, 0.0], P, t, t)
        self.tracks[obj_id] = track
        return track

    def _along_plane(self, track: Track3D, normal_w: np.ndarray) -> None:
        """Pseudo-measurement n . v = 0 (sigma ``plane_velocity_sigma_mps``): the object moves along its
        support plane."""
        sigma = self.config.plane_velocity_sigma_mps
        n_len = float(np.linalg.norm(normal_w))
        if not (sigma > 0 and n_len > 0):
            return
        H = np.r_[np.zeros(3), normal_w / n_len]
        S = float(H @ track.P @ H) + sigma**2
        K = track.P @ H / S
        track.x = track.x - K * float(H @ track.x)
        IKH = np.eye(6) - np.outer(K, H)
        track.P = IKH @ track.P @ IKH.T + sigma**2 * np.outer(K, K)

    def _correct_velocity(self, track: Track3D, vw: np.ndarray, Rv: np.ndarray, t: float) -> bool:
        """Propagate to ``t`` and fold in a velocity measurement if it passes the gate; True when used."""
        x, P = track.at(t, self.config.accel_noise)
        S = P[3:, 3:] + Rv
        r = vw - x[3:]
        track.x, track.P, track.t = x, P, t
        if r @ np.linalg.solve(S, r) > self.config.gate_chi2:
            return False
        K = np.linalg.solve(S, P[3:, :]).T
        track.x = x + K @ r
        IKH = np.eye(6)
        IKH[:, 3:] -= K
        track.P = IKH @ P @ IKH.T + K @ Rv @ K.T
        return True

    def _correct(self, track: Track3D, zw: np.ndarray, Rw: np.ndarray, t: float) -> bool:
        """Propagate to ``t`` and fold in the measurement if it passes the gate; True when accepted."""
        x, P = track.at(t, self.config.accel_noise)
        S = P[:3, :3] + Rw
        r = zw - x[:3]
        if r @ np.linalg.solve(S, r) > self.config.gate_chi2:
            track.rejections += 1
            if track.rejections >= self.config.max_rejections:
                self._start(track.id, zw, Rw, t)  # it really moved: restart there
                return True
            track.x, track.P, track.t = x, P, t
            return False
        K = np.linalg.solve(S, P[:3, :]).T  # P H^T S^-1 (S symmetric)
        track.x = x + K @ r
        IKH = np.eye(6)
        IKH[:, :3] -= K
        track.P = IKH @ P @ IKH.T + K @ Rw @ K.T  # Joseph form: stays symmetric positive
        track.t = track.last_seen = t
        track.updates += 1
        track.rejections = 0
        return True
