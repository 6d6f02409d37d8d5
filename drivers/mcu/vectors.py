"""Parser of the protocol test vectors `firmware/vectors.txt` (format in firmware/PROTOCOL.md).

One vector a line, `#` starts a comment, fields separated by ` | `:
``frame | NAME | HEX | TYPE SEQ PAYLOADHEX``, ``reject | NAME | HEX | REASON`` and
``exchange | SCENARIO.STEP | HEX | REPLYTYPE FIELD=VALUE ...`` (REPLYTYPE NONE: no reply).
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

VECTORS_PATH = pathlib.Path(__file__).resolve().parent.parent.parent / "firmware" / "vectors.txt"
REJECT_REASONS = ("crc", "len", "truncated")
REPLY_TYPES = ("IDENT", "STATUS", "ERROR", "NONE")  # NONE: the request gets no reply
# The board the exchange vectors were written for (protocol v3: their session numbers depend on
# its id); an MCU that runs them must report this id, from a first boot (erased epoch).
VECTORS_BOARD_ID = 0x5EED0001


class VectorFileError(ValueError):
    """A malformed line in the vectors file (the message names the file and line)."""


@dataclass(frozen=True)
class FrameVector:
    name: str
    data: bytes
    type: int
    seq: int
    payload: bytes


@dataclass(frozen=True)
class RejectVector:
    name: str
    data: bytes
    reason: str


@dataclass(frozen=True)
class ExchangeVector:
    scenario: str
    step: str
    data: bytes
    reply_type: str
    fields: dict[str, int]

    @property
    def name(self) -> str:
        return f"{self.scenario}.{self.step}"


@dataclass
class Vectors:
    frames: list[FrameVector] = field(default_factory=list)
    rejects: list[RejectVector] = field(default_factory=list)
    exchanges: list[ExchangeVector] = field(default_factory=list)

    def scenarios(self) -> dict[str, list[ExchangeVector]]:
        """Exchange steps grouped by scenario, in file order."""
        out: dict[str, list[ExchangeVector]] = {}
        for ex in self.exchanges:
            out.setdefault(ex.scenario, []).append(ex)
        return out


def _hex(text: str, where: str) -> bytes:
    try:
        return bytes.fromhex(text)
    except ValueError as exc:
        raise VectorFileError(f"{where}: bad hex {text!r}") from exc


def parse_vectors(text: str, source: str = "<string>") -> Vectors:
    vectors = Vectors()
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        where = f"{source}:{lineno}"
        parts = [p.strip() for p in line.split(" | ")]
        if len(parts) != 4:
            raise VectorFileError(f"{where}: expected 4 fields separated by ' | ', got {parts}")
        kind, name, hex_text, expect = parts
        data = _hex(hex_text, where)
        if kind == "frame":
            words = expect.split()
            if len(words) != 3:
                raise VectorFileError(f"{where}: frame expects 'TYPE SEQ PAYLOADHEX'")
            try:
                type_, seq = int(words[0], 0), int(words[1], 0)
            except ValueError as exc:
                raise VectorFileError(f"{where}: bad TYPE or SEQ in {expect!r}") from exc
            payload = b"" if words[2] == "-" else _hex(words[2], where)
            vectors.frames.append(FrameVector(name, data, type_, seq, payload))
        elif kind == "reject":
            if expect not in REJECT_REASONS:
                raise VectorFileError(f"{where}: reason {expect!r} not in {REJECT_REASONS}")
            vectors.rejects.append(RejectVector(name, data, expect))
        elif kind == "exchange":
            scenario, dot, step = name.partition(".")
            words = expect.split()
            if not dot or not words or words[0] not in REPLY_TYPES:
                raise VectorFileError(f"{where}: exchange expects SCENARIO.STEP and a reply type")
            fields: dict[str, int] = {}
            for word in words[1:]:
                key, eq, value = word.partition("=")
                try:
                    fields[key] = int(value, 0)
                except ValueError as exc:
                    raise VectorFileError(f"{where}: bad field {word!r}") from exc
                if not eq:
                    raise VectorFileError(f"{where}: bad field {word!r}")
            vectors.exchanges.append(ExchangeVector(scenario, step, data, words[0], fields))
        else:
            raise VectorFileError(f"{where}: unknown kind {kind!r}")
    return vectors


def load_vectors(path: pathlib.Path | str = VECTORS_PATH) -> Vectors:
    """Read a vectors file (default: the source checkout's firmware/vectors.txt, which only a
    checkout has: the vectors belong to the firmware sources, not to the installed package)."""
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise VectorFileError(
            f"{path}: protocol test vectors not found (they ship with the source checkout's"
            " firmware/, not with an installed smactl)"
        ) from None
    return parse_vectors(text, source=str(path))
