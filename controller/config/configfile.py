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
element of a tuple), ``finite`` (default True: NaN and ±inf are rejected; a field that documents
a meaning for them sets False), ``max_len`` (strings, default :data:`MAX_STR_LEN`) and
``pattern`` (a regular expression a string must match in full). Every error is a
:class:`ConfigError` whose message starts with ``"<file>: <dotted.key>: "`` (or ``"<file>: "``
for a file that is not UTF-8 text or not YAML), so a person can go straight to the bad line.

The YAML dialect (:func:`parse_yaml`) is PyYAML's safe subset with two project decisions:

- **Floats follow YAML 1.2**: ``4e-3``, ``1E5`` and ``1.0e5`` are floats (YAML 1.1, and so
  PyYAML, wants a dot and a signed exponent, and reads ``4e-3`` as the *string* "4e-3"). Integers
  keep PyYAML's rules, so ``50`` stays an int.
- **A duplicate key is an error** naming the key and both lines (YAML says keys are unique;
  PyYAML keeps the last one silently, so an edit lower in a file could override a reviewed value
  without anyone seeing it).

Strings may not hold control characters (a NUL in a path is an ``embedded null byte`` crash in
``open``, an escape sequence garbles a log) or lone surrogates (they cannot be encoded to a
path).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import pathlib
import re
import types
import typing
import unicodedata
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, Union

import yaml

T = TypeVar("T")

MAX_STR_LEN = 4096  # PATH_MAX on Linux: no string in a config is meaningfully longer
MAX_FILE_BYTES = 1 << 20  # a config is a few kB; PyYAML (pure Python) needs ~1 s per MB

# Rules shared by the sections the rooms own (drivers/*/config.py, controller/runtime/
# safety_config.py, controller/runlog/config.py, controller/config/daemon_config.py).
# Upper bounds for keys that are times (project decision): a start-up wait or a period beyond an
# hour is a typo (or `.inf`), and waiting that long prints nothing.
HOUR_S = 3600.0
DAY_S = 86400.0
# A host name (labels of 1-63 characters, as DNS and Python's idna codec require), an IPv4 or an
# IPv6 address; internationalised names are not supported (write the punycode form).
HOST_RULE: dict[str, Any] = {
    "max_len": 253,
    "pattern": r"(?:[A-Za-z0-9_-]{1,63}\.)*[A-Za-z0-9_-]{1,63}|[0-9A-Fa-f:.]{2,45}",
    "pattern_doc": "must be a host name (ASCII labels of 1-63 characters) or an IP address",
}

_RANGE_CHECKS = {
    "min": (lambda v, b: v >= b, ">="),
    "max": (lambda v, b: v <= b, "<="),
    "exclusive_min": (lambda v, b: v > b, ">"),
    "exclusive_max": (lambda v, b: v < b, "<"),
}


class ConfigError(ValueError):
    """A config file is missing, malformed, or holds a wrong, unknown or missing key."""


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 floats (see the module docstring)."""


# A copy of the resolver table without YAML 1.1's float rule (SafeLoader's own stays as it is).
_Loader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:float"]
    for first, resolvers in _Loader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?
            |[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
            |[-+]?\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?
            |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
            |[-+]?\.(?:inf|Inf|INF)
            |\.(?:nan|NaN|NAN))$""",
        re.VERBOSE,
    ),
    list("-+0123456789."),
)


def read_text(path: str | pathlib.Path) -> str:
    """A file's text, strictly UTF-8; ConfigError naming the file (and the first bad byte)."""
    path = pathlib.Path(path)
    try:
        size = path.stat().st_size
        raw = path.read_bytes() if size <= MAX_FILE_BYTES else b""
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    if size > MAX_FILE_BYTES:
        raise ConfigError(f"{path}: too large for a config file ({size} bytes; the limit is "
                          f"{MAX_FILE_BYTES})")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: {not_utf8(raw, exc.start)}") from None
    if "\0" in text:  # valid UTF-8, but no text: UTF-16 without a BOM, or binary
        raise ConfigError(f"{path}: {not_utf8(raw, raw.index(0))}")
    return text


def not_utf8(raw: bytes, offset: int) -> str:
    """``not UTF-8 text (byte 0x.. at offset N, line L)``: the message for a file that failed
    to decode (or holds a NUL) at ``offset``."""
    line = raw.count(b"\n", 0, offset) + 1
    return f"not UTF-8 text (byte 0x{raw[offset]:02x} at offset {offset}, line {line})"


def parse_yaml(text: str, source: str) -> Any:
    """Parse one YAML document (module docstring: YAML 1.2 floats, duplicate keys rejected)."""
    try:
        loader = _Loader(text)  # the reader checks for non-printable characters here
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML: {exc}") from None
    loader.name = source  # PyYAML's error marks then name the file, not "<unicode string>"
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_duplicates(node, source)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{source}: not valid YAML: nested too deeply") from None
    finally:
        loader.dispose()


def _check_duplicates(root: yaml.Node, source: str) -> None:
    """Raise ConfigError for the first mapping that holds a key twice (iterative walk)."""
    stack: list[tuple[yaml.Node, str]] = [(root, "")]
    seen_nodes: set[int] = set()
    while stack:
        node, where = stack.pop()
        if id(node) in seen_nodes:  # an alias: already walked
            continue
        seen_nodes.add(id(node))
        if isinstance(node, yaml.MappingNode):
            lines: dict[tuple[str, str], int] = {}
            for key_node, value_node in node.value:
                name = str(key_node.value) if isinstance(key_node, yaml.ScalarNode) else "?"
                key = _key(where, name)
                line = key_node.start_mark.line + 1
                if isinstance(key_node, yaml.ScalarNode):
                    ident = (key_node.tag, key_node.value)
                    if ident in lines:
                        raise ConfigError(
                            f"{source}: {key}: duplicate key (lines {lines[ident]} and {line})")
                    lines[ident] = line
                stack.append((value_node, key))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((v, f"{where}[{i}]") for i, v in enumerate(node.value))


def load_yaml(path: str | pathlib.Path) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping; raise ConfigError naming the file."""
    return load_yaml_and_text(path)[0]


def load_yaml_and_text(path: str | pathlib.Path, *,
                       allow_empty: bool = True) -> tuple[dict[str, Any], str]:
    """:func:`load_yaml`, also returning the text as read (one read: what is validated is what
    a run log stores). An empty or comment-only file is an empty mapping, or with
    ``allow_empty=False`` a ConfigError naming the file (a config that would silently run on
    every default; an explicit ``{}`` still means "all defaults")."""
    path = pathlib.Path(path)
    text = read_text(path)
    data = parse_yaml(text, str(path))
    if data is None:
        if not allow_empty:
            raise ConfigError(f"{path}: the file is empty or only comments: nothing configured "
                              f"(write {{}} to run on every default; config/sim.yaml is a "
                              f"complete example)")
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data, text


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
    check_keys(data, list(fields), source=source, prefix=prefix)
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
        _check_str(fld.metadata, value, source, key)
        kwargs[name] = value
    return cls(**kwargs)


def check_keys(data: Mapping[Any, Any], known: list[str], *, source: str, prefix: str = "") -> None:
    """ConfigError for the first key of ``data`` (sorted) that is not in ``known``, with the
    closest known key as a hint (a composed config checks its sections' names with this)."""
    unknown = sorted(str(k) for k in data if not isinstance(k, str) or k not in known)
    if unknown:
        close = difflib.get_close_matches(unknown[0], known, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ConfigError(
            f"{source}: {_key(prefix, unknown[0])}: unknown key "
            f"({hint}known keys: {', '.join(known)})"
        )


def to_mapping(obj: Any) -> Any:
    """The plain data (dicts, lists, scalars) a dataclass instance was or could be read from."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, tuple | list):
        return [to_mapping(v) for v in obj]
    return obj


def check_instance(obj: T, source: str) -> T:
    """Validate a dataclass instance built in code (``dataclasses.replace``, CLI overrides) by
    the same rules as a file; returns the validated copy (ConfigError naming ``source``)."""
    return from_mapping(type(obj), to_mapping(obj), source=source)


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
        # A section written with nothing under it (`loop:`, or every key commented out) is
        # YAML null: it means "all defaults", as an absent section does.
        value = {} if value is None else value
        return from_mapping(tp, value, source=source, prefix=key, require_all=require_all)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{source}: {key}: expected a number, got {_tname(value)}")
        try:
            return float(value)
        except OverflowError:
            raise ConfigError(f"{source}: {key}: number too large ({_short(value)})") from None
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
    if isinstance(value, float) and not math.isfinite(value) and meta.get("finite", True):
        raise ConfigError(f"{source}: {key}: must be a finite number, got {value}")
    for name, (ok, op) in _RANGE_CHECKS.items():
        if name in meta and not ok(value, meta[name]):
            unit = f" {meta['unit']}" if "unit" in meta else ""
            raise ConfigError(
                f"{source}: {key}: must be {op} {meta[name]}{unit}, got {_short(value)}")


def _check_str(meta: Mapping[str, Any], value: Any, source: str, key: str) -> None:
    if isinstance(value, tuple):
        for i, v in enumerate(value):
            _check_str(meta, v, source, f"{key}[{i}]")
        return
    if not isinstance(value, str):
        return
    max_len = meta.get("max_len", MAX_STR_LEN)
    if len(value) > max_len:
        raise ConfigError(f"{source}: {key}: longer than {max_len} characters ({len(value)})")
    for i, ch in enumerate(value):
        if unicodedata.category(ch) in ("Cc", "Cs"):
            raise ConfigError(f"{source}: {key}: control character U+{ord(ch):04X} at index {i} "
                              "(not allowed in a config string)")
    pattern = meta.get("pattern")
    if pattern is not None and not re.fullmatch(pattern, value):
        what = meta.get("pattern_doc", f"must match {pattern}")
        raise ConfigError(f"{source}: {key}: {what}, got {_short(value)}")


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters (a message must stay one readable line)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**limit:
        return f"an integer of {len(str(abs(value)))} digits"
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def _tname(value: Any) -> str:
    return "null" if value is None else f"{type(value).__name__} {_short(value)}"
