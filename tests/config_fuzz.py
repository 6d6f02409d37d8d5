"""Mutants of the shipped daemon config for the config fuzz test (tests/test_config_fuzz.py).

`mutants(base, seed, n)` returns `n` (name, bytes) pairs, each a mutated YAML file made from the
`base` mapping (config/sim.yaml with its paths made absolute and short timeouts): deleted keys,
changed types, extreme numbers, NaN/inf, wrong nesting, unicode, non-UTF-8 bytes, duplicate keys,
huge strings, deep nesting, YAML 1.2 floats, and combinations of those. Deterministic for a
given seed, so a failure can be reproduced from the seed and the mutant's index alone.
"""

from __future__ import annotations

import copy
import random
from collections.abc import Callable
from typing import Any

import yaml

Tree = dict[str, Any]

# Values a leaf may be replaced by: wrong types, extremes, non-finite numbers, odd strings.
WRONG_TYPES: tuple[Any, ...] = ("fast", "", "1.0", "true", True, False, None, 0, 1, -1, 3,
                                2.5, [], [1, 2, 3], {}, {"a": 1}, ["x"], "null")
EXTREMES: tuple[Any, ...] = (0, -0.0, -1, 1e308, -1e308, 1e-308, 5e-324, 10**30, -(10**30),
                             2**63, 2**64 + 1, 10**400, 1e20, -1e20, 1e6, 65536, 3600.0001)
NON_FINITE_TEXT: tuple[str, ...] = (".nan", ".inf", "-.inf", ".NaN", "+.inf", "1e999")
FLOAT_TEXT: tuple[str, ...] = ("4e-3", "1E5", "1e0", "-2.5e-1", "0x1F", "1_000", "1:30",
                               "0o17", "1.5E+3", ".5", "5.", "1e-400")
UNICODE: tuple[str, ...] = ("BaseToTrackér", "ТипToTracker", "\u202etip", "e\u0301", "🦾",
                            "\x00", "a\x00b", "\x1b[31mred", "\t", " ", "a\nb", "\ud7ff",
                            "tip\u200b", "Ⅻ", "\ufeffbom")


def leaves(tree: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Paths of every value (sections and leaves) in a nested mapping/list."""
    out: list[tuple[Any, ...]] = []
    if isinstance(tree, dict):
        for k, v in tree.items():
            out.append((*path, k))
            out += leaves(v, (*path, k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            out.append((*path, i))
            out += leaves(v, (*path, i))
    return out


def _get(tree: Any, path: tuple[Any, ...]) -> Any:
    for p in path:
        tree = tree[p]
    return tree


def _set(tree: Any, path: tuple[Any, ...], value: Any) -> None:
    _get(tree, path[:-1])[path[-1]] = value


def _delete(tree: Any, path: tuple[Any, ...]) -> None:
    parent = _get(tree, path[:-1])
    if isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent.pop(path[-1])


class _Text:
    """A mutation that works on the YAML text: a placeholder token replaced after dumping."""

    def __init__(self, text: str) -> None:
        self.text = text


def _dump(tree: Tree, rng: random.Random) -> str:
    tokens: dict[str, str] = {}

    def swap(node: Any) -> Any:
        if isinstance(node, _Text):
            tok = f"TOKEN{len(tokens)}X"
            tokens[tok] = node.text
            return tok
        if isinstance(node, dict):
            return {k: swap(v) for k, v in node.items()}
        if isinstance(node, list):
            return [swap(v) for v in node]
        return node

    text = yaml.safe_dump(swap(tree), sort_keys=False, allow_unicode=rng.random() < 0.5,
                          default_flow_style=rng.choice([False, None]), width=10**9)
    for tok, raw in tokens.items():
        text = text.replace(tok, raw)
    return text


# --- tree mutations -----------------------------------------------------------------------------

def m_delete(tree: Tree, rng: random.Random) -> str:
    path = rng.choice(leaves(tree))
    _delete(tree, path)
    return f"delete {'.'.join(map(str, path))}"


def m_wrong_type(tree: Tree, rng: random.Random) -> str:
    path = rng.choice(leaves(tree))
    value = copy.deepcopy(rng.choice(WRONG_TYPES))
    _set(tree, path, value)
    return f"{'.'.join(map(str, path))} = {value!r}"


def m_extreme(tree: Tree, rng: random.Random) -> str:
    path = rng.choice(leaves(tree))
    value = rng.choice(EXTREMES)
    _set(tree, path, value)
    return f"{'.'.join(map(str, path))} = {value!r}"


def m_non_finite(tree: Tree, rng: random.Random) -> str:
    path = rng.choice(leaves(tree))
    text = rng.choice(NON_FINITE_TEXT)
    _set(tree, path, _Text(text))
    return f"{'.'.join(map(str, path))} = {text}"


def m_float_text(tree: Tree, rng: random.Random) -> str:
    path = rng.choice(leaves(tree))
    text = rng.choice(FLOAT_TEXT)
    _set(tree, path, _Text(text))
    return f"{'.'.join(map(str, path))} = {text}"


def m_nesting(tree: Tree, rng: random.Random) -> str:
    path = rng.choice(leaves(tree))
    value = _get(tree, path)
    kind = rng.randrange(4)
    if kind == 0:
        _set(tree, path, {"value": value})
        return f"{'.'.join(map(str, path))} nested in a mapping"
    if kind == 1:
        _set(tree, path, [value])
        return f"{'.'.join(map(str, path))} wrapped in a list"
    if kind == 2 and len(path) >= 2:  # move a leaf to the top level or another section
        _delete(tree, path)
        section = rng.choice([s for s in tree if isinstance(tree[s], dict)] or [None])
        if section is None:
            tree[str(path[-1])] = value
        else:
            tree[section][str(path[-1])] = value
        return f"{'.'.join(map(str, path))} moved to {section}"
    depth = rng.choice([5, 50, 3000])  # as text: PyYAML's dumper would recurse too deep
    _set(tree, path, _Text("[" * depth + "1" + "]" * depth))
    return f"{'.'.join(map(str, path))} nested deeply"


def m_unicode(tree: Tree, rng: random.Random) -> str:
    path = rng.choice(leaves(tree))
    value = rng.choice(UNICODE)
    _set(tree, path, value)
    return f"{'.'.join(map(str, path))} = {value!r}"


def m_huge_string(tree: Tree, rng: random.Random) -> str:
    path = rng.choice(leaves(tree))
    n = rng.choice([300, 5000, 1_000_000])
    _set(tree, path, _Text('"' + rng.choice("a/é.") * n + '"'))  # as text: the emitter is slow
    return f"{'.'.join(map(str, path))} = huge string ({n})"


def m_unknown_key(tree: Tree, rng: random.Random) -> str:
    path = rng.choice([p for p in leaves(tree) if isinstance(_get(tree, p), dict)] or [()])
    target = _get(tree, path) if path else tree
    name = rng.choice(["bogus", "rate", "Kind", "k_swich", "1", "true"])
    target[name] = 1
    return f"unknown key {'.'.join(map(str, (*path, name)))}"


TREE_MUTATIONS: tuple[Callable[[Tree, random.Random], str], ...] = (
    m_delete, m_wrong_type, m_extreme, m_non_finite, m_float_text, m_nesting, m_unicode,
    m_huge_string, m_unknown_key,
)


# --- byte mutations (applied to the dumped text) ------------------------------------------------

def b_duplicate_key(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    lines = data.split(b"\n")
    candidates = [i for i, line in enumerate(lines) if b":" in line and not line.startswith(b"#")]
    if not candidates:
        return data, "no line to duplicate"
    i = rng.choice(candidates)
    lines.insert(i + 1, lines[i])
    return b"\n".join(lines), f"duplicate line {i + 1}"


def b_latin1(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    return b"# r\xe9glage du banc\n" + data, "Latin-1 comment"


def b_utf16(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    return data.decode("utf-8").encode(rng.choice(["utf-16", "utf-16-le", "utf-32"])), "UTF-16/32"


def b_binary(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    n = rng.choice([16, 4096])
    return bytes(rng.randrange(256) for _ in range(n)), f"{n} random bytes"


def b_bad_byte(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    i = rng.randrange(len(data) + 1)
    bad = bytes([rng.choice([0xFF, 0xC3, 0x80, 0xFE, 0x00, 0x07])])
    return data[:i] + bad + data[i:], f"byte {bad!r} at {i}"


def b_truncate(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    i = rng.randrange(len(data) + 1)
    return data[:i], f"truncated at {i}"


def b_yaml_tricks(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    trick = rng.choice([
        b"",
        b"- 1\n- 2\n",
        b"just a string\n",
        b"--- {}\n--- {}\n",
        b"a: &a [1, 2]\nb: *a\n",
        b"!!python/object/apply:os.system ['true']\n",
        b"loop: !!binary aGVsbG8=\n",
        b"? [1, 2]\n: 3\n",
        b"loop:\n  <<: {rate_hz: 50}\n  rate_hz: 60\n",
        b"loop: {rate_hz: 50, rate_hz: 60}\n",
        b"\t loop: 1\n",
        b"loop:\n  rate_hz: 1e2\n",
        b"%YAML 1.1\n---\nloop: {rate_hz: 50}\n",
    ])
    return trick if rng.random() < 0.5 else data + b"\n" + trick, f"yaml trick {trick[:30]!r}"


BYTE_MUTATIONS: tuple[Callable[[bytes, random.Random], tuple[bytes, str]], ...] = (
    b_duplicate_key, b_latin1, b_utf16, b_binary, b_bad_byte, b_truncate, b_yaml_tricks,
)


def mutant(base: Tree, rng: random.Random) -> tuple[bytes, str]:
    """One mutant: 1-3 tree mutations, then (sometimes) one byte mutation."""
    tree = copy.deepcopy(base)
    what = []
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        if not leaves(tree):
            break
        what.append(rng.choice(TREE_MUTATIONS)(tree, rng))
    data = _dump(tree, rng).encode("utf-8", "surrogatepass")
    if rng.random() < 0.3:
        data, w = rng.choice(BYTE_MUTATIONS)(data, rng)
        what.append(w)
    return data, "; ".join(what)


def mutants(base: Tree, seed: int, n: int) -> list[tuple[str, bytes]]:
    rng = random.Random(seed)
    return [(f"#{i}: {desc}", data) for i, (data, desc) in
            ((i, mutant(base, rng)) for i in range(n))]
