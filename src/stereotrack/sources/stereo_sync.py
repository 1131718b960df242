"""Stereo pairs from ROS image streams: match left/right (+ depth) by header stamp, build StereoFrames.

Shared by the bag source (messages in recording order) and the ROS 2 node (messages as they arrive).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from stereotrack import ros_codec
from stereotrack.camera import StereoCamera
from stereotrack.frame import StereoFrame

Pair = tuple[float, Any, Any, Any | None]
"""(stamp s, left msg, right msg, depth msg or None)."""


class StereoSync:
    """Pairs left and right images whose stamps differ by at most ``tolerance_s``, then attaches depth.

    ``push`` returns the pairs that became complete. Stamps of one topic rise, so when the oldest
    left and right differ by more than the tolerance the older one can never be paired: it is dropped
    and counted. With depth, a pair takes the first depth within the tolerance of its stamp, waiting
    for it until a depth newer than stamp + tolerance has arrived (then it goes without) or ``finish``.
    """

    def __init__(self, tolerance_s: float, has_depth: bool) -> None:
        self.tolerance_s = tolerance_s
        self.has_depth = has_depth
        self.dropped: dict[str, int] = {"left": 0, "right": 0, "depth": 0}
        self._q: dict[str, collections.deque[tuple[float, Any]]] = {
            r: collections.deque() for r in self.dropped
        }
        self._ready: collections.deque[tuple[float, Any, Any]] = collections.deque()
        self._depth_seen = -np.inf

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def _drop(self, role: str) -> None:
        self._q[role].popleft()
        self.dropped[role] += 1

    def push(self, role: str, stamp: float, msg: Any) -> list[Pair]:
        tol = self.tolerance_s
        self._q[role].append((stamp, msg))
        if role == "depth":
            self._depth_seen = max(self._depth_seen, stamp)
        L, R = self._q["left"], self._q["right"]
        while L and R:
            dt = L[0][0] - R[0][0]
            if abs(dt) <= tol:
                (ts, lm), (_, rm) = L.popleft(), R.popleft()
                self._ready.append((ts, lm, rm))
            else:
                self._drop("left" if dt < 0 else "right")
        return self._flush(final=False)

    def finish(self) -> list[Pair]:
        """The pairs still waiting for depth; every unpaired message left is counted as dropped."""
        out = self._flush(final=True)
        for role, q in self._q.items():
            while q:
                self._drop(role)
        return out

    def _flush(self, final: bool) -> list[Pair]:
        out: list[Pair] = []
        tol, D = self.tolerance_s, self._q["depth"]
        while self._ready:
            ts = self._ready[0][0]
            while D and D[0][0] < ts - tol:
                self._drop("depth")
            matched = bool(D) and abs(D[0][0] - ts) <= tol
            # without a matching depth yet, wait until depth has moved past this stamp (or the end)
            if self.has_depth and not (matched or final or self._depth_seen > ts + tol):
                break
            _, lm, rm = self._ready.popleft()
            out.append((ts, lm, rm, D.popleft()[1] if matched else None))
        return out


def _is_rectified(info: dict[str, Any]) -> bool:
    return bool(np.allclose(info["D"], 0) and np.allclose(info["R"], np.eye(3), atol=1e-9))


def camera_from_infos(left: dict[str, Any], right: dict[str, Any], where: str) -> StereoCamera:
    """The rectified camera from the two projection matrices (P[0,3] of the right = -fx * baseline)."""
    Pl, Pr = left["P"], right["P"]
    if left["size"] != right["size"]:
        raise ValueError(
            f"{where}: left camera_info is {left['size']}, right is {right['size']}; they must match"
        )
    if Pl[0, 0] <= 0:
        raise ValueError(f"{where}: left camera_info has no projection matrix P (P[0,0] = {Pl[0, 0]})")
    baseline = -float(Pr[0, 3]) / float(Pr[0, 0])
    if not baseline > 0:
        raise ValueError(
            f"{where}: right camera_info P[0,3] = {Pr[0, 3]} carries no positive baseline (expected -fx * baseline); "
            "is it the right camera of the pair?"
        )
    w, h = left["size"]
    return StereoCamera(
        fx=float(Pl[0, 0]),
        fy=float(Pl[1, 1]),
        cx=float(Pl[0, 2]),
        cy=float(Pl[1, 2]),
        baseline_m=baseline,
        width=w,
        height=h,
        doffs=float(Pr[0, 2] - Pl[0, 2]),
    )


def rectify_maps(left: dict[str, Any], right: dict[str, Any]) -> tuple[np.ndarray, ...]:
    """Remap tables from the infos' own K, D, R, P (what ROS image_proc does), raw pixel -> rectified."""
    maps: list[np.ndarray] = []
    for info in (left, right):
        fisheye = info["model"] == "equidistant"
        init = cv2.fisheye.initUndistortRectifyMap if fisheye else cv2.initUndistortRectifyMap
        d = info["D"][:4] if fisheye else info["D"]
        mx, my = init(info["K"], d, info["R"], info["P"][:, :3], info["size"], cv2.CV_32FC1)
        maps += [mx, my]
    return tuple(maps)


@dataclass
class FrameBuilder:
    """Turns paired messages into StereoFrames: decode, check sizes, rectify a raw pair, decode depth."""

    camera: StereoCamera
    """The rectified camera (from the infos' P)."""
    maps: tuple[np.ndarray, ...] | None
    """Rectification maps for a raw pair; None when the images are already rectified."""
    names: dict[str, str] = field(default_factory=dict)
    """Role -> topic, for error messages."""
    where: str = ""
    """The bag or node, for error messages."""

    @classmethod
    def from_infos(
        cls,
        left: dict[str, Any],
        right: dict[str, Any],
        rectify: bool | None,
        names: dict[str, str],
        where: str,
    ) -> FrameBuilder:
        if rectify is None:
            rectify = not (_is_rectified(left) and _is_rectified(right))
        maps = rectify_maps(left, right) if rectify else None
        return cls(camera_from_infos(left, right, where), maps, names, where)

    def __call__(self, index: int, pair: Pair) -> StereoFrame:
        ts, lm, rm, dm = pair
        cam = self.camera
        left, right = ros_codec.image_to_rgb(lm), ros_codec.image_to_rgb(rm)
        size = (cam.height, cam.width)
        for role, img in (("left", left), ("right", right)):
            if img.shape[:2] != size:
                raise ValueError(
                    f"{self.where}: {self.names.get(role, role)} image is {img.shape[1]}x{img.shape[0]}, its "
                    f"camera_info says {cam.width}x{cam.height}"
                )
        if self.maps is not None:
            lx, ly, rx, ry = self.maps
            left = cv2.remap(left, lx, ly, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            right = cv2.remap(right, rx, ry, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        depth = None
        if dm is not None:
            depth = ros_codec.depth_to_metres(dm)
            if depth.shape != size:
                raise ValueError(
                    f"{self.where}: depth {self.names.get('depth', 'depth')} is {depth.shape[1]}x{depth.shape[0]}, "
                    f"the left image {cam.width}x{cam.height}; use depth registered to the left camera or turn depth "
                    "off (--topics depth=)"
                )
        return StereoFrame(left, right, cam, index=index, timestamp=ts, depth=depth)
