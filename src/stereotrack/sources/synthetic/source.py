"""SyntheticSource (a Source of rendered StereoFrames with ground truth) and render_recording."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from stereotrack.frame import GroundTruth, StereoFrame
from stereotrack.sources.synthetic.catalog import get_scenario
from stereotrack.sources.synthetic.config import SynthConfig
from stereotrack.sources.synthetic.realism import finish_image
from stereotrack.sources.synthetic.render import SceneRenderer, resolve_renderer, right_pose
from stereotrack.sources.synthetic.scenes import HIDDEN, object_poses


class SyntheticSource:
    """Renders a scenario frame by frame from a simulated ZED-Mini-like rectified stereo pair.

    Frames carry no measured depth (a stereo camera measures none; compute it by SGBM), and carry
    ground truth: metric z-depth of the left camera, uint16 instance masks (0 = table) and labels,
    plus the left camera pose T_world_cam. Deterministic for a config; frames may be rendered in any
    order (``source[i]``). One pybullet client per source: use it as a context manager or ``close()``.
    """

    is_live = False

    def __init__(self, config: SynthConfig) -> None:
        if not isinstance(config, SynthConfig):
            raise TypeError(
                f"SyntheticSource takes a SynthConfig, got {type(config).__name__}; "
                "use SyntheticSource.from_spec(name, **options)"
            )
        self.config = config
        self.camera = config.camera
        self.realism = config.realism
        self.scenario = get_scenario(config.scenario)
        scene = self.scenario.build(np.random.default_rng(config.seed), config.frames)
        self.scene = replace(scene, table_seed=config.seed + 1)
        self.renderer_name = resolve_renderer(config.renderer)
        self._renderer: SceneRenderer | None = SceneRenderer(self.scene, self.renderer_name, config.shadows)
        self.labels = {k + 1: obj.label for k, obj in enumerate(self.scene.objects)}

    @classmethod
    def from_spec(cls, name: str, **options: Any) -> SyntheticSource:
        """``synth:NAME`` sources: options are SynthConfig fields (frames=10, resolution=(640, 360), ...)."""
        return cls(SynthConfig.from_options(name, **options))

    def __len__(self) -> int:
        return self.config.frames

    def __getitem__(self, index: int) -> StereoFrame:
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame {index} out of range for a {len(self)}-frame synthetic sequence")
        return self.render_frame(index % len(self))

    def __iter__(self) -> Iterator[StereoFrame]:
        for i in range(len(self)):
            yield self.render_frame(i)

    def render_frame(self, index: int) -> StereoFrame:
        if self._renderer is None:
            raise RuntimeError("this SyntheticSource is closed")
        cfg, cam, real = self.config, self.camera, self.realism
        pose = self.scene.poses[index]
        r = self._renderer
        r.set_frame(index)
        s = real.supersample
        left = r.render(cam, pose, supersample=s)
        right = r.render(cam, right_pose(pose, cam.baseline_m), supersample=s)
        # Ground truth at the output pixels: a native render samples each pixel centre exactly
        # (averaging a supersampled depth/id map would mix surfaces at edges).
        gt = left if s == 1 else r.render(cam, pose)
        rngs = [np.random.default_rng([cfg.seed, index, side]) for side in (0, 1)]
        return StereoFrame(
            left=finish_image(left.rgb, cam.size, real, rngs[0], "left"),
            right=finish_image(right.rgb, cam.size, real, rngs[1], "right"),
            camera=cam,
            index=index,
            timestamp=index / cfg.fps,
            depth=None,
            gt=GroundTruth(depth=gt.depth, masks=gt.ids, labels=dict(self.labels)),
            pose=pose.copy(),
        )

    def scene_facts(self) -> dict[str, Any]:
        """Scene description for meta.json: scenario, seed, realism, objects, the table plane."""
        objects = []
        for k, obj in enumerate(self.scene.objects):
            c, s = np.cos(obj.yaw), np.sin(obj.yaw)
            rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
            visible = [i for i in range(len(self)) if not np.array_equal(obj.position_at(i), HIDDEN)]
            entry: dict[str, Any] = {
                "id": k + 1,
                "label": obj.label,
                "position_m": (obj.position + rot @ obj.centre_offset).round(5).tolist(),
                "size_m": obj.extent.round(5).tolist(),
                "yaw_rad": round(float(obj.yaw), 5),
                "moving": obj.path is not None,
            }
            if obj.path is not None:
                entry["in_scene_frames"] = [visible[0], visible[-1]] if visible else []
            objects.append(entry)
        return {
            "generator": "stereotrack.sources.synthetic",
            "scenario": self.config.scenario,
            "description": self.scenario.description,
            "seed": self.config.seed,
            "frames": self.config.frames,
            "fps": self.config.fps,
            "renderer": self.renderer_name,
            "realism": self.realism.to_dict(),
            "config": self.config.to_dict(),
            "table": {
                "texture": self.scene.table_texture,
                "plane_world": [0.0, 0.0, 1.0, 0.0],
                "plane_note": "n . x + d = 0 in the world frame (z up, table top at z = 0)",
                "size_m": list(self.scene.table_size[:2]),
            },
            "objects": objects,
            "object_poses": self.object_poses(),
        }

    def object_poses(self) -> dict[str, dict[str, dict[str, Any]]]:
        """Per-frame GT object poses in the world frame (see ``scenes.object_poses``; meta.json's
        ``scene.object_poses``)."""
        return object_poses(self.scene, self.config.fps)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> SyntheticSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # a forgotten close() must not leak a pybullet client
        with contextlib.suppress(Exception):
            self.close()


def render_recording(
    config: SynthConfig, out_dir: str | Path, progress: bool = True, overwrite: bool = False
) -> Path:
    """Render ``config`` into a recording folder (DESIGN.md §3) and return its path.

    Images are written losslessly (PNG): JPEG artefacts, when enabled, are already in the pixels.
    """
    from tqdm import tqdm

    from stereotrack.sources.recording import RecordingWriter

    out = Path(out_dir)
    with (
        SyntheticSource(config) as source,
        RecordingWriter(out, source.camera, overwrite=overwrite, scene=source.scene_facts()) as writer,
    ):
        frames = tqdm(
            source, total=len(source), desc=f"synth {config.scenario}", unit="frame", disable=not progress
        )
        for frame in frames:
            writer.write(frame)
    return out
