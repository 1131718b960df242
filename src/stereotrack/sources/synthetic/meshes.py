"""Procedural triangle meshes (vertices, indices, uvs, normals) for pybullet's ``createVisualShape``.

Everything is built from three generators: boxes, star-shaped "radial" solids (apples, cups, bottles,
the controller body are all a closed outline scaled along a vertical profile) and swept tubes (bananas,
the cup handle). Meshes stay small (a few hundred to ~2k triangles) so TinyRenderer stays fast.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True, eq=False)
class Mesh:
    """An indexed triangle mesh in the body frame, metres; uvs in texture units (they may repeat)."""

    vertices: np.ndarray
    """(V, 3) float positions."""
    indices: np.ndarray
    """(T*3,) int counter-clockwise triangles seen from outside."""
    uvs: np.ndarray
    """(V, 2) texture coordinates."""
    normals: np.ndarray
    """(V, 3) unit vertex normals."""

    def transformed(self, rotation: np.ndarray, translation: np.ndarray) -> Mesh:
        r = np.asarray(rotation, dtype=np.float64)
        return Mesh(self.vertices @ r.T + translation, self.indices, self.uvs, self.normals @ r.T)

    def write_obj(self, path: Path) -> Path:
        """Write a Wavefront OBJ (positions, uvs, normals).

        pybullet is given files rather than in-memory vertex lists: its EGL renderer cannot convert
        in-memory meshes (it segfaults), while both renderers load OBJ files.
        """
        lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in self.vertices]
        lines += [f"vt {u:.6f} {v:.6f}" for u, v in self.uvs]
        lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in self.normals]
        tri = self.indices.reshape(-1, 3) + 1
        lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in tri]
        path.write_text("\n".join(lines) + "\n")
        return path


def _vertex_normals(vertices: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (vectorised scatter-add over faces)."""
    a, b, c = vertices[tris[:, 0]], vertices[tris[:, 1]], vertices[tris[:, 2]]
    face = np.cross(b - a, c - a)
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, tris[:, k], face)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return normals / np.maximum(length, 1e-12)


def _grid_triangles(rows: int, cols: int) -> np.ndarray:
    """Triangles of a (rows x cols) vertex grid, quads split in two, grid index = r * cols + c."""
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    v00 = (r * cols + c).ravel()
    v01, v10, v11 = v00 + 1, v00 + cols, v00 + cols + 1
    return np.concatenate([np.stack([v00, v01, v11], 1), np.stack([v00, v11, v10], 1)])


def _orient_outward(vertices: np.ndarray, tris: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Flip triangles whose normal points towards ``centre`` (fine for the star-shaped solids here)."""
    a, b, c = vertices[tris[:, 0]], vertices[tris[:, 1]], vertices[tris[:, 2]]
    face = np.cross(b - a, c - a)
    inward = np.einsum("ij,ij->i", face, (a + b + c) / 3 - centre) < 0
    tris = tris.copy()
    tris[inward] = tris[inward][:, ::-1]
    return tris


def box_mesh(size: tuple[float, float, float], texels_per_m: float = 4.0) -> Mesh:
    """Axis-aligned box centred at the origin; uvs in metres * texels_per_m so textures tile at a fixed scale."""
    half = np.asarray(size, dtype=np.float64) / 2
    verts: list[np.ndarray] = []
    uvs: list[tuple[float, float]] = []
    norms: list[np.ndarray] = []
    tris: list[tuple[int, int, int]] = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u_ax, v_ax = [a for a in range(3) if a != axis]
            corners = []
            for cu, cv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[u_ax], p[v_ax] = sign * half[axis], cu * half[u_ax], cv * half[v_ax]
                corners.append(p)
            base = len(verts)
            verts += corners
            uvs += [
                ((c[u_ax] + half[u_ax]) * texels_per_m, (c[v_ax] + half[v_ax]) * texels_per_m)
                for c in corners
            ]
            n = np.zeros(3)
            n[axis] = sign
            norms += [n] * 4
            quad = [(0, 1, 2), (0, 2, 3)]
            # Keep counter-clockwise winding seen from outside whatever the face's axis/sign.
            normal_of_quad = np.cross(corners[1] - corners[0], corners[2] - corners[0])
            if np.dot(normal_of_quad, n) < 0:
                quad = [(0, 2, 1), (0, 3, 2)]
            tris += [(base + i, base + j, base + k) for i, j, k in quad]
    return Mesh(np.array(verts), np.array(tris).ravel(), np.array(uvs), np.array(norms))


def radial_mesh(
    profile: np.ndarray,
    outline: Callable[[np.ndarray], np.ndarray] | None = None,
    segments: int = 32,
    uv_scale: tuple[float, float] = (1.0, 1.0),
) -> Mesh:
    """A solid of revolution generalised to a star-shaped outline.

    ``profile`` is (K, 2) rows (radius scale, z) from bottom to top; a radius of 0 closes the surface at
    that end. ``outline(phi)`` gives the outline radius per angle (1 = circle). u runs around, v up.
    """
    profile = np.asarray(profile, dtype=np.float64)
    phi = np.linspace(0.0, 2 * np.pi, segments + 1)  # duplicated seam column for continuous uvs
    rad = np.ones_like(phi) if outline is None else np.asarray(outline(phi), dtype=np.float64)
    s, z = profile[:, 0:1], profile[:, 1:2]
    x = s * rad[None, :] * np.cos(phi)[None, :]
    y = s * rad[None, :] * np.sin(phi)[None, :]
    zz = np.broadcast_to(z, x.shape)
    vertices = np.stack([x, y, zz], axis=-1).reshape(-1, 3)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(profile[:, 0]), np.diff(profile[:, 1])))])
    u, v = np.meshgrid(phi / (2 * np.pi), arc / max(arc[-1], 1e-9), indexing="xy")
    uvs = np.stack([u.ravel() * uv_scale[0], v.ravel() * uv_scale[1]], axis=1)
    tris = _grid_triangles(len(profile), segments + 1)
    centre = np.array([0.0, 0.0, float(np.mean(profile[:, 1]))])
    tris = _orient_outward(vertices, tris, centre)
    normals = _vertex_normals(vertices, tris)
    return Mesh(vertices, tris.ravel(), uvs, normals)


def lathe_shell(outer: np.ndarray, inner: np.ndarray, segments: int = 32) -> Mesh:
    """An open vessel (cup): outer profile bottom->rim, then inner profile rim->bottom, one surface.

    Winding is fixed from the outer side's orientation so the inside faces point into the cavity.
    """
    profile = np.concatenate([outer, inner])
    phi = np.linspace(0.0, 2 * np.pi, segments + 1)
    x = profile[:, 0:1] * np.cos(phi)[None, :]
    y = profile[:, 0:1] * np.sin(phi)[None, :]
    zz = np.broadcast_to(profile[:, 1:2], x.shape)
    vertices = np.stack([x, y, zz], axis=-1).reshape(-1, 3)
    tris = _grid_triangles(len(profile), segments + 1)
    # Along the outer profile going up and around counter-clockwise, (v00, v01, v11) points outward
    # when v increases with phi; flip all if the first outer quad points inward.
    a, b, c = vertices[tris[:, 0]], vertices[tris[:, 1]], vertices[tris[:, 2]]
    face = np.cross(b - a, c - a)
    probe = len(outer) // 2 * segments  # a quad in the middle of the outer wall
    radial = (a[probe] + b[probe] + c[probe]) / 3
    radial[2] = 0.0
    if np.dot(face[probe], radial) < 0:
        tris = tris[:, ::-1]
    u, v = np.meshgrid(phi / (2 * np.pi), np.linspace(0, 1, len(profile)), indexing="xy")
    uvs = np.stack([u.ravel() * 4, v.ravel() * 2], axis=1)
    return Mesh(vertices, tris.ravel(), uvs, _vertex_normals(vertices, tris))


def tube_mesh(path: np.ndarray, radii: np.ndarray, sides: int = 10, ridge: float = 0.0) -> Mesh:
    """A tube swept along ``path`` (N, 3) with per-point ``radii`` (N,); ends closed by zero radii.

    ``ridge`` > 0 flattens the cross-section into a rounded polygon (a banana's edges).
    """
    path = np.asarray(path, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    # A rotation-minimising-enough frame: project a fixed reference off the tangent.
    ref = np.array([0.0, 0.0, 1.0])
    if np.abs(tangent @ ref).max() > 0.95:
        ref = np.array([0.0, 1.0, 0.0])
    normal = ref - (tangent @ ref)[:, None] * tangent
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    binormal = np.cross(tangent, normal)
    phi = np.linspace(0.0, 2 * np.pi, sides + 1)
    shape = 1.0 - ridge * (1 - np.abs(np.cos(2.5 * phi))) if ridge > 0 else np.ones_like(phi)
    ring = np.cos(phi)[None, :, None] * normal[:, None, :] + np.sin(phi)[None, :, None] * binormal[:, None, :]
    vertices = (path[:, None, :] + (radii[:, None] * shape[None, :])[..., None] * ring).reshape(-1, 3)
    tris = _grid_triangles(len(path), sides + 1)
    # Orient outward: each face's normal should agree with its ring direction.
    a, b, c = vertices[tris[:, 0]], vertices[tris[:, 1]], vertices[tris[:, 2]]
    face = np.cross(b - a, c - a)
    ring_flat = np.repeat(ring.reshape(-1, 3), 1, axis=0)[tris[:, 0]]
    if np.einsum("ij,ij->i", face, ring_flat).sum() < 0:
        tris = tris[:, ::-1]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    u, v = np.meshgrid(phi / (2 * np.pi), arc / arc[-1], indexing="xy")
    uvs = np.stack([u.ravel(), v.ravel()], axis=1)
    return Mesh(vertices, tris.ravel(), uvs, _vertex_normals(vertices, tris))
