"""Crash-safe, symlink-safe writes into an output folder (run folders, recordings, videos).

What every writer here guarantees, whatever moment the process dies or the disk fills:
- a file is either absent or complete: it is written under an unpredictable temporary name in its
  own folder (``tempfile.mkstemp``: O_EXCL, random suffix) and renamed into place; a failed write
  removes its temporary file;
- an append-only log (results.jsonl, frames.jsonl) never holds a torn line written by us: a line is
  one ``write`` call, and a failed write is truncated back to the last complete line;
- nothing is written through a symlink inside the output folder (a ``results.jsonl`` or ``masks``
  link planted there could redirect writes outside it): such links are refused, logs open with
  O_NOFOLLOW.

Durability (a power cut or OS crash, not only a killed process): a single-file write (run.json,
camera.yaml, meta.json) is fsynced before its rename and its folder after. Per-frame files are not
fsynced one by one (~3.5 ms each on ext4, several per frame); :class:`DurableBatch` makes everything
written since the last sync durable every ``SYNC_EVERY`` frames and at close: the frame files and
folders first (one syncfs(2) of the filesystem on Linux: a single journal commit, ~3-30 ms; fsync per
file elsewhere), then the log (fsync). A power cut loses at most the frames since the last sync.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import json
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

TMP_SUFFIX = ".tmp"
SYNC_EVERY = 30
"""Frames between two syncs of a run folder / recording (and one at close): ~1 s of a 30 FPS stream."""


class OutputError(OSError):
    """An output could not be written (full disk, read-only folder, refused symlink)."""


def describe_os_error(err: OSError, path: str | Path) -> str:
    """One line naming the path and what to do about the error."""
    if err.errno == errno.ENOSPC:
        return f"{path}: no space left on the device; free space or write to another disk"
    if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return f"{path}: not writable ({err.strerror}); choose a folder you can write to"
    return f"{path}: {err.strerror or err}"


def refuse_symlinks(path: Path, root: Path) -> None:
    """Raise OutputError if ``path`` or a folder between ``root`` and it is a symlink.

    ``root`` itself may be a link (the user named it); everything inside must be ours.
    """
    try:
        rel = path.relative_to(root)
    except ValueError:
        rel = Path(path.name)
        root = path.parent
    cur = root
    for part in rel.parts:
        cur = cur / part
        if cur.is_symlink():
            raise OutputError(
                errno.ELOOP,
                f"{cur} is a symlink inside the output folder {root}: refusing to write through it; "
                "remove the link or choose another output folder",
            )


def make_dirs(root: Path, *subdirs: str) -> None:
    """Create the output folder ``root`` (only it: its parent must exist, so a typo in ``--out`` does not
    build a tree of folders somewhere) and ``subdirs`` inside it; a symlink in their place is refused."""
    parent = root.parent if str(root.parent) else Path(".")
    if not root.is_dir() and not parent.is_dir():
        raise FileNotFoundError(
            f"output folder {root}: its parent folder {parent} does not exist; create it first or choose "
            "another output folder"
        )
    root.mkdir(exist_ok=True)
    for sub in subdirs:
        refuse_symlinks(root / sub, root)
        (root / sub).mkdir(parents=True, exist_ok=True)


def require_parent(path: Path, what: str) -> None:
    """File outputs (``--video x.mp4``) are created only in a folder that exists."""
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(
            f"{what} {path}: folder {parent} does not exist; create it first or choose another path"
        )
    if path.is_symlink():
        raise OutputError(errno.ELOOP, f"{what} {path} is a symlink: refusing to write through it")


def clear_outputs(root: Path, names: Iterable[str]) -> None:
    """Remove the named files/folders of a previous run or recording in ``root`` (``--overwrite``).

    Only names we write are removed; a symlink is unlinked, never followed.
    """
    for name in names:
        p = root / name
        if p.is_symlink() or p.is_file():
            p.unlink()
        elif p.is_dir():
            shutil.rmtree(p)


def fsync_dir(folder: Path) -> None:
    """Make renames / new entries in ``folder`` durable (a no-op where folders cannot be fsynced)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as err:
        if err.errno not in (errno.EINVAL, errno.EBADF, errno.ENOTSUP):  # not supported there
            raise
    finally:
        os.close(fd)


@functools.cache
def _syncfs() -> Callable[[int], int] | None:
    """Linux syncfs(2) (flush one filesystem), or None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn: Callable[[int], int] = libc.syncfs
    except (OSError, AttributeError):
        return None
    return fn


def sync_paths(files: Iterable[Path], folders: Iterable[Path]) -> None:
    """Make ``files`` (already renamed into place) and the entries of ``folders`` durable."""
    files, folders = list(files), list(folders)
    syncfs = _syncfs()
    if syncfs is not None and folders:
        fd = os.open(next(iter(folders)), os.O_RDONLY)
        try:
            if syncfs(fd) == 0:
                return
        finally:
            os.close(fd)
    for path in files:  # no syncfs (or it failed): one fsync per file, then the folders
        with contextlib.suppress(FileNotFoundError):
            fd = os.open(path, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
    for folder in folders:
        fsync_dir(folder)


def atomic_write_bytes(
    path: Path, data: bytes | memoryview, root: Path | None = None, durable: bool = True
) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and a rename; ``durable``:
    fsync the file before the rename and the folder after (per-frame files leave that to DurableBatch)."""
    if root is not None:
        refuse_symlinks(path, root)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=TMP_SUFFIX, dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    if durable:
        fsync_dir(path.parent)


def encode_image(path: Path, img: np.ndarray, params: list[int] | None = None) -> bytes:
    """PNG/JPEG bytes of ``img`` (OpenCV channel order), the encoder chosen by ``path``'s suffix."""
    ok, buf = cv2.imencode(path.suffix.lower(), np.ascontiguousarray(img), params or [])
    if not ok:
        raise OutputError(errno.EINVAL, f"could not encode {path}")
    return buf.tobytes()


def atomic_imwrite(
    path: Path, img: np.ndarray, root: Path | None = None, params: list[int] | None = None
) -> None:
    """A per-frame image: atomic, made durable by the writer's DurableBatch (not fsynced here)."""
    atomic_write_bytes(path, encode_image(path, img, params), root, durable=False)


def finite_or_none(obj: Any) -> Any:
    """NaN/Inf -> None in nested dicts/lists (JSON has no NaN); numpy scalars -> Python numbers."""
    if isinstance(obj, dict):
        return {str(k): finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.ndarray):
        return finite_or_none(obj.tolist())
    return obj


def strict_dumps(obj: Any, **kwargs: Any) -> str:
    """JSON text that every parser accepts: NaN/Inf become null, never bare ``NaN``."""
    return json.dumps(finite_or_none(obj), allow_nan=False, **kwargs)


def atomic_write_json(path: Path, data: Any, root: Path | None = None) -> None:
    atomic_write_bytes(path, (strict_dumps(data, indent=1, default=str) + "\n").encode(), root)


class AppendLog:
    """An append-only JSON-lines file (results.jsonl, frames.jsonl) that never keeps a torn line.

    Each line goes out in one ``os.write``; if the write fails or is short (full disk), the file is
    truncated back to its last complete line and the error raised.
    """

    def __init__(self, path: Path, root: Path | None = None) -> None:
        if root is not None:
            refuse_symlinks(path, root)
        self.path = path
        flags = (
            os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
        )
        try:
            self._fd: int | None = os.open(path, flags, 0o644)
        except OSError as err:
            if err.errno == errno.ELOOP:
                raise OutputError(errno.ELOOP, f"{path} is a symlink: refusing to write through it") from err
            raise
        self._size = 0

    @property
    def closed(self) -> bool:
        return self._fd is None

    def append(self, record: Any) -> None:
        if self._fd is None:
            raise ValueError(f"{self.path} is closed")
        data = (strict_dumps(record) + "\n").encode()
        try:
            n = os.write(self._fd, data)
            while n < len(data):  # a short write: retry the rest, it raises ENOSPC if the disk is full
                n += os.write(self._fd, data[n:])
        except OSError:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, self._size)
                os.lseek(self._fd, self._size, os.SEEK_SET)
            raise
        self._size += len(data)

    def sync(self) -> None:
        """fsync the lines written so far."""
        if self._fd is not None:
            os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            try:
                with contextlib.suppress(OSError):  # a failed flush (full disk) was raised by append
                    os.fsync(fd)
            finally:
                os.close(fd)


class DurableBatch:
    """Group commit for a writer of per-frame files plus a log that lists them (see the module doc).

    ``added(*paths)`` after a frame's files are renamed into place and its line appended; every
    ``every`` frames (and on ``sync()``) the files and their folders are made durable first, then the
    log, so a durable line never lists a file that is not. ``every=1``: durable per frame.
    """

    def __init__(self, log: AppendLog, every: int = SYNC_EVERY) -> None:
        if every < 1:
            raise ValueError(f"sync every must be >= 1 frame, got {every}")
        self.log, self.every = log, every
        self._files: list[Path] = []
        self._folders: set[Path] = {log.path.parent}
        self._frames = 0
        self.syncs = 0

    def added(self, *paths: Path) -> None:
        root = self.log.path.parent
        self._files += paths
        for path in paths:  # its folder and those between it and the output folder (new subfolders)
            self._folders.update(f for f in path.parents if f == root or root in f.parents)
        self._frames += 1
        if self._frames >= self.every:
            self.sync()

    def sync(self) -> None:
        if self._files or self._frames:
            sync_paths(self._files, sorted(self._folders))
            self.log.sync()
            self.syncs += 1
        self._files, self._frames = [], 0
        self._folders = {self.log.path.parent}


@contextlib.contextmanager
def atomic_path(path: Path, root: Path | None = None) -> Iterator[Path]:
    """A temporary path next to ``path`` for a library that writes by file name (trimesh, PyAV);
    renamed to ``path`` when the block succeeds, removed when it fails."""
    if root is not None:
        refuse_symlinks(path, root)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=TMP_SUFFIX, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)  # per-frame files (PLY): durable through the writer's DurableBatch
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
