"""YAML → frozen dataclass loading with validation, shared by every config in smactl.

A config is a (possibly nested) frozen dataclass. Its fields' types say what a value may be, and
its fields' ``metadata`` may add constraints and documentation::

    @dataclass(frozen=True)
    class Thermal:
        h_per_s: float = field(default=0.637, metadata={"exclusive_min": 0, "unit": "1/s",
                                                         "doc": "convection coefficient"})

Supported field types: ``bool``, ``int``, ``float`` (an int is accepted, a bool is not), ``str``,
nested dataclasses (a mapping), ``tuple[X, ...]`` and fixed ``tuple[X, Y]`` (a YAML list),
``Literal[...]`` (one of the listed values) and ``X | None`` / ``Optional[X]`` (YAML ``null``).
Metadata keys checked: ``min``, ``max``, ``exclusive_min``, ``exclusive_max`` (applied to each
element of a tuple). Every error is a :class:`ConfigError` whose message starts with
``"<file>: <dotted.key>: "``, so a person can go straight to the bad line.
"""

from __future__ import annotations

import dataclasses
import pathlib
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, Union

import yaml

T = TypeVar("T")

_RANGE_CHECKS = {
    "min": (lambda v, b: v >= b, ">="),
    "max": (lambda v, b: v <= b, "<="),
    "exclusive_min": (lambda v, b: v > b, ">"),
    "exclusive_max": (lambda v, b: v < b, "<"),
}


class ConfigError(ValueError):
    """A config file is missing, malformed, or holds a wrong, unknown or missing key."""


def load_yaml(path: str | pathlib.Path) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping; raise ConfigError naming the file."""
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def load(cls: type[T], path: str | pathlib.Path, *, require_all: bool = False) -> T:
    """Load and validate ``path`` into dataclass ``cls`` (see :func:`from_mapping`)."""
    return from_mapping(cls, load_yaml(path), source=str(path), require_all=require_all)


def from_mapping(
    cls: type[T],
    data: Mapping[str, Any],
    *,
    source: str,
    prefix: str = "",
    require_all: bool = False,
) -> T:
    """Build dataclass ``cls`` from ``data``, checking keys, types and ranges.

    ``source`` (usually the file name) and ``prefix`` (the dotted path of ``data`` inside the
    file) only serve the error messages. A key whose field has no default is required; with
    ``require_all`` every key is (the defaults then serve programmatic construction only, and a
    file must spell out every value).
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    where = prefix or "<top level>"
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: {where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(str(k) for k in data if k not in fields)
    if unknown:
        raise ConfigError(
            f"{source}: {_key(prefix, unknown[0])}: unknown key (known keys: {', '.join(fields)})"
        )
    kwargs: dict[str, Any] = {}
    for name, fld in fields.items():
        key = _key(prefix, name)
        if name not in data:
            no_default = fld.default is dataclasses.MISSING
            if require_all or (no_default and fld.default_factory is dataclasses.MISSING):
                raise ConfigError(f"{source}: {key}: missing required key")
            continue
        value = _convert(hints[name], data[name], source, key, require_all)
        _check_range(fld.metadata, value, source, key)
        kwargs[name] = value
    return cls(**kwargs)


def describe(cls: type, prefix: str = "") -> list[str]:
    """One line per leaf key: ``dotted.key = default [unit]  doc`` (for docs and --help)."""
    lines = []
    for fld in dataclasses.fields(cls):
        key = _key(prefix, fld.name)
        hint = typing.get_type_hints(cls)[fld.name]
        if dataclasses.is_dataclass(hint):
            lines += describe(hint, key)
            continue
        unit = f" [{fld.metadata['unit']}]" if "unit" in fld.metadata else ""
        default = "(required)" if fld.default is dataclasses.MISSING else repr(fld.default)
        lines.append(f"{key} = {default}{unit}  {fld.metadata.get('doc', '')}".rstrip())
    return lines


def _key(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _convert(tp: Any, value: Any, source: str, key: str, require_all: bool = False) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        if len(rest) != 1:
            raise TypeError(f"{key}: only X | None unions are supported, got {tp}")
        return _convert(rest[0], value, source, key, require_all)
    if origin is Literal:
        # bool == int in Python, so compare types too: `True` must not pass for `1`.
        if not any(value == a and type(value) is type(a) for a in args):
            choices = ", ".join(repr(a) for a in args)
            raise ConfigError(f"{source}: {key}: must be one of {choices}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{source}: {key}: expected a list, got {_tname(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            elem_types = [args[0]] * len(value)
        else:
            if len(value) != len(args):
                raise ConfigError(
                    f"{source}: {key}: expected a list of {len(args)} items, got {len(value)}"
                )
            elem_types = list(args)
        return tuple(
            _convert(t, v, source, f"{key}[{i}]")
            for i, (t, v) in enumerate(zip(elem_types, value, strict=True))
        )
    if dataclasses.is_dataclass(tp):
        return from_mapping(tp, value, source=source, prefix=key, require_all=require_all)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{source}: {key}: expected a number, got {_tname(value)}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: {key}: expected an integer, got {_tname(value)}")
        return value
    if tp in (bool, str):
        if not isinstance(value, tp):
            raise ConfigError(f"{source}: {key}: expected {tp.__name__}, got {_tname(value)}")
        return value
    raise TypeError(f"{key}: unsupported field type {tp!r}")


def _check_range(meta: Mapping[str, Any], value: Any, source: str, key: str) -> None:
    if isinstance(value, tuple):  # a range applies to each element
        for i, v in enumerate(value):
            _check_range(meta, v, source, f"{key}[{i}]")
        return
    if value is None or isinstance(value, bool) or not isinstance(value, int | float):
        return
    for name, (ok, op) in _RANGE_CHECKS.items():
        if name in meta and not ok(value, meta[name]):
            unit = f" {meta['unit']}" if "unit" in meta else ""
            raise ConfigError(f"{source}: {key}: must be {op} {meta[name]}{unit}, got {value}")


def _tname(value: Any) -> str:
    return "null" if value is None else f"{type(value).__name__} {value!r}"
