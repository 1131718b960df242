"""A simple parallel-gripper grasp frame per object, from its oriented box.

What it assumes (and nothing more): a two-finger parallel gripper, a grasp through the box centre,
fingers closing across the box's narrow horizontal side. With a support plane the approach is straight
down onto the table (against the plane normal) and the closing axis is the box's width axis; without
one the approach is along the camera ray to the box centre and the fingers close across the narrower
of the two box axes most perpendicular to it. No collision, friction or reachability check: this is the
frame a planner starts from, not a grasp planner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stereotrack.box3d import Box3D

__all__ = ["DEFAULT_STROKE_M", "Grasp", "grasp_from_box"]

DEFAULT_STROKE_M = 0.085
"""Default gripper stroke (maximum opening), m: a Robotiq 2F-85."""


@dataclass(frozen=True, eq=False)
class Grasp:
    """A grasp frame in the left camera frame."""

    position_m: np.ndarray
    """(3,) where the fingertips close: the box centre."""
    approach: np.ndarray
    """(3,) unit direction the gripper moves in (down onto the plane, or along the camera ray)."""
    closing_axis: np.ndarray
    """(3,) unit axis the fingers close along (perpendicular to ``approach``)."""
    width_m: float
    """Opening needed: the box's extent along the closing axis (add your own clearance)."""
    exceeds_stroke: bool
    """True when ``width_m`` is more than the gripper stroke: this object cannot be grasped this way."""

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) gripper frame, columns (closing axis, approach x closing, approach): z along the
        approach as in ROS tool frames."""
        return np.stack([self.closing_axis, np.cross(self.approach, self.closing_axis), self.approach], 1)

    def to_dict(self, decimals: int = 4) -> dict[str, object]:
        return {
            "position": np.round(self.position_m, decimals).tolist(),
            "approach": np.round(self.approach, 5).tolist(),
            "closing_axis": np.round(self.closing_axis, 5).tolist(),
            "width": round(float(self.width_m), decimals),
            "exceeds_stroke": bool(self.exceeds_stroke),
        }


def grasp_from_box(box: Box3D, stroke_m: float = DEFAULT_STROKE_M) -> Grasp:
    """The :class:`Grasp` of a box (see the module docstring for what is assumed)."""
    if not stroke_m > 0:
        raise ValueError(f"grasp_from_box: stroke_m must be > 0, got {stroke_m}")
    rot, size = np.asarray(box.rotation), np.asarray(box.size_m)
    if box.on_plane:
        approach = -rot[:, 2]  # down, onto the table
        k = 1  # the width axis: support boxes are (length, width, height)
    else:
        c = np.asarray(box.center_m, dtype=np.float64)
        approach = c / np.linalg.norm(c)
        along = np.abs(approach @ rot)  # |cos| of each box axis with the approach
        side = np.argsort(along)[:2]  # the two axes most perpendicular to it
        k = int(side[np.argmin(size[side])])
    closing = rot[:, k] - (rot[:, k] @ approach) * approach
    closing /= np.linalg.norm(closing)
    if closing[0] < 0:  # a fixed sign: +x (image right) half-space
        closing = -closing
    width = float(size[k])
    return Grasp(
        np.asarray(box.center_m, dtype=np.float64).copy(), approach, closing, width, width > stroke_m
    )
