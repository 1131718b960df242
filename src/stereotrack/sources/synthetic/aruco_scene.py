"""Synthetic ArUco / ChArUco scenes for the depth-accuracy protocol (thesis §4.3, Figure 4.2).

Printed markers lie flat on a table and the camera looks down at them, moving vertically over the
working range, so ``stereotrack eval aruco`` can be checked against ground truth: with GT depth its
error is the ArUco pose error alone, with SGBM it adds the stereo error.

- ``aruco``: three 60 mm DICT_6X6_250 markers (ids 0-2) and one 150 mm DICT_7X7_250 marker (id 0), the
  two set-ups of the thesis, each printed on a white sheet (a quiet zone, as real prints have).
- ``charuco``: a 7x5 ChArUco board (30 mm squares, 22 mm DICT_5X5_250 markers).

Marker textures come from ``cv2.aruco.generateImageMarker`` / ``CharucoBoard.generateImage`` and are
registered in ``textures.TEXTURES`` under ``aruco_sheet`` / ``charuco_board`` when this module is
imported (catalog.py imports it to list the scenarios), so the generic renderer needs no change.
Each sheet is an object of the scene: its id appears in gt/masks and meta.json gives its pose and size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from stereotrack.sources.synthetic.meshes import Mesh
from stereotrack.sources.synthetic.scenes import ObjectSpec, Part, Scenario, Scene
from stereotrack.sources.synthetic.textures import TEXTURES

SHEET_THICKNESS_M = 0.0005
"""Paper on the table: thin enough that the sheet edge is no depth step worth measuring."""


@dataclass(frozen=True)
class MarkerSpec:
    """One printed marker of the ``aruco`` scene."""

    dictionary: str
    """OpenCV predefined dictionary name, e.g. ``DICT_6X6_250``."""
    marker_id: int
    """Id within the dictionary."""
    size_m: float
    """Side of the black square (what ``--marker-size`` means), metres."""
    xy: tuple[float, float]
    """Sheet centre on the table, world metres."""


ARUCO_MARKERS: tuple[MarkerSpec, ...] = (
    MarkerSpec("DICT_7X7_250", 0, 0.150, (-0.095, 0.0)),
    MarkerSpec("DICT_6X6_250", 0, 0.060, (0.055, -0.045)),
    MarkerSpec("DICT_6X6_250", 1, 0.060, (0.055, 0.045)),
    MarkerSpec("DICT_6X6_250", 2, 0.060, (0.145, 0.0)),
)
"""The ``aruco`` scene's markers: the thesis' two set-ups (60 mm 6x6, 150 mm 7x7) side by side."""

CHARUCO_BOARD: dict[str, Any] = {
    "squares": (7, 5),
    "square_m": 0.03,
    "marker_m": 0.022,
    "dictionary": "DICT_5X5_250",
}
"""The ``charuco`` scene's board: ``--charuco 7x5 --square 0.03 --marker-size 0.022 --dict DICT_5X5_250``."""

MARGIN_CELLS = 1.5
"""White quiet zone around each marker, in marker cells (detectors need contrast outside the border)."""
WORKING_RANGE_M = (0.25, 0.85)
"""Camera height range (far to near over the sequence); the thesis' arm reached 0.855 m."""


def dictionary(name: str) -> cv2.aruco.Dictionary:
    """An OpenCV predefined ArUco dictionary by name (``DICT_6X6_250``), with the known names on error."""
    known = [n for n in dir(cv2.aruco) if n.startswith("DICT_")]
    if name not in known:
        raise ValueError(f"unknown ArUco dictionary {name!r}; known: {', '.join(sorted(known))}")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def _cells(dict_name: str) -> int:
    return dictionary(dict_name).markerSize + 2  # data bits + the black border on both sides


def sheet_size_m(spec: MarkerSpec) -> float:
    """Side of the white sheet the marker is printed on."""
    cells = _cells(spec.dictionary)
    return spec.size_m * (cells + 2 * MARGIN_CELLS) / cells


def aruco_sheet(
    rng: np.random.Generator, dictionary_name: str = "DICT_6X6_250", marker_id: int = 0, px_per_cell: int = 48
) -> np.ndarray:
    """RGB texture of one marker with a white quiet zone; cell edges fall on texel edges (sharp print)."""
    cells = _cells(dictionary_name)
    side = cells * px_per_cell
    marker = cv2.aruco.generateImageMarker(dictionary(dictionary_name), int(marker_id), side, borderBits=1)
    pad = round(MARGIN_CELLS * px_per_cell)
    sheet = cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    # Paper is not pure white and ink not pure black; a faint grain gives stereo something on the paper.
    img: np.ndarray = (
        18
        + np.asarray(sheet, np.float32) * (225 / 255)
        + rng.normal(0, 2.0, np.shape(sheet)).astype(np.float32)
    )
    # No flip: with the quad's uvs below, texture row 0 lands at -y, which the camera sees at the top
    # of the image, so the marker reads right (a mirrored marker would not decode).
    return np.repeat(np.clip(np.rint(img), 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)


def make_charuco_board(spec: dict | None = None) -> cv2.aruco.CharucoBoard:
    """The OpenCV board object for a CHARUCO_BOARD-like spec."""
    s = CHARUCO_BOARD if spec is None else spec
    cols, rows = s["squares"]
    return cv2.aruco.CharucoBoard((cols, rows), s["square_m"], s["marker_m"], dictionary(s["dictionary"]))


def charuco_texture(rng: np.random.Generator, px_per_square: int = 96) -> np.ndarray:
    """RGB texture of the ``charuco`` board, one square margin of white paper on every side."""
    board = make_charuco_board()
    cols, rows = CHARUCO_BOARD["squares"]
    img = board.generateImage(
        ((cols + 2) * px_per_square, (rows + 2) * px_per_square), marginSize=px_per_square
    )
    paper: np.ndarray = (
        18 + img.astype(np.float32) * (225 / 255) + rng.normal(0, 2.0, np.shape(img)).astype(np.float32)
    )
    return np.repeat(np.clip(np.rint(paper), 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)


# Registered by name like the built-in textures; setdefault keeps a re-import harmless.
TEXTURES.setdefault("aruco_sheet", aruco_sheet)
TEXTURES.setdefault("charuco_board", charuco_texture)


def sheet_mesh(size_xy: tuple[float, float]) -> Mesh:
    """A single textured quad (the sheet's top face) at SHEET_THICKNESS_M above the table.

    One face, not a thin box: TinyRenderer z-fights between a box's top and bottom faces 0.5 mm apart.
    """
    hx, hy = size_xy[0] / 2, size_xy[1] / 2
    z = SHEET_THICKNESS_M
    vertices = np.array([[-hx, -hy, z], [hx, -hy, z], [hx, hy, z], [-hx, hy, z]])
    uvs = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    return Mesh(vertices, np.array([0, 1, 2, 0, 2, 3]), uvs, normals)


def _sheet(
    label: str, size_xy: tuple[float, float], texture: str, args: dict, xy: tuple[float, float]
) -> ObjectSpec:
    part = Part(sheet_mesh(size_xy), texture, args, specular=0.05)
    return ObjectSpec(label, (part,), np.array([xy[0], xy[1], 0.0]), 0.0)


def vertical_poses(
    rng: np.random.Generator,
    frames: int,
    target: tuple[float, float] = (0.02, 0.0),
    heights_m: tuple[float, float] = WORKING_RANGE_M,
    tilt_deg: float = 6.0,
) -> np.ndarray:
    """(F, 4, 4) T_world_cam: looking down at ``target`` (``tilt_deg`` off vertical), distance linear
    from heights_m[1] down to heights_m[0], so every depth bin gets about the same number of frames."""
    dist = np.linspace(heights_m[1], heights_m[0], max(frames, 1))
    tilt = np.deg2rad(tilt_deg + rng.uniform(-1, 1))
    back = np.array([0.0, -np.sin(tilt), np.cos(tilt)])  # camera on the -y side, slightly
    z_cam = -back
    y_cam = np.array([0.0, -1.0, 0.0]) - (np.array([0.0, -1.0, 0.0]) @ z_cam) * z_cam
    y_cam /= np.linalg.norm(y_cam)
    x_cam = np.cross(y_cam, z_cam)
    sway = rng.normal(0, 0.002, (len(dist), 2))  # an arm is never perfectly still
    poses = np.tile(np.eye(4), (len(dist), 1, 1))
    poses[:, :3, :3] = np.stack([x_cam, y_cam, z_cam], 1)
    look = np.c_[target[0] + sway[:, 0], target[1] + sway[:, 1], np.zeros(len(dist))]
    poses[:, :3, 3] = look + dist[:, None] * back
    return poses


def _aruco(rng: np.random.Generator, frames: int) -> Scene:
    objs = []
    for m in ARUCO_MARKERS:
        side = sheet_size_m(m)
        label = f"aruco {m.dictionary} id {m.marker_id} {m.size_m * 1000:.0f}mm"
        args = {"dictionary_name": m.dictionary, "marker_id": m.marker_id, "seed": int(rng.integers(1 << 30))}
        objs.append(_sheet(label, (side, side), "aruco_sheet", args, m.xy))
    return Scene("wood", tuple(objs), vertical_poses(rng, frames))


def _charuco(rng: np.random.Generator, frames: int) -> Scene:
    cols, rows = CHARUCO_BOARD["squares"]
    sq = CHARUCO_BOARD["square_m"]
    size = ((cols + 2) * sq, (rows + 2) * sq)
    label = f"charuco {cols}x{rows} {sq * 1000:.0f}mm {CHARUCO_BOARD['dictionary']}"
    board = _sheet(label, size, "charuco_board", {"seed": int(rng.integers(1 << 30))}, (0.0, 0.0))
    return Scene("wood", (board,), vertical_poses(rng, frames, target=(0.0, 0.0)))


SCENARIOS: dict[str, Scenario] = {
    "aruco": Scenario(
        "aruco",
        "ArUco markers (60 mm 6x6, 150 mm 7x7) flat on a table, camera moving down from 0.85 to 0.25 m",
        _aruco,
    ),
    "charuco": Scenario(
        "charuco",
        "a 7x5 ChArUco board (30 mm squares, DICT_5X5_250) on a table, camera moving down from 0.85 to 0.25 m",
        _charuco,
    ),
}
"""The scenarios this module adds to ``scenes.SCENARIOS``."""
