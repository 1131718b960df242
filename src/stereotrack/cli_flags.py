"""CLI flags generated from config dataclass fields: type, choices, help (the field's docstring) and the
default shown in ``--help`` all come from the dataclass, so the config stays the one source of defaults.

A flag names a dotted field (``Flag("sam2.image_size", "--image-size")``); flags not given on the
command line are not set (argparse.SUPPRESS), so a config read with ``--config`` keeps its values.
Backend-name fields take their choices from ``stereotrack.registry``.
"""

from __future__ import annotations

import argparse
import math
import types
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from stereotrack import registry
from stereotrack.config import Range, field_docs, field_ranges, field_type

_PREFIX = "cfg:"


@dataclass(frozen=True)
class Flag:
    """One generated flag."""

    path: str
    """Dotted field of the config dataclass the flag sets."""
    flag: str
    """The published flag name (``--redetect-every``)."""
    kind: registry.Kind | None = None
    """Registry kind whose names are the choices (backend-name fields)."""
    extra_choices: tuple[str, ...] = ()
    """Choices besides the registered names (``none`` for --refine)."""
    parse: Callable[[str], Any] | None = None
    """Parser for values argparse cannot type from the field (``WxH``, comma lists)."""
    metavar: str | None = None
    help: str | None = None
    """Help text when the field's docstring does not fit the flag."""


def _owner_and_name(cls: type, path: str) -> tuple[type, str]:
    head, _, rest = path.rpartition(".")
    owner = field_type(cls, head) if head else cls
    return owner, rest


def _default(instance: Any, path: str) -> Any:
    value = instance
    for part in path.split("."):
        value = getattr(value, part)
    return value


def _strip_optional(tp: Any) -> Any:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


def add_flags(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup, cls: type, flags: Sequence[Flag]
) -> None:
    """Add ``flags`` for fields of dataclass ``cls`` (defaults shown are ``cls()``'s)."""
    defaults = cls()
    for f in flags:
        owner, name = _owner_and_name(cls, f.path)
        tp = _strip_optional(field_type(cls, f.path))
        default = _default(defaults, f.path)
        doc = f.help or field_docs(owner).get(name, "")
        kwargs: dict[str, Any] = {"dest": _PREFIX + f.path, "default": argparse.SUPPRESS}
        if f.kind is not None:
            kwargs["choices"] = [*f.extra_choices, *registry.names(f.kind)]
        elif typing.get_origin(tp) is typing.Literal:
            kwargs["choices"] = list(typing.get_args(tp))
        if f.parse is not None:
            kwargs["type"] = f.parse
        elif tp is bool:
            kwargs["action"] = "store_true" if not default else argparse.BooleanOptionalAction
        elif tp in (int, float):
            kwargs["type"] = number(tp, field_ranges(owner).get(name))
        shown = ",".join(map(str, default)) if isinstance(default, tuple) and f.parse else default
        if isinstance(default, tuple) and default and isinstance(default[0], tuple):
            shown = ",".join("x".join(map(str, d)) for d in default)
        rng = field_ranges(owner).get(name)
        valid = f" [valid: {rng}]" if rng is not None else ""
        kwargs["help"] = f"{doc.replace('``', '')} (default: {shown}){valid}".replace("%", "%%")
        if f.metavar or ("choices" not in kwargs and "action" not in kwargs):
            kwargs["metavar"] = f.metavar or f.flag.lstrip("-").upper().replace("-", "_")
        parser.add_argument(f.flag, **kwargs)


def given(args: argparse.Namespace) -> dict[str, Any]:
    """The generated flags given on the command line: dotted field -> value."""
    return {k[len(_PREFIX) :]: v for k, v in vars(args).items() if k.startswith(_PREFIX)}


def comma_list(item: Callable[[str], Any]) -> Callable[[str], tuple[Any, ...]]:
    """A parser for ``a,b,c`` into a tuple of ``item(a)``..."""

    def parse(text: str) -> tuple[Any, ...]:
        try:
            return tuple(item(v.strip()) for v in text.split(",") if v.strip())
        except (ValueError, argparse.ArgumentTypeError) as err:
            raise argparse.ArgumentTypeError(f"{text!r}: {err}") from err

    return parse


def resolution(text: str) -> tuple[int, int]:
    """``WxH`` -> (W, H), each side 1..8192 (bounds the allocations made from it)."""
    from stereotrack.camera import MAX_SIDE

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"resolution {text!r}: expected WIDTHxHEIGHT, e.g. 640x360") from err
    if not (0 < w <= MAX_SIDE and 0 < h <= MAX_SIDE):
        raise argparse.ArgumentTypeError(f"resolution {text!r}: width and height must be 1..{MAX_SIDE}")
    return w, h


def finite_float(text: str) -> float:
    """A float flag: NaN and infinity are refused (NaN passes every ``<`` check unnoticed)."""
    try:
        value = float(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from err
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r}: give a finite number")
    return value


def number(tp: type, rng: Range | None) -> Callable[[str], Any]:
    """The parser of a generated int/float flag: the type, finite, and the field's declared range."""
    valid = f"; valid: {rng}" if rng is not None else ""

    def parse(text: str) -> Any:
        try:
            value = int(text) if tp is int else float(text)
        except ValueError as err:
            kind = "an integer" if tp is int else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}{valid}") from err
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number{valid}")
        if rng is not None and value not in rng:
            raise argparse.ArgumentTypeError(f"{text!r} is out of range; valid: {rng}")
        return value

    parse.__name__ = tp.__name__  # argparse names the type in its messages
    return parse


def positive_int(text: str) -> int:
    """A count flag such as ``--frames``: an integer >= 1."""
    try:
        value = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from err
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give a number >= 1")
    return value
