"""Which frames and files an evaluation reads: mask folders, numbered PNGs, labels, frame selection.

Shared by ``eval seg``, ``eval depth`` and ``eval aruco``. Frame selection (``frames``): None/"all",
"every:N", a list ("3,10,17"), or "keyframes" / "keyframes:FLAG": the frames whose line in the GT
recording's frames.jsonl has ``"keyframe": true`` (or ``FLAG``), e.g. the annotated keyframes of a real
recording.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

from stereotrack.formats import read_jsonl

__all__ = ["FramesArg", "find_mask_dir", "frame_stems", "keyframes", "read_labels", "select_frames"]

FramesArg = str | Sequence[int] | None


def find_mask_dir(root: str | Path, prefer: str = "masks", what: str = "mask") -> Path:
    """The mask folder of ``root``: ``root/masks`` or ``root/gt/masks``, ``prefer`` ("masks" or
    "gt/masks") first; ``root`` itself when it directly holds numbered PNGs."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{what} folder not found: {root}")
    order = ["masks", "gt/masks"] if prefer == "masks" else ["gt/masks", "masks"]
    for sub in order:
        if (root / sub).is_dir():
            return root / sub
    if frame_stems(root):
        return root
    raise FileNotFoundError(
        f"{root} holds neither masks/ nor gt/masks/: pass a run folder (stereotrack run --out DIR "
        f"writes DIR/masks/) or a recording with ground truth (stereotrack synth writes DIR/gt/masks/)"
    )


def frame_stems(folder: Path) -> dict[int, Path]:
    """Frame index -> PNG path for the numbered PNGs (``000000.png``) of a folder."""
    if not folder.is_dir():
        return {}
    return {int(p.stem): p for p in sorted(folder.glob("*.png")) if p.stem.isdigit()}


def read_labels(root: str | Path) -> dict[int, str]:
    """Instance id -> label from ``root/gt/objects.json`` (or ``root/objects.json``); {} when absent."""
    root = Path(root)
    for path in (root / "gt/objects.json", root / "objects.json"):
        if path.is_file():
            try:
                data = json.loads(path.read_text())
            except json.JSONDecodeError as err:
                raise ValueError(f"{path}: not valid JSON ({err})") from err
            return {int(k): (v["label"] if isinstance(v, dict) else str(v)) for k, v in data.items()}
    return {}


def _parse_frames(frames: FramesArg) -> tuple[int, list[int] | None]:
    """(step, listed): every ``step``-th common frame, or exactly the ``listed`` ones when not None."""
    if frames is None:
        return 1, None
    if isinstance(frames, str):
        text = frames.strip()
        if text in ("", "all"):
            return 1, None
        if text.startswith("every:"):
            try:
                step = int(text[len("every:") :])
            except ValueError:
                step = 0
            if step < 1:
                raise ValueError(f"frames={frames!r}: 'every:N' needs a positive integer N, e.g. 'every:5'")
            return step, None
        text = text.removeprefix("list:")
        try:
            return 1, [int(t) for t in text.replace(" ", "").split(",") if t]
        except ValueError:
            raise ValueError(
                f"frames={frames!r}: expected 'every:N' or a comma-separated list of frame indices like '3,10,17'"
            ) from None
    return 1, [int(f) for f in frames]


def select_frames(
    pred_frames: Iterable[int],
    gt_frames: Iterable[int],
    frames: FramesArg = None,
    pred_name: str = "prediction",
    gt_name: str = "ground truth",
) -> tuple[list[int], dict[str, list[int]]]:
    """Frames to evaluate, and those skipped because one side lacks them.

    ``frames``: None or "all" = every frame both sides have; "every:N" = every N-th of those, starting
    with the first; a list, "3,10,17" or "list:3,10,17" = exactly those (each must exist on both sides, else an error
    naming the folder).
    """
    pred_set, gt_set = set(pred_frames), set(gt_frames)
    common = sorted(pred_set & gt_set)
    step, listed = _parse_frames(frames)
    if listed is not None:
        wanted = sorted(set(listed))
        for name, have in ((pred_name, pred_set), (gt_name, gt_set)):
            missing = [f for f in wanted if f not in have]
            if missing:
                raise ValueError(
                    f"frames {missing} are not in {name}; it has {_span(have)}. Pick frames both folders hold"
                )
        if not wanted:
            raise ValueError("frames: the list of frames is empty")
        return wanted, {"missing_in_pred": [], "missing_in_gt": []}
    if not common:
        raise ValueError(
            f"no frame is in both {pred_name} ({_span(pred_set)}) and {gt_name} ({_span(gt_set)}): "
            "masks are matched by file name (000000.png = frame 0); check that --pred and --gt "
            "belong to the same recording"
        )
    skipped = {
        "missing_in_pred": sorted(gt_set - pred_set),
        "missing_in_gt": sorted(pred_set - gt_set),
    }
    return common[::step], skipped


def _span(frames: set[int]) -> str:
    if not frames:
        return "no numbered PNGs"
    return f"{len(frames)} frames, {min(frames)}..{max(frames)}"


def keyframes(recording: str | Path, flag: str = "keyframe") -> list[int]:
    """Indices of the frames flagged ``"<flag>": true`` in ``recording/frames.jsonl`` (annotated keyframes)."""
    path = Path(recording) / "frames.jsonl"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found: frames=keyframes reads the flags of the GT recording's frames.jsonl; "
            "pass the recording folder as --gt, or select frames with every:N or a list"
        )
    flagged = []
    for _, rec in read_jsonl(path):
        if isinstance(rec, dict) and rec.get(flag) is True:
            flagged.append(int(rec["index"]))
    if not flagged:
        raise ValueError(
            f'no frame of {path} is flagged "{flag}": true; add the flag to the annotated frames\' lines '
            "or select frames with every:N or a list"
        )
    return sorted(flagged)
