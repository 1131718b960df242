"""Scenario definitions: which objects stand where, how they move, and the camera's approach.

A scenario is a pure function ``build(rng, frames) -> Scene``: no pybullet here, only geometry
(meshes, textures by name, per-frame object positions and camera poses), so scenes are testable
and the renderer stays generic. World frame: z up, table top at z = 0, objects near the origin.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stereotrack.sources.synthetic.meshes import Mesh, box_mesh, lathe_shell, radial_mesh, tube_mesh

TABLE_SIZE_M = (3.0, 3.0, 0.04)
"""Large enough that the table fills the view from 0.9 m (the view is ~1.7 m wide there)."""
TABLE_TILE_M = 0.6
"""Table textures repeat every 0.6 m: the repeat (>= 190 px at 0.9 m) is far beyond any disparity range."""
HIDDEN = np.array([0.0, 0.0, -50.0])
"""Where an object that is out of the scene is parked (under the table, never rendered in view)."""
NOMINAL_FPS = 30.0
"""Frame rate the moving scenarios' speeds are stated at (paths are per frame; meta.json's GT velocities
use the recording's real fps)."""
SLIDE_SPEED_MPS = 0.10
"""Speed of the sliding cup in the ``moving`` scenario at NOMINAL_FPS, m/s."""


@dataclass(frozen=True, eq=False)
class Part:
    """One visual piece of an object (a pybullet link): a mesh in the object frame and its texture."""

    mesh: Mesh
    texture: str
    """A name in ``textures.TEXTURES``."""
    texture_args: dict[str, Any] = field(default_factory=dict)
    alpha: float = 1.0
    """Opacity; < 1 is composited over the background (TinyRenderer has no alpha blending)."""
    specular: float = 0.1
    """Specular strength (0 matte .. 1 glossy)."""


@dataclass(frozen=True, eq=False)
class ObjectSpec:
    """A labelled object: parts in its own frame (origin on the table under its centre, z up)."""

    label: str
    parts: tuple[Part, ...]
    position: np.ndarray
    """(3,) rest position of the object frame in the world."""
    yaw: float = 0.0
    """Rotation about world z, radians."""
    path: np.ndarray | None = None
    """(F, 3) per-frame positions for moving objects (rows equal to HIDDEN: out of the scene)."""

    def position_at(self, frame: int) -> np.ndarray:
        return self.position if self.path is None else self.path[frame]

    @property
    def extent(self) -> np.ndarray:
        """Axis-aligned size (dx, dy, dz) in the object frame, metres."""
        v = np.concatenate([p.mesh.vertices for p in self.parts])
        return v.max(axis=0) - v.min(axis=0)

    @property
    def centre_offset(self) -> np.ndarray:
        """Centre of the bounding box in the object frame."""
        v = np.concatenate([p.mesh.vertices for p in self.parts])
        return (v.max(axis=0) + v.min(axis=0)) / 2


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything the renderer needs for one sequence."""

    table_texture: str
    objects: tuple[ObjectSpec, ...]
    poses: np.ndarray
    """(F, 4, 4) T_world_cam of the left camera (OpenCV optical frame: x right, y down, z forward)."""
    table_size: tuple[float, float, float] = TABLE_SIZE_M
    table_seed: int = 0
    """Seed of the table texture (the source sets it from the config seed)."""


@dataclass(frozen=True)
class Scenario:
    """A named test case."""

    name: str
    description: str
    build: Callable[[np.random.Generator, int], Scene]


# ---- objects ----------------------------------------------------------------------------------------------
def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _seed(rng: np.random.Generator) -> int:
    return int(rng.integers(0, 2**31 - 1))


def make_apple(rng: np.random.Generator, variety: str = "red", radius: float = 0.038) -> ObjectSpec:
    """A slightly squat, lobed apple with a stem; origin at its lowest point."""
    r = radius * rng.uniform(0.93, 1.07)
    theta = np.linspace(0.0, np.pi, 22)
    rad = r * np.sin(theta) * (1 + 0.04 * np.sin(theta))
    z = r * 0.92 * (1 - np.cos(theta))
    z -= 0.22 * r * np.exp(-(((theta - np.pi) / 0.4) ** 2))  # stem cavity
    z += 0.08 * r * np.exp(-((theta / 0.35) ** 2))  # calyx dimple
    z -= z.min()
    lobe_phase = rng.uniform(0, 2 * np.pi)
    body = radial_mesh(
        np.stack([rad, z], 1), outline=lambda phi: 1 + 0.025 * np.cos(5 * phi + lobe_phase), segments=32
    )
    top = z[-1]
    bend = rng.uniform(-0.004, 0.004)
    stem_path = np.stack([np.linspace(0, bend, 6), np.zeros(6), top + np.linspace(-0.004, 0.016, 6)], 1)
    stem = tube_mesh(stem_path, np.r_[0.0025, np.full(4, 0.0022), 0.0], sides=6)
    return ObjectSpec(
        "apple",
        (
            Part(body, "apple", {"variety": variety, "seed": _seed(rng)}, specular=0.35),
            Part(stem, "solid", {"rgb": (90, 60, 30), "seed": _seed(rng)}),
        ),
        np.zeros(3),
    )


def _banana_tube(rng: np.random.Generator, length: float, curve_radius: float) -> Mesh:
    """One banana lying on its side: an arc in the xy-plane, tips lifted, ridged cross-section."""
    span = length / curve_radius
    s = np.linspace(0.0, 1.0, 24)
    ang = (s - 0.5) * span
    x, y = curve_radius * np.sin(ang), curve_radius * (1 - np.cos(ang))
    y -= y.mean()
    r_max = 0.017 * rng.uniform(0.92, 1.08)
    radii = r_max * np.clip(np.sin(np.pi * s), 0, 1) ** 0.45
    radii[0] = 0.0
    radii[1] = min(radii[1], 0.005)  # the stem end is thin
    radii[-1] = 0.0
    z = r_max + 0.012 * (2 * s - 1) ** 2
    return tube_mesh(np.stack([x, y, z], 1), radii, sides=10, ridge=0.12)


def make_banana(rng: np.random.Generator, label: str = "banana") -> ObjectSpec:
    mesh = _banana_tube(rng, 0.19 * rng.uniform(0.95, 1.05), 0.14)
    return ObjectSpec(label, (Part(mesh, "banana", {"seed": _seed(rng)}, specular=0.2),), np.zeros(3))


def make_banana_bunch(rng: np.random.Generator, count: int = 4) -> ObjectSpec:
    """Bananas fanned from a common crown, slightly stacked so they overlap like a real bunch."""
    parts = []
    for i in range(count):
        fan = (i - (count - 1) / 2) * 0.14
        mesh = _banana_tube(rng, 0.18 * rng.uniform(0.95, 1.05), 0.14)
        # Shift so the stem end sits at the crown, fan around it, stack alternate ones a bit higher.
        stem_end = mesh.vertices[0]
        rot = _rot_z(fan)
        offset = np.array([0.0, 0.0, 0.012 * (i % 2)]) - rot @ stem_end + np.array([-0.09, 0.0, 0.0])
        parts.append(Part(mesh.transformed(rot, offset), "banana", {"seed": _seed(rng)}, specular=0.2))
    crown = box_mesh((0.025, 0.03, 0.02)).transformed(np.eye(3), np.array([-0.095, 0.0, 0.02]))
    parts.append(Part(crown, "solid", {"rgb": (80, 70, 30), "seed": _seed(rng)}))
    return ObjectSpec("banana bunch", tuple(parts), np.zeros(3))


def make_bottle(rng: np.random.Generator) -> ObjectSpec:
    """A 0.5 l PET bottle lying on its side: clear body (translucent), opaque label band and cap."""
    profile = np.array(
        [
            [0.0, 0.0],
            [0.029, 0.0],
            [0.033, 0.006],
            [0.033, 0.14],
            [0.031, 0.16],
            [0.022, 0.185],
            [0.0145, 0.2],
            [0.0145, 0.206],
            [0.0, 0.206],
        ]
    )
    body = radial_mesh(profile, segments=32)
    label = radial_mesh(np.array([[0.0335, 0.045], [0.0335, 0.115]]), segments=32)
    cap = radial_mesh(np.array([[0.0, 0.2], [0.0165, 0.2], [0.0165, 0.222], [0.0, 0.222]]), segments=20)
    # Lie it down: bottle axis along x, resting on the table, centred on the origin.
    rot = _rot_y(np.pi / 2)
    shift = np.array([-0.111, 0.0, 0.033])
    parts = (
        Part(body.transformed(rot, shift), "plastic_clear", {"seed": _seed(rng)}, alpha=0.35, specular=0.9),
        Part(label.transformed(rot, shift), "bottle_label", {"seed": _seed(rng)}, specular=0.3),
        Part(cap.transformed(rot, shift), "solid", {"rgb": (30, 90, 200), "seed": _seed(rng)}, specular=0.3),
    )
    return ObjectSpec("plastic bottle", parts, np.zeros(3))


def make_controller(rng: np.random.Generator) -> ObjectSpec:
    """A black gamepad: lobed body with two grips, thumbsticks, d-pad and face buttons (dark grey)."""

    def outline(phi: np.ndarray) -> np.ndarray:
        a, b = 0.075, 0.042
        ellipse = a * b / np.sqrt((b * np.cos(phi)) ** 2 + (a * np.sin(phi)) ** 2)
        grips = sum(
            0.03 * np.exp(-((((phi - c + np.pi) % (2 * np.pi) - np.pi) / 0.3) ** 2)) for c in (-2.2, -0.94)
        )
        return ellipse + grips

    prof = np.array(
        [[0.0, 0.0], [0.85, 0.0], [0.97, 0.008], [1.0, 0.018], [0.96, 0.03], [0.8, 0.036], [0.0, 0.037]]
    )
    body = radial_mesh(prof, outline=outline, segments=48)
    parts = [Part(body, "matte_dark", {"base": (34, 34, 37), "grain": 7.0, "seed": _seed(rng)}, specular=0.3)]
    knob = radial_mesh(np.array([[0.0, 0.0], [0.011, 0.0], [0.011, 0.012], [0.0, 0.012]]), segments=16)
    for x, y in ((-0.035, 0.005), (0.018, -0.018)):
        parts.append(
            Part(knob.transformed(np.eye(3), np.array([x, y, 0.03])), "solid", {"rgb": (55, 55, 60)})
        )
    button = radial_mesh(np.array([[0.0, 0.0], [0.0055, 0.0], [0.0055, 0.006], [0.0, 0.006]]), segments=12)
    for dx, dy in ((0, 0.01), (0.01, 0), (0, -0.01), (-0.01, 0)):
        pos = np.array([0.042 + dx, 0.008 + dy, 0.032])
        parts.append(Part(button.transformed(np.eye(3), pos), "solid", {"rgb": (70, 70, 75)}, specular=0.5))
    for size in ((0.022, 0.007, 0.005), (0.007, 0.022, 0.005)):
        dpad = box_mesh(size).transformed(np.eye(3), np.array([-0.018, -0.018, 0.035]))
        parts.append(Part(dpad, "solid", {"rgb": (50, 50, 54)}))
    return ObjectSpec("controller", tuple(parts), np.zeros(3))


def make_cup(rng: np.random.Generator) -> ObjectSpec:
    """A black ceramic mug (open top, handle)."""
    outer = np.array([[0.0, 0.0], [0.034, 0.0], [0.036, 0.004], [0.04, 0.095]])
    inner = np.array([[0.036, 0.095], [0.031, 0.012], [0.0, 0.012]])
    shell = lathe_shell(outer, inner, segments=36)
    t = np.linspace(-np.pi / 2, np.pi / 2, 12)
    handle_path = np.stack([0.037 + 0.028 * np.cos(t), np.zeros_like(t), 0.05 + 0.03 * np.sin(t)], 1)
    handle = tube_mesh(handle_path, np.full(12, 0.0055), sides=8)
    tex = {"base": (26, 26, 28), "grain": 5.0, "seed": _seed(rng)}
    return ObjectSpec(
        "cup", (Part(shell, "matte_dark", tex, specular=0.5), Part(handle, "matte_dark", tex)), np.zeros(3)
    )


def make_box(rng: np.random.Generator, size: tuple[float, float, float] = (0.2, 0.07, 0.26)) -> ObjectSpec:
    mesh = box_mesh(size, texels_per_m=1 / max(size)).transformed(
        np.eye(3), np.array([0.0, 0.0, size[2] / 2])
    )
    return ObjectSpec("box", (Part(mesh, "cardboard", {"seed": _seed(rng)}),), np.zeros(3))


def _place(
    obj: ObjectSpec,
    rng: np.random.Generator,
    xy: tuple[float, float],
    yaw: float | None = None,
    jitter: float = 0.004,
    z: float = 0.0,
) -> ObjectSpec:
    """Put an object at xy (+ a small seeded jitter), yaw (random when None)."""
    pos = np.array([xy[0], xy[1], z]) + np.r_[rng.uniform(-jitter, jitter, 2), 0.0]
    return ObjectSpec(obj.label, obj.parts, pos, rng.uniform(0, 2 * np.pi) if yaw is None else yaw)


def object_poses(scene: Scene, fps: float) -> dict[str, dict[str, dict[str, Any]]]:
    """Ground-truth pose of every object in every frame it is in the scene (world frame, z up).

    ``{"<frame>": {"<object id>": {"position_m": [x, y, z], "yaw_rad": a, "velocity_mps": [vx, vy, vz]}}}``
    with object ids 1.. in scene order (the GT instance ids). ``position_m`` is the centre of the object's
    bounding box (so its bottom is at ``z - size_z / 2``); velocities are central differences of the
    per-frame path times ``fps`` (exact for the constant-speed paths), one-sided where a neighbour frame has
    the object out of the scene, zero for objects at rest.
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    n = len(scene.poses)
    for k, obj in enumerate(scene.objects):
        c, s = np.cos(obj.yaw), np.sin(obj.yaw)
        offset = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]) @ obj.centre_offset
        pos = np.array([obj.position_at(i) for i in range(n)], dtype=np.float64)
        inside = ~np.all(pos == HIDDEN, axis=1)
        for i in np.flatnonzero(inside):
            lo = i - 1 if i > 0 and inside[i - 1] else i
            hi = i + 1 if i + 1 < n and inside[i + 1] else i
            vel = (pos[hi] - pos[lo]) * fps / (hi - lo) if hi > lo else np.zeros(3)
            out.setdefault(str(i), {})[str(k + 1)] = {
                "position_m": (pos[i] + offset).round(6).tolist(),
                "yaw_rad": round(float(obj.yaw), 6),
                "velocity_mps": vel.round(6).tolist(),
            }
    return out


# ---- camera ---------------------------------------------------------------------------------------------
def approach_poses(
    rng: np.random.Generator,
    frames: int,
    target: tuple[float, float] = (0.0, 0.0),
    start_m: float = 0.9,
    end_m: float = 0.3,
    tilt_deg: float = 20.0,
    azimuth_deg: float = -90.0,
) -> np.ndarray:
    """A gripper-mounted camera approaching a table point: (F, 4, 4) T_world_cam.

    The camera looks at ``target`` from ``tilt_deg`` off vertical (from the ``azimuth_deg`` side), its
    distance easing from start_m to end_m, with a small seeded lateral sway as an arm would give.
    """
    t = np.linspace(0.0, 1.0, max(frames, 1))
    dist = start_m + (end_m - start_m) * (1 - (1 - t) ** 1.5)
    phase = rng.uniform(0, 2 * np.pi, 2)
    sway = 0.012 * np.stack([np.sin(2 * np.pi * t + phase[0]), np.sin(1.5 * np.pi * t + phase[1])], 1)
    tilt = np.deg2rad(tilt_deg + rng.uniform(-2, 2))
    az = np.deg2rad(azimuth_deg + rng.uniform(-5, 5))
    back = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
    poses = np.zeros((len(t), 4, 4))
    for i in range(len(t)):
        look = np.array([target[0] + sway[i, 0], target[1] + sway[i, 1], 0.0])
        z_cam = -back
        down = np.array([back[0], back[1], 0.0])  # image down = towards the camera's side of the table
        down = down - (down @ z_cam) * z_cam
        if np.linalg.norm(down) < 1e-6:
            down = np.array([0.0, -1.0, 0.0]) - z_cam[1] * z_cam
        y_cam = down / np.linalg.norm(down)
        x_cam = np.cross(y_cam, z_cam)
        poses[i, :3, :3] = np.stack([x_cam, y_cam, z_cam], 1)
        poses[i, :3, 3] = look + dist[i] * back
        poses[i, 3, 3] = 1.0
    return poses


def look_at_pose(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """4x4 T_world_cam of a camera at ``eye`` looking at ``target``, image rows pointing down the
    table's slope towards the camera (OpenCV optical frame: x right, y down, z forward)."""
    eye, target = np.asarray(eye, dtype=np.float64), np.asarray(target, dtype=np.float64)
    z_cam = (target - eye) / np.linalg.norm(target - eye)
    down = np.array([-z_cam[0], -z_cam[1], 0.0])  # horizontal, from the target back to the camera
    if np.linalg.norm(down) < 1e-6:
        down = np.array([0.0, -1.0, 0.0])
    y_cam = down - (down @ z_cam) * z_cam
    y_cam /= np.linalg.norm(y_cam)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([np.cross(y_cam, z_cam), y_cam, z_cam], 1)
    pose[:3, 3] = eye
    return pose


def orbit_poses(
    frames: int,
    target: tuple[float, float] = (0.0, 0.0),
    distance_m: float = 0.6,
    tilt_deg: float = 45.0,
    azimuth_deg: float = -90.0,
    deg_per_frame: float = 1.5,
) -> np.ndarray:
    """(F, 4, 4) T_world_cam of a camera circling ``target`` at a constant distance and tilt off vertical,
    its azimuth turning ``deg_per_frame`` per frame (45 deg/s at NOMINAL_FPS) centred on ``azimuth_deg``
    (an arm looking at the table from several sides)."""
    az = np.deg2rad(azimuth_deg + deg_per_frame * (np.arange(max(frames, 1)) - (max(frames, 1) - 1) / 2))
    tilt = np.deg2rad(tilt_deg)
    look = np.array([target[0], target[1], 0.0])
    return np.stack(
        [
            look_at_pose(
                look
                + distance_m * np.array([np.sin(tilt) * np.cos(a), np.sin(tilt) * np.sin(a), np.cos(tilt)]),
                look,
            )
            for a in az
        ]
    )


# ---- scenarios ------------------------------------------------------------------------------------------
def _apple(rng: np.random.Generator, frames: int) -> Scene:
    objs = (
        _place(make_apple(rng, "red"), rng, (-0.05, 0.0)),
        _place(make_apple(rng, "green"), rng, (0.055, 0.01)),
    )
    return Scene("wood", objs, approach_poses(rng, frames))


def _bottle(rng: np.random.Generator, frames: int) -> Scene:
    objs = (_place(make_bottle(rng), rng, (0.0, 0.0), yaw=rng.uniform(-0.3, 0.3)),)
    return Scene("white_table", objs, approach_poses(rng, frames))


def _controller_dark(rng: np.random.Generator, frames: int) -> Scene:
    objs = (_place(make_controller(rng), rng, (0.0, 0.0), yaw=rng.uniform(-0.4, 0.4)),)
    return Scene("black_table", objs, approach_poses(rng, frames))


def _cup_dark(rng: np.random.Generator, frames: int) -> Scene:
    objs = (_place(make_cup(rng), rng, (0.0, 0.0)),)
    return Scene("black_table", objs, approach_poses(rng, frames, end_m=0.35))


def _fruit_1(rng: np.random.Generator, frames: int) -> Scene:
    # Centres ~2 cm further apart than the fruit sizes: close together, never touching (jitter 4 mm).
    objs = (
        _place(make_apple(rng, "red"), rng, (-0.07, 0.035)),
        _place(make_apple(rng, "green"), rng, (0.03, 0.045)),
        _place(make_apple(rng, "red"), rng, (-0.035, -0.055)),
        _place(make_banana(rng), rng, (0.115, -0.03), yaw=np.pi / 2 + rng.uniform(-0.1, 0.1)),
    )
    return Scene("wood", objs, approach_poses(rng, frames))


def _fruit_2(rng: np.random.Generator, frames: int) -> Scene:
    r = 0.0395  # apple spacing ~ one diameter: densely packed, touching at most
    objs = (
        _place(make_apple(rng, "red"), rng, (-r, r), jitter=0.002),
        _place(make_apple(rng, "green"), rng, (r, r), jitter=0.002),
        _place(make_apple(rng, "red"), rng, (-r, -r), jitter=0.002),
        _place(make_apple(rng, "red"), rng, (r, -r), jitter=0.002),
        _place(
            make_banana(rng, "single banana"), rng, (0.0, -0.1), yaw=rng.uniform(-0.15, 0.15), jitter=0.002
        ),
        _place(
            make_banana_bunch(rng), rng, (0.145, 0.0), yaw=np.pi / 2 + rng.uniform(-0.1, 0.1), jitter=0.002
        ),
    )
    return Scene("wood", objs, approach_poses(rng, frames, target=(0.03, -0.01), end_m=0.33))


def fruit3_entry_frame(frames: int) -> int:
    """First frame in which fruit-3's late apple is in the scene (after the first third)."""
    return -(-frames // 3)


def _fruit_3(rng: np.random.Generator, frames: int) -> Scene:
    ra = 0.038
    # Two touching apples and a third resting raised behind them: they overlap in the image.
    pile = (
        _place(make_apple(rng, "red"), rng, (-ra - 0.005, 0.0), jitter=0.001),
        _place(make_apple(rng, "red"), rng, (ra + 0.005, 0.0), jitter=0.001),
        _place(make_apple(rng, "green"), rng, (0.0, 0.056), jitter=0.001, z=0.028),
    )
    bunch = _place(make_banana_bunch(rng), rng, (0.0, -0.11), yaw=rng.uniform(-0.2, 0.2))
    poses = approach_poses(rng, frames, target=(0.01, -0.035), end_m=0.34)
    # The late apple rolls in along +x from outside the view towards its place beside the pile.
    late = make_apple(rng, "red")
    final = np.array([0.135, 0.02, 0.0])
    start = final + np.array([0.45, 0.0, 0.0])  # outside the view at that distance (tests check it)
    t0 = fruit3_entry_frame(frames)
    path = np.tile(HIDDEN, (frames, 1))
    n_move = max(1, frames // 4)
    for i in range(t0, frames):
        a = min(1.0, (i - t0 + 1) / n_move)
        path[i] = start + (final - start) * (1 - (1 - a) ** 2)
    late = ObjectSpec(late.label, late.parts, final, rng.uniform(0, 2 * np.pi), path)
    return Scene("wood", (*pile, bunch, late), poses)


def _occlusion(rng: np.random.Generator, frames: int) -> Scene:
    box = _place(make_box(rng), rng, (0.0, 0.0), yaw=0.0, jitter=0.0)
    banana = _place(make_banana(rng), rng, (-0.05, -0.12), yaw=rng.uniform(-0.2, 0.2))
    apple = make_apple(rng, "red")
    poses = approach_poses(rng, frames, target=(0.0, -0.02), end_m=0.55, tilt_deg=35.0)
    # The apple rolls along x behind the box (on the side away from the camera), 0.4 m over the
    # sequence whatever its length, so it is hidden for the middle ~quarter of the frames.
    y_behind = 0.035 + 0.005 + 0.038
    xs = np.linspace(-0.2, 0.2, frames) if frames > 1 else np.zeros(1)
    path = np.stack([xs, np.full(frames, y_behind), np.zeros(frames)], 1)
    apple = ObjectSpec(apple.label, apple.parts, path[0], rng.uniform(0, 2 * np.pi), path)
    return Scene("wood", (apple, box, banana), poses)


def _moving(rng: np.random.Generator, frames: int) -> Scene:
    # A cup slides at constant speed along +x in front of a box and an apple at rest; the camera is
    # fixed (an arm waiting over a conveyor), so all apparent motion is the cup's.
    box = _place(make_box(rng, (0.16, 0.06, 0.2)), rng, (-0.02, 0.1), yaw=rng.uniform(-0.3, 0.3))
    apple = _place(make_apple(rng, "green"), rng, (0.12, 0.08))
    cup = make_cup(rng)
    step = SLIDE_SPEED_MPS / NOMINAL_FPS
    xs = (np.arange(frames) - (frames - 1) / 2) * step
    path = np.stack([xs, np.full(frames, -0.05), np.zeros(frames)], 1)
    cup = ObjectSpec(cup.label, cup.parts, path[0], rng.uniform(0, 2 * np.pi), path)
    pose = look_at_pose(np.array([0.0, -0.42, 0.42]), np.array([0.0, 0.02, 0.0]))
    return Scene("wood", (cup, box, apple), np.repeat(pose[None], frames, axis=0))


def _orbit(rng: np.random.Generator, frames: int) -> Scene:
    # Objects at rest; the camera circles them a quarter turn: camera motion only, nothing moves.
    objs = (
        _place(make_box(rng, (0.14, 0.06, 0.18)), rng, (-0.1, 0.05), yaw=rng.uniform(-0.4, 0.4)),
        _place(make_cup(rng), rng, (0.09, 0.07)),
        _place(make_bottle(rng), rng, (0.0, -0.08), yaw=rng.uniform(-0.4, 0.4)),
        _place(make_apple(rng, "red"), rng, (0.12, -0.06)),
    )
    return Scene("wood", objs, orbit_poses(frames, target=(0.0, 0.0), distance_m=0.62, tilt_deg=42.0))


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("apple", "two bright apples on a wood table (simple)", _apple),
        Scenario("bottle", "a translucent plastic bottle lying on a white table", _bottle),
        Scenario("controller-dark", "a black game controller on a black table", _controller_dark),
        Scenario("cup-dark", "a black cup on a black table", _cup_dark),
        Scenario("fruit-1", "three apples and a banana close together, not touching", _fruit_1),
        Scenario("fruit-2", "four apples, a single banana and a banana bunch, densely packed", _fruit_2),
        Scenario(
            "fruit-3",
            "three overlapping apples and a banana bunch; a fourth apple rolls in after the first third",
            _fruit_3,
        ),
        Scenario(
            "occlusion", "an apple rolls behind a tall box (hidden mid-sequence) and out again", _occlusion
        ),
        Scenario(
            "moving",
            f"a cup slides across the table at {SLIDE_SPEED_MPS * 100:.0f} cm/s past a box and an apple; "
            "fixed camera",
            _moving,
        ),
        Scenario(
            "orbit", "the camera circles a box, a cup, a bottle and an apple at rest (45 deg/s)", _orbit
        ),
    )
}
"""The object scenarios by name (with the fiducial ones: ``catalog.SCENARIOS``)."""
