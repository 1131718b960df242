"""The table top, rendered analytically: ray/plane intersection, mip-mapped texture, Lambert shading.

The table fills most of every image, and TinyRenderer's cost is per covered pixel, so drawing it in
numpy (with trilinear mip-mapping, which TinyRenderer's nearest-texel lookup lacks) is both ~3x
faster and less aliased. Its depth is exact: z = -c_z / d_z for the ray d = R K^-1 [u, v, 1].
"""

from __future__ import annotations

import cv2
import numpy as np

from stereotrack.camera import StereoCamera


class TableLayer:
    """A textured horizontal plane z = 0 of finite size, centred at the world origin."""

    def __init__(
        self,
        texture: np.ndarray,
        tile_m: float,
        size_m: tuple[float, float],
        light_dir: np.ndarray,
        ambient: float,
        diffuse: float,
    ) -> None:
        self.tile_m = tile_m
        self.half = np.asarray(size_m, dtype=np.float64) / 2
        self.texel_m = tile_m / texture.shape[1]
        # Mip pyramid of the (tileable) texture; pyrDown's default border is reflect, close enough.
        self.levels = [np.ascontiguousarray(texture, dtype=np.uint8)]  # uint8 warps ~2x faster
        while min(self.levels[-1].shape[:2]) > 16 and len(self.levels) < 8:
            self.levels.append(np.asarray(cv2.pyrDown(self.levels[-1]), np.uint8))
        light = np.asarray(light_dir, dtype=np.float64)
        self.shade = float(ambient + diffuse * max(0.0, light[2] / np.linalg.norm(light)))

    def render(self, camera: StereoCamera, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rgb float32 (H, W, 3), z-depth float32 (H, W), NaN where a ray misses the table).

        Pixel -> table point is a homography and inverse depth is linear in (u, v), so the whole layer
        is a few warpPerspective calls (one per mip level in use) plus broadcasting.
        """
        h, w = camera.height, camera.width
        rot, centre = np.asarray(T_world_cam[:3, :3]), np.asarray(T_world_cam[:3, 3])
        m = rot @ np.linalg.inv(camera.K)  # world ray direction (z-component 1 in camera) per [u, v, 1]
        # x = c_x - c_z ray_x / ray_z: rows of the pixel -> world-xy homography, then to texels.
        hom = np.stack([centre[0] * m[2] - centre[2] * m[0], centre[1] * m[2] - centre[2] * m[1], m[2]])
        u = np.arange(w, dtype=np.float64)[None, :]
        v = np.arange(h, dtype=np.float64)[:, None]
        ray_z = m[2, 0] * u + m[2, 1] * v + m[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -centre[2] / ray_z  # the ray parameter is the camera z-depth
            x = (hom[0, 0] * u + hom[0, 1] * v + hom[0, 2]) / ray_z
            y = (hom[1, 0] * u + hom[1, 1] * v + hom[1, 2]) / ray_z
        hit = (t > 0) & (np.abs(x) <= self.half[0]) & (np.abs(y) <= self.half[1])
        depth = np.where(hit, t, np.nan).astype(np.float32)
        to_tex = np.diag([1 / self.texel_m, 1 / self.texel_m, 1.0]) @ hom
        # Mip level from the pixel footprint in texels, on a coarse grid (it varies smoothly).
        step = 8
        gu, gv = np.meshgrid(
            np.arange(0, w + step, step, dtype=np.float64), np.arange(0, h + step, step, dtype=np.float64)
        )

        def tex_at(du: float, dv: float) -> np.ndarray:
            q = to_tex @ np.stack([gu + du, gv + dv, np.ones_like(gu)]).reshape(3, -1)
            return (q[:2] / q[2]).reshape(2, *gu.shape)

        base = tex_at(0, 0)
        foot = np.maximum(
            np.linalg.norm(tex_at(1, 0) - base, axis=0), np.linalg.norm(tex_at(0, 1) - base, axis=0)
        )
        coarse = np.clip(np.log2(np.maximum(np.nan_to_num(foot, nan=1.0), 1e-6)), 0, len(self.levels) - 1)
        level = cv2.resize(coarse.astype(np.float32), (gu.shape[1] * step, gu.shape[0] * step))[:h, :w]
        # Two levels blended per pixel (the footprint varies ~2x across a view): trilinear where it matters.
        k0 = int(np.clip(np.floor(level.min()), 0, len(self.levels) - 2))
        frac = np.clip(level - k0, 0, 1).astype(np.float32)[..., None]
        rgb = np.zeros((h, w, 3), dtype=np.float32)
        for k, weight in ((k0, 1 - frac), (k0 + 1, frac)):
            tex = self.levels[k]
            sc = tex.shape[1] / self.levels[0].shape[1]
            # Texel centres at integer coordinates on every level: x_k = (x_0 + 0.5) * sc - 0.5.
            level_map = np.array([[sc, 0, 0.5 * sc - 0.5], [0, sc, 0.5 * sc - 0.5], [0, 0, 1.0]]) @ to_tex
            sample = cv2.warpPerspective(
                tex,
                level_map,
                (w, h),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_WRAP,
            )
            rgb += weight * sample.astype(np.float32)
        rgb *= self.shade
        rgb[~hit] = 0.0
        return rgb, depth
