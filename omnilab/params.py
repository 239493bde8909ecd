"""Frozen parameter dataclasses that load from and save to JSON or YAML.

Every parameter set in omnilab is a ``@dataclass(frozen=True)`` that inherits :class:`Params`.
Each field carries its unit in a comment, validation lives in ``__post_init__`` (use the
``check_*`` helpers so that messages name the field), and a changed copy is made with
:func:`dataclasses.replace`, never by mutation.

``from_dict`` refuses unknown and missing fields and values of the wrong type with a
:class:`ParamsError` that names the offending field, so a corrupt file is never half-loaded.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import types
import typing
from pathlib import Path
from typing import Any, Self

import yaml


class ParamsError(ValueError):
    """A parameter set or a parameter file is invalid; the message names what is wrong."""


def check_finite(name: str, value: float) -> None:
    if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
        raise ParamsError(f"{name} must be a finite number, got {value!r}")


def check_positive(name: str, value: float) -> None:
    check_finite(name, value)
    if value <= 0:
        raise ParamsError(f"{name} must be > 0, got {value!r}")


def check_nonnegative(name: str, value: float) -> None:
    check_finite(name, value)
    if value < 0:
        raise ParamsError(f"{name} must be >= 0, got {value!r}")


def check_range(name: str, value: float, lo: float, hi: float) -> None:
    check_finite(name, value)
    if not lo <= value <= hi:
        raise ParamsError(f"{name} must lie in [{lo}, {hi}], got {value!r}")


def check_count(name: str, value: int, minimum: int = 1) -> None:
    """An integer (not a bool) of at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ParamsError(f"{name} must be an integer >= {minimum}, got {value!r}")


def _coerce(name: str, tp: Any, value: Any) -> Any:
    """Check ``value`` against the annotation ``tp`` (JSON-level types only) and convert it."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(name, arg, value)
            except ParamsError as exc:
                errors.append(str(exc))
        raise ParamsError("; ".join(errors))
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ParamsError(f"{name} must be a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{name}[{i}]", args[0], v) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ParamsError(f"{name} must have {len(args)} items, got {len(value)}")
        return tuple(_coerce(f"{name}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value)))
    if isinstance(tp, type) and issubclass(tp, Params):
        if not isinstance(value, dict):
            raise ParamsError(f"{name} must be a mapping, got {type(value).__name__}")
        return tp.from_dict(value, _prefix=f"{name}.")
    if tp is bool:
        if not isinstance(value, bool):
            raise ParamsError(f"{name} must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamsError(f"{name} must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamsError(f"{name} must be a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ParamsError(f"{name} must be a string, got {value!r}")
        return value
    if typing.get_origin(tp) is typing.Literal:
        if value not in typing.get_args(tp):
            raise ParamsError(f"{name} must be one of {typing.get_args(tp)}, got {value!r}")
        return value
    return value


def _plain(value: Any) -> Any:
    if isinstance(value, Params):
        return value.to_dict()
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


@functools.cache
def _init_fields(cls: type) -> tuple[dict[str, Any], dict[str, dataclasses.Field]]:
    """The annotations and the ``__init__`` fields of a parameter class, by name: worked out once
    a class (``typing.get_type_hints`` evaluates every annotation, ~0.3 ms for a run file's
    classes, and a class's annotations do not change)."""
    return typing.get_type_hints(cls), {f.name: f for f in dataclasses.fields(cls) if f.init}


@dataclasses.dataclass(frozen=True)
class Params:
    """Base of every parameter set: dict, JSON and YAML round trips with validation."""

    def to_dict(self) -> dict[str, Any]:
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, _prefix: str = "") -> Self:
        if not isinstance(data, dict):
            raise ParamsError(f"{cls.__name__}: expected a mapping, got {type(data).__name__}")
        hints, fields = _init_fields(cls)
        unknown = sorted(set(data) - set(fields))
        if unknown:
            raise ParamsError(f"{cls.__name__}: unknown field(s) {', '.join(_prefix + u for u in unknown)}")
        kwargs = {}
        for name, f in fields.items():
            if name not in data:
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                    raise ParamsError(f"{cls.__name__}: missing field {_prefix}{name}")
                continue
            kwargs[name] = _coerce(_prefix + name, hints[name], data[name])
        try:
            return cls(**kwargs)
        except ParamsError as exc:
            raise ParamsError(f"{cls.__name__}: {_prefix}{exc}") from None

    def replace(self, **changes: Any) -> Self:
        return dataclasses.replace(self, **changes)

    def save(self, path: str | Path) -> Path:
        """Write to ``.json`` or ``.yaml``/``.yml`` (by suffix), atomically."""
        path = Path(path)
        text = dump_text(self.to_dict(), path.suffix)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Self:
        return cls.from_dict(load_mapping(path))


def dump_text(data: dict[str, Any], suffix: str) -> str:
    if suffix == ".json":
        return json.dumps(data, indent=2) + "\n"
    if suffix in (".yaml", ".yml"):
        return yaml.safe_dump(data, sort_keys=False)
    raise ParamsError(f"unknown parameter file type {suffix!r}: use .json, .yaml or .yml")


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (YAML keeps the last)."""


def _unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: set = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def _unique_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise json.JSONDecodeError(f"duplicate key {k!r}", "", 0)
        out[k] = v
    return out


def parse_mapping_text(text: str, suffix: str, where: str) -> dict[str, Any]:
    """A JSON or YAML mapping from ``text`` (``suffix`` picks the format); duplicate keys and
    anything but a mapping at top level are refused with ``where`` (a file name) in the message."""
    try:
        if suffix == ".json":
            data = json.loads(text, object_pairs_hook=_unique_pairs)
        elif suffix in (".yaml", ".yml"):
            data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
        else:
            raise ParamsError(f"{where}: unknown file type {suffix!r}: use .json, .yaml or .yml")
    except json.JSONDecodeError as exc:
        raise ParamsError(f"{where}: not valid JSON: {exc.msg} (line {exc.lineno})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        line = f" (line {mark.line + 1})" if mark is not None else ""
        raise ParamsError(f"{where}: not valid YAML: {problem}{line}") from None
    if not isinstance(data, dict):
        raise ParamsError(f"{where}: expected a mapping at top level, got {type(data).__name__}")
    return data


def load_mapping(path: str | Path) -> dict[str, Any]:
    """Read a JSON or YAML mapping, with errors that name the file (duplicate keys refused)."""
    path = Path(path)
    if not path.is_file():
        raise ParamsError(f"parameter file not found: {path}")
    return parse_mapping_text(path.read_text(), path.suffix, str(path))
