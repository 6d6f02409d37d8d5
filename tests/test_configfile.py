"""controller.config.configfile: YAML → frozen dataclass, every error path names file and key."""

from __future__ import annotations

import dataclasses
import pathlib
import re
from dataclasses import dataclass, field
from typing import Literal, Optional

import pytest

from controller.config.configfile import ConfigError, describe, from_mapping, load, load_yaml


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
