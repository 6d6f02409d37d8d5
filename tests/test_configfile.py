"""controller.config.configfile: YAML → frozen dataclass, every error path names file and key."""

from __future__ import annotations

import dataclasses
import math
import pathlib
import re
from dataclasses import dataclass, field
from typing import Literal, Optional

import pytest
import yaml

from smactl.controller.config.configfile import (
    ConfigError,
    check_instance,
    describe,
    from_mapping,
    load,
    load_yaml,
    to_mapping,
)


@dataclass(frozen=True)
class Inner:
    gain: float = field(default=1.0, metadata={"exclusive_min": 0, "unit": "1/s", "doc": "a gain"})
    count: int = field(default=3, metadata={"min": 1, "max": 10})


@dataclass(frozen=True)
class Outer:
    name: str
    rate: float = field(default=0.5, metadata={"min": 0, "max": 1})
    enabled: bool = True
    mode: Literal["fast", "slow"] = "fast"
    phases: Literal[2, 3] = 2
    limits: tuple[float, ...] = field(default=(1.0, 2.0), metadata={"min": 0})
    pair: tuple[int, str] = (1, "a")
    maybe: float | None = None
    old_style: Optional[int] = None  # noqa: UP045
    inner: Inner = field(default_factory=Inner)


SRC = "cfg.yaml"


def build(**data: object) -> Outer:
    return from_mapping(Outer, {"name": "x", **data}, source=SRC)


def test_defaults_and_conversion() -> None:
    cfg = build(rate=1, limits=[3, 4.5], inner={"gain": 2}, maybe=7, old_style=None)
    assert cfg.rate == 1.0 and isinstance(cfg.rate, float)
    assert cfg.limits == (3.0, 4.5) and all(isinstance(v, float) for v in cfg.limits)
    assert cfg.inner == Inner(gain=2.0, count=3)
    assert cfg.maybe == 7.0 and cfg.old_style is None
    assert cfg.mode == "fast" and cfg.enabled is True
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.rate = 0.1  # type: ignore[misc]


@pytest.mark.parametrize(
    ("data", "key", "fragment"),
    [
        ({"bogus": 1}, "bogus", "unknown key"),
        ({"inner": {"gian": 1}}, "inner.gian", "unknown key"),
        ({"rate": "fast"}, "rate", "expected a number"),
        ({"rate": True}, "rate", "expected a number"),
        ({"rate": None}, "rate", "expected a number"),
        ({"inner": {"count": 2.0}}, "inner.count", "expected an integer"),
        ({"inner": {"count": False}}, "inner.count", "expected an integer"),
        ({"enabled": 1}, "enabled", "expected bool"),
        ({"name": 5}, "name", "expected str"),
        ({"mode": "medium"}, "mode", "must be one of"),
        ({"phases": 4}, "phases", "must be one of"),
        ({"phases": True}, "phases", "must be one of"),
        ({"limits": 3}, "limits", "expected a list"),
        ({"limits": [1, "a"]}, "limits[1]", "expected a number"),
        ({"limits": [1, -1]}, "limits[1]", "must be >= 0"),
        ({"pair": [1]}, "pair", "expected a list of 2 items"),
        ({"pair": [1, 2]}, "pair[1]", "expected str"),
        ({"rate": -0.1}, "rate", "must be >= 0"),
        ({"rate": 1.5}, "rate", "must be <= 1"),
        ({"inner": {"gain": 0}}, "inner.gain", "must be > 0 1/s"),
        ({"inner": {"count": 11}}, "inner.count", "must be <= 10"),
        ({"inner": [1, 2]}, "inner", "expected a mapping"),
        ({"maybe": "x"}, "maybe", "expected a number"),
    ],
)
def test_errors_name_file_and_key(data: dict, key: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        build(**data)
    msg = str(err.value)
    assert msg.startswith(f"{SRC}: {key}: "), msg
    assert fragment in msg


def test_missing_required_key() -> None:
    with pytest.raises(ConfigError, match=r"^cfg\.yaml: name: missing required key$"):
        from_mapping(Outer, {}, source=SRC)


def test_top_level_not_mapping() -> None:
    with pytest.raises(ConfigError, match=r"^cfg\.yaml: <top level>: expected a mapping"):
        from_mapping(Outer, [1, 2], source=SRC)  # type: ignore[arg-type]


def test_exclusive_max() -> None:
    @dataclass(frozen=True)
    class C:
        v: float = field(default=0.0, metadata={"exclusive_max": 1})

    assert from_mapping(C, {"v": 0.99}, source=SRC).v == 0.99
    with pytest.raises(ConfigError, match=r"^cfg\.yaml: v: must be < 1"):
        from_mapping(C, {"v": 1}, source=SRC)


def test_unsupported_type_is_a_programming_error() -> None:
    @dataclass(frozen=True)
    class C:
        v: list[int] = field(default_factory=list)

    with pytest.raises(TypeError):
        from_mapping(C, {"v": [1]}, source=SRC)
    with pytest.raises(TypeError):
        from_mapping(int, {}, source=SRC)  # type: ignore[type-var]


def test_load_yaml_and_load(tmp_path: pathlib.Path) -> None:
    good = tmp_path / "good.yaml"
    good.write_text("name: hello\ninner:\n  gain: 3\n")
    assert load(Outer, good) == Outer(name="hello", inner=Inner(gain=3.0))
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_yaml(empty) == {}
    bad_key = tmp_path / "bad.yaml"
    bad_key.write_text("name: hello\ninner:\n  gain: -1\n")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(bad_key))}: inner\.gain: must be > 0"):
        load(Outer, bad_key)


def test_load_yaml_errors(tmp_path: pathlib.Path) -> None:
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(missing))}: file not found"):
        load_yaml(missing)
    broken = tmp_path / "broken.yaml"
    broken.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(broken))}: not valid YAML"):
        load_yaml(broken)
    scalar = tmp_path / "scalar.yaml"
    scalar.write_text("- 1\n- 2\n")
    pattern = rf"^{re.escape(str(scalar))}: top level must be a mapping, got list"
    with pytest.raises(ConfigError, match=pattern):
        load_yaml(scalar)
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(tmp_path))}: cannot read"):
        load_yaml(tmp_path)  # a directory


def test_describe_lists_leaf_keys_with_units() -> None:
    lines = describe(Outer)
    assert "name = (required)" in lines
    assert any(line.startswith("inner.gain = 1.0 [1/s]  a gain") for line in lines)
    assert len(lines) == 11


def test_require_all() -> None:
    full = {"name": "x", "inner": {"gain": 1.0, "count": 3}}
    rest = {f.name: getattr(Outer(name="x"), f.name) for f in dataclasses.fields(Outer)}
    rest = {k: list(v) if isinstance(v, tuple) else v for k, v in rest.items()} | full
    assert from_mapping(Outer, rest, source=SRC, require_all=True) == Outer(name="x")
    no_rate = {k: v for k, v in rest.items() if k != "rate"}
    with pytest.raises(ConfigError, match=r"^cfg\.yaml: rate: missing required key$"):
        from_mapping(Outer, no_rate, source=SRC, require_all=True)
    assert from_mapping(Outer, no_rate, source=SRC).rate == 0.5
    nested = rest | {"inner": {"gain": 1.0}}
    with pytest.raises(ConfigError, match=r"^cfg\.yaml: inner\.count: missing required key$"):
        from_mapping(Outer, nested, source=SRC, require_all=True)


# --- hostile input (each of these was a traceback, a hang or a silent acceptance) --------------

@dataclass(frozen=True)
class Timing:
    timeout_s: float = field(default=1.0, metadata={"exclusive_min": 0, "max": 3600})
    gain: float = 1.0
    count: int = 3
    axis: tuple[float, float] = (1.0, 0.0)
    label: str = "x"
    host: str = field(default="h", metadata={"pattern": r"[a-z]+", "pattern_doc": "lower case"})
    inner: Inner = field(default_factory=Inner)


def load_text(tmp_path: pathlib.Path, text: str | bytes, name: str = "c.yaml") -> Timing:
    p = tmp_path / name
    if isinstance(text, str):
        p.write_text(text, encoding="utf-8")
    else:
        p.write_bytes(text)
    return load(Timing, p)


@pytest.mark.parametrize(
    ("raw", "byte", "offset"),
    [
        (b"# r\xe9glage du banc\ntimeout_s: 2\n", 0xE9, 3),  # a Latin-1 comment
        ("timeout_s: 2\n".encode("utf-16"), 0xFF, 0),  # UTF-16 with its BOM
        ("timeout_s: 2\n".encode("utf-16-le"), 0x00, 1),  # UTF-16 without: NULs
        (bytes(range(128, 256)), 0x80, 0),  # binary
    ],
)
def test_not_utf8_is_named_with_the_byte(tmp_path: pathlib.Path, raw: bytes, byte: int,
                                         offset: int) -> None:
    with pytest.raises(ConfigError) as err:
        load_text(tmp_path, raw)
    assert str(err.value).startswith(
        f"{tmp_path / 'c.yaml'}: not UTF-8 text (byte 0x{byte:02x} at offset {offset}, line 1)")


@pytest.mark.parametrize("text", [".inf", "-.inf", ".nan", ".NaN", "1e999", "-1e400"])
def test_non_finite_numbers_rejected(tmp_path: pathlib.Path, text: str) -> None:
    with pytest.raises(ConfigError, match=r": gain: must be a finite number, got (-?inf|nan)$"):
        load_text(tmp_path, f"gain: {text}\n")
    with pytest.raises(ConfigError, match=r": axis\[1\]: must be a finite number"):
        load_text(tmp_path, f"axis: [1, {text}]\n")


def test_finite_false_lets_a_field_document_inf() -> None:
    @dataclass(frozen=True)
    class C:
        limit: float = field(default=math.inf, metadata={"finite": False, "doc": "inf: none"})

    assert from_mapping(C, {"limit": math.inf}, source=SRC).limit == math.inf


def test_huge_numbers(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ConfigError, match=r"^.*c\.yaml: gain: number too large \(an integer of"):
        load_text(tmp_path, f"gain: {10**400}\n")
    with pytest.raises(ConfigError, match=r": timeout_s: must be <= 3600, got 1e\+308$"):
        load_text(tmp_path, "timeout_s: 1e308\n")


def test_yaml_12_floats_and_ints_stay_ints(tmp_path: pathlib.Path) -> None:
    cfg = load_text(tmp_path, "gain: 4e-3\ntimeout_s: 1E2\naxis: [1.0e5, -2.5E-1]\ncount: 50\n")
    assert cfg.gain == 0.004 and cfg.timeout_s == 100.0 and cfg.axis == (1e5, -0.25)
    assert cfg.count == 50 and type(cfg.count) is int
    with pytest.raises(ConfigError, match=r": count: expected an integer, got float 100\.0"):
        load_text(tmp_path, "count: 1e2\n")
    assert load_yaml_text(tmp_path, "a: 0x1F\nb: 1_000\nc: .5\nd: e5\ne: 1.2.3\n") == {
        "a": 31, "b": 1000, "c": 0.5, "d": "e5", "e": "1.2.3"}
    assert yaml.safe_load("a: 4e-3") == {"a": "4e-3"}  # PyYAML's own loader is left alone


def load_yaml_text(tmp_path: pathlib.Path, text: str) -> dict:
    p = tmp_path / "y.yaml"
    p.write_text(text)
    return load_yaml(p)


@pytest.mark.parametrize(
    ("text", "key", "lines"),
    [
        ("gain: 1\ncount: 2\ngain: 3\n", "gain", (1, 3)),
        ("inner:\n  gain: 1\n  count: 2\n  gain: 3\n", "inner.gain", (2, 4)),
        ("inner: {gain: 1, gain: 2}\n", "inner.gain", (1, 1)),
        ("inner:\n  gain: 1\nlabel: a\ninner:\n  count: 2\n", "inner", (1, 4)),
    ],
)
def test_duplicate_key_named_with_both_lines(tmp_path: pathlib.Path, text: str, key: str,
                                             lines: tuple[int, int]) -> None:
    with pytest.raises(ConfigError) as err:
        load_text(tmp_path, text)
    assert str(err.value) == (f"{tmp_path / 'c.yaml'}: {key}: duplicate key "
                              f"(lines {lines[0]} and {lines[1]})")


def test_aliases_are_not_duplicates(tmp_path: pathlib.Path) -> None:
    cfg = load_text(tmp_path, "axis: &a [2, 3]\ninner: {gain: 2}\nlabel: y\n")
    assert cfg.axis == (2.0, 3.0)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ('label: "a\\0b"\n', "label: control character U+0000 at index 1"),
        ('label: "\\e[31m"\n', "label: control character U+001B at index 0"),
        ('label: "\\ud800"\n', "label: control character U+D800"),
        (f"label: {'a' * 5000}\n", "label: longer than 4096 characters (5000)"),
        ("host: ABC\n", "host: lower case, got 'ABC'"),
        ("[" * 5000 + "]" * 5000 + "\n", "not valid YAML: nested too deeply"),
        ("- 1\n---\n- 2\n", "not valid YAML: expected a single document"),
        ("label: !!python/object/apply:os.system ['true']\n", "not valid YAML"),
        ("\x07label: a\n", "not valid YAML"),
        ("gian: 1\n", "gian: unknown key (did you mean 'gain'?"),
        ("1: 2\n", "1: unknown key"),
    ],
)
def test_hostile_text_is_a_config_error(tmp_path: pathlib.Path, text: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_text(tmp_path, text)
    msg = str(err.value)
    assert msg.startswith(f"{tmp_path / 'c.yaml'}: "), msg
    assert fragment in msg, msg
    assert len(msg) < 400, msg  # one readable line, even for a 5000-character value


def test_yaml_errors_name_the_file_not_unicode_string(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ConfigError) as err:
        load_text(tmp_path, "a: [1, 2\n")
    assert "<unicode string>" not in str(err.value) and "c.yaml" in str(err.value)


def test_null_section_means_defaults(tmp_path: pathlib.Path) -> None:
    assert load_text(tmp_path, "inner:\n  # gain: 2\n").inner == Inner()


def test_check_instance_applies_the_file_rules() -> None:
    good = Timing(timeout_s=2.0)
    assert check_instance(good, SRC) == good
    with pytest.raises(ConfigError, match=r"^cfg\.yaml: timeout_s: must be a finite number"):
        check_instance(dataclasses.replace(good, timeout_s=math.inf), SRC)
    with pytest.raises(ConfigError, match=r"^cfg\.yaml: inner\.count: must be <= 10"):
        check_instance(dataclasses.replace(good, inner=Inner(count=11)), SRC)
    assert to_mapping(good)["axis"] == [1.0, 0.0]


def test_a_file_too_large_is_refused_before_parsing(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ConfigError, match=r"c\.yaml: too large for a config file \(2000008 bytes"):
        load_text(tmp_path, "label: " + "a" * 2_000_000 + "\n")
