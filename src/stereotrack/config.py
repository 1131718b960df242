"""Frozen dataclass configs: plain-data round trip, typed checks, field docs and dotted overrides.

Every stage keeps its config dataclass next to its code (the single source of defaults); this
module only knows how to turn any (nested) config dataclass into plain data and back, so run.json,
YAML files, ``--set a.b=c`` and ``--source-option K=V`` share one format and one set of checks.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import itertools
import math
import textwrap
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml

T = TypeVar("T")


class ConfigError(ValueError, TypeError):
    """A config value of the wrong type, or an unknown field; the message names where (a ValueError,
    and a TypeError like the one a wrong keyword argument raises)."""


@dataclasses.dataclass(frozen=True)
class Range:
    """The valid values of a numeric config field, declared with the field and its default:
    ``block_size: Annotated[int, Range(ge=1, le=255)] = 3``. ``from_dict`` (so ``--set``, the generated
    flags, ``--config run.json`` and sweep keys) refuses a value outside it, naming the field and the
    range; for a tuple field every element must be in range. A float field is always finite."""

    ge: float | None = None
    """Smallest valid value (inclusive)."""
    gt: float | None = None
    """Valid values are above this (exclusive)."""
    le: float | None = None
    """Largest valid value (inclusive)."""
    lt: float | None = None
    """Valid values are below this (exclusive)."""
    odd: bool = False
    """Only odd integers (matching block sizes)."""
    multiple_of: int | None = None
    """Only multiples of this (model input sizes)."""

    def __contains__(self, value: float) -> bool:
        return (
            math.isfinite(value)
            and (not self.odd or value % 2 == 1)
            and (self.multiple_of is None or value % self.multiple_of == 0)
            and (self.ge is None or value >= self.ge)
            and (self.gt is None or value > self.gt)
            and (self.le is None or value <= self.le)
            and (self.lt is None or value < self.lt)
        )

    def __str__(self) -> str:
        kind = ("odd, " if self.odd else "") + (
            f"a multiple of {self.multiple_of}, " if self.multiple_of else ""
        )
        return kind + self._interval()

    def _interval(self) -> str:
        def num(v: float | None) -> str | None:
            return None if v is None else str(int(v)) if float(v).is_integer() else f"{v:g}"

        lo, hi = (
            num(self.ge if self.ge is not None else self.gt),
            num(self.le if self.le is not None else self.lt),
        )
        if lo is not None and hi is not None:
            if self.ge is not None and self.le is not None:
                return f"{lo}..{hi}"
            return f"{'[' if self.ge is not None else '('}{lo}, {hi}{']' if self.le is not None else ')'}"
        if lo is not None:
            return f"{'>=' if self.ge is not None else '>'} {lo}"
        if hi is not None:
            return f"{'<=' if self.le is not None else '<'} {hi}"
        return "any finite number"


def to_dict(config: Any) -> Any:
    """Plain dict/list/scalars of a (nested) dataclass, suitable for JSON or YAML."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return {f.name: to_dict(getattr(config, f.name)) for f in dataclasses.fields(config)}
    if isinstance(config, (list, tuple)):
        return [to_dict(v) for v in config]
    if isinstance(config, dict):
        return {str(k): to_dict(v) for k, v in config.items()}
    if isinstance(config, Path):
        return str(config)
    if isinstance(config, np.ndarray):
        return config.tolist()
    if isinstance(config, np.generic):
        return config.item()
    return config


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(tp: Any, value: Any, where: str) -> Any:
    """``value`` as type ``tp``; a value of the wrong kind is an error naming ``where``."""
    if tp is Any or tp is object:
        return value
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _convert(arg, value, where)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{where}: {value!r} is not a {_type_name(tp)}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: {value!r} is not one of {', '.join(map(repr, args))}")
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(value, tp):
            return value
        return from_dict(tp, value, where)
    if origin in (tuple, list):
        if isinstance(value, str) or not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} values, got {list(value)}")
            return tuple(
                _convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True))
            )
        item = args[0] if args else Any
        seq = [_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(seq) if origin is tuple else seq
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        vt = args[1] if len(args) == 2 else Any
        return {str(k): _convert(vt, v, f"{where}.{k}") for k, v in value.items()}
    if tp is Path:
        return Path(value)
    if tp is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return bool(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):  # NaN passes every `<` check unnoticed, inf overflows later
            raise ConfigError(f"{where}: {value!r} is not a finite number; give a finite number")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


@functools.cache
def _hints(cls: Any) -> dict[str, Any]:
    return typing.get_type_hints(cls)


@functools.cache
def field_ranges(cls: Any) -> dict[str, Range]:
    """The :class:`Range` of each numeric field of dataclass ``cls`` that declares one, by name."""
    out: dict[str, Range] = {}
    for name, tp in typing.get_type_hints(cls, include_extras=True).items():
        for arg in (tp, *typing.get_args(tp)):  # Annotated[...] itself or inside ``| None``
            if typing.get_origin(arg) is typing.Annotated:
                found = [m for m in arg.__metadata__ if isinstance(m, Range)]
                if found:
                    out[name] = found[0]
    return out


def check_range(rng: Range, value: Any, where: str) -> None:
    """Raise ConfigError naming ``where`` and the range when ``value`` (or an element of it) is outside."""
    for v in value if isinstance(value, (tuple, list)) else (value,):
        if isinstance(v, str) and v.strip().lower().lstrip("+-") in ("nan", "inf", "infinity"):
            v = float(v)  # ``--set x=nan``: YAML reads it as text; it is a number the user meant
        if v is None or isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.number)):
            continue
        if float(v) not in rng:
            what = "is not a finite number" if not math.isfinite(v) else "is out of range"
            raise ConfigError(f"{where}: {v!r} {what}; valid: {rng}")


def from_dict(cls: type[T], data: Any, where: str = "config", check_only: bool = False) -> T:
    """Build a dataclass from plain data; unknown keys and wrongly typed values are errors that name them.
    ``check_only``: only those checks and the fields' ranges (for options given without the required
    fields, e.g. a source's), returning None."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping for {cls.__name__}, got {type(data).__name__}")
    hints = _hints(cls)  # type: ignore[arg-type]  # classes are hashable; mypy types type[T] as not
    known = [f.name for f in dataclasses.fields(cls) if f.init]  # type: ignore[arg-type]  # a dataclass by contract
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown option(s) {unknown}; valid options: {', '.join(known)}")
    ranges = field_ranges(cls)  # type: ignore[arg-type]  # as _hints above
    for k, rng in ranges.items():  # the raw value first: NaN for an int field names the range too
        if k in data:
            check_range(rng, data[k], f"{where}.{k}")
    kwargs = {k: _convert(hints[k], v, f"{where}.{k}") for k, v in data.items()}
    for k, rng in ranges.items():
        if k in kwargs:
            check_range(rng, kwargs[k], f"{where}.{k}")
    if check_only:
        return None  # type: ignore[return-value]  # check_only: the caller builds nothing
    return cls(**kwargs)


def options(cls: type[T], opts: dict[str, Any], who: str, base: T | None = None) -> T:
    """``cls`` built from keyword options over ``base`` (or the defaults); errors name ``who``.

    The one check for "unknown option" every backend factory uses.
    """
    data = to_dict(base) if base is not None else {}
    if base is not None:  # keep nested dataclass values as they are
        data = {k: getattr(base, k) for k in data}
    return from_dict(cls, {**data, **opts}, where=who)


def parse_value(text: str) -> Any:
    """A command-line value as YAML scalar/list (``5`` -> 5, ``true``, ``[1, 2]``, ``null``); else the text."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def parse_assignment(text: str, flag: str) -> tuple[str, Any]:
    """``KEY=VALUE`` -> (KEY, parsed VALUE); a missing ``=`` is an error naming the flag."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"{flag} {text!r}: expected KEY=VALUE")
    return key.strip(), parse_value(value)


def set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``a.b.c`` in nested dicts, creating levels as needed."""
    parts = path.split(".")
    for part in parts[:-1]:
        nxt = data.get(part)
        if not isinstance(nxt, dict):
            nxt = {}
            data[part] = nxt
        data = nxt
    data[parts[-1]] = value


def field_type(cls: type, path: str) -> Any:
    """The type of the dotted field ``path`` of dataclass ``cls`` (KeyError when there is none)."""
    tp: Any = cls
    for part in path.split("."):
        if not (dataclasses.is_dataclass(tp) and isinstance(tp, type)):
            raise KeyError(path)
        hints = _hints(tp)
        if part not in hints:
            raise KeyError(path)
        tp = hints[part]
    return tp


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring (the string literal right after it in the class body), by name."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, nxt in itertools.pairwise(body):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def save_yaml(config: Any, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(to_dict(config), sort_keys=False))


def load_yaml(cls: type[T], path: str | Path) -> T:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file not found: {path}")
    return from_dict(cls, yaml.safe_load(path.read_text()) or {}, where=str(path))
