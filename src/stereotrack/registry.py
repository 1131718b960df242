"""One registry for every stage backend: sources, depth, detectors, trackers, refiners, sinks.

A backend is one module inside its stage package that calls :func:`register` at import time, with
either the factory itself or its import path (``"pkg.module:attr"``) so that heavy backends (torch,
SDKs) import nothing until they are built. :func:`names` and :func:`create` first import every
plain module directly inside the stage package (``stereotrack/depth/*.py`` ...), so a new backend
needs no edit anywhere else. Modules in a stage package therefore keep heavy imports inside
functions; subpackages (``track/sam2/``) are not imported by discovery and register from a light
module beside them.
"""

from __future__ import annotations

import importlib
import pkgutil
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

Kind = Literal["source", "depth", "detector", "tracker", "refiner", "sink"]

KINDS: tuple[Kind, ...] = ("source", "depth", "detector", "tracker", "refiner", "sink")

_PACKAGES: dict[str, str] = {
    "source": "stereotrack.sources",
    "depth": "stereotrack.depth",
    "detector": "stereotrack.detect",
    "tracker": "stereotrack.track",
    "refiner": "stereotrack.refine",
    "sink": "stereotrack.sinks",
}


class UnknownBackendError(ValueError):
    """A backend name that is not registered; the message lists the valid ones."""


class MissingExtraError(ImportError):
    """A backend's optional dependency is not installed; the message names the extra to install."""


def require_extra(module: str, extra: str, what: str = "") -> Any:
    """Import ``module`` or raise :class:`MissingExtraError` naming ``pip install 'stereotrack[extra]'``."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as err:
        missing = err.name or module
        who = f"{what} needs" if what else "this needs"
        raise MissingExtraError(
            f"{who} {missing!r}, which is not installed: pip install 'stereotrack[{extra}]'"
        ) from err


@dataclass(frozen=True)
class Entry:
    """One registered backend."""

    kind: str
    """Stage kind (one of KINDS)."""
    name: str
    """Name users type (``--depth bm``)."""
    target: str | Callable[..., Any]
    """The factory, or its import path ``"package.module:attr[.attr]"`` (imported on first build)."""
    help: str = ""
    """One line shown in ``--help`` and in unknown-name errors."""
    extra: str | None = None
    """The pip extra that provides its dependencies (named in the error when they are missing)."""
    config: type | None = None
    """The backend's frozen config dataclass, if it has one (its fields are ``--set NAME.field=...``; a
    source's are ``--source-option field=...``)."""
    suffixes: tuple[str, ...] = ()
    """Sources: file suffixes (``.svo2``) a bare path opens with this backend."""

    def load(self) -> Callable[..., Any]:
        if not isinstance(self.target, str):
            return self.target
        module, _, attr = self.target.partition(":")
        try:
            obj: Any = importlib.import_module(module)
        except ModuleNotFoundError as err:
            if self.extra and err.name and not err.name.startswith("stereotrack"):
                raise MissingExtraError(
                    f"{self.kind} {self.name!r} needs {err.name!r}, which is not installed: "
                    f"pip install 'stereotrack[{self.extra}]'"
                ) from err
            raise
        for part in attr.split("."):
            obj = getattr(obj, part)
        return obj  # type: ignore[no-any-return]  # a factory by contract of register()


_ENTRIES: dict[str, dict[str, Entry]] = {k: {} for k in KINDS}
_DISCOVERED: set[str] = set()
_LOCK = threading.RLock()


def register(
    kind: Kind,
    name: str,
    target: str | Callable[..., Any] | None = None,
    *,
    help: str = "",
    extra: str | None = None,
    config: type | None = None,
    suffixes: tuple[str, ...] = (),
) -> Any:
    """Register a backend; without ``target`` it is a decorator for the factory.

    Registering the same (kind, name) twice with a different target is an error (two backends
    would silently shadow each other); the same target again is a no-op (module reloads).
    """
    if kind not in _ENTRIES:
        raise ValueError(f"unknown stage kind {kind!r}; one of {list(KINDS)}")

    def add(tgt: str | Callable[..., Any]) -> Any:
        with _LOCK:
            old = _ENTRIES[kind].get(name)
            if old is not None and _target_id(old.target) != _target_id(tgt):
                raise ValueError(
                    f"{kind} backend {name!r} is registered twice: {_target_id(old.target)} and "
                    f"{_target_id(tgt)}"
                )
            _ENTRIES[kind][name] = Entry(
                kind, name, tgt, help, extra, config, tuple(s.lower() for s in suffixes)
            )
        return tgt

    if target is None:
        return add
    add(target)
    return target


def _target_id(target: str | Callable[..., Any]) -> str:
    if isinstance(target, str):
        return target
    return f"{getattr(target, '__module__', '?')}:{getattr(target, '__qualname__', repr(target))}"


def discover(kind: str) -> None:
    """Import every plain module directly inside the stage package of ``kind`` (once)."""
    with _LOCK:
        if kind in _DISCOVERED:
            return
        _DISCOVERED.add(kind)
        package = importlib.import_module(_PACKAGES[kind])
        for info in pkgutil.iter_modules(package.__path__):
            if info.ispkg or info.name.startswith("_"):
                continue
            importlib.import_module(f"{package.__name__}.{info.name}")


def names(kind: Kind) -> list[str]:
    """Registered backend names of one kind, sorted."""
    discover(kind)
    return sorted(_ENTRIES[kind])


def entries(kind: Kind) -> list[Entry]:
    discover(kind)
    return [_ENTRIES[kind][n] for n in sorted(_ENTRIES[kind])]


def by_suffix(kind: Kind, suffix: str) -> Entry | None:
    """The backend that opens files ending in ``suffix`` (``.svo2``), or None."""
    suffix = suffix.lower()
    for entry in entries(kind):
        if suffix in entry.suffixes:
            return entry
    return None


def describe(kind: Kind) -> str:
    """``name (help), ...`` of one kind, for --help texts."""
    return "; ".join(f"{e.name}: {e.help}" if e.help else e.name for e in entries(kind))


def get(kind: Kind, name: str) -> Entry:
    """The entry for ``name``; an unknown name raises an error that lists the valid ones."""
    discover(kind)
    try:
        return _ENTRIES[kind][name]
    except KeyError:
        valid = ", ".join(sorted(_ENTRIES[kind])) or "(none registered)"
        raise UnknownBackendError(f"unknown {kind} backend {name!r}; choose one of: {valid}") from None


def create(kind: Kind, name: str, /, *args: Any, **options: Any) -> Any:
    """Build the backend ``name`` of ``kind`` with the given arguments."""
    return get(kind, name).load()(*args, **options)
