"""`--json PATH` means one thing in every command: write the JSON to PATH ('-': stdout)."""

from __future__ import annotations

import json
import pathlib
from typing import Any

JSON_HELP = "write the result as JSON to this file ('-': stdout)"


def write_json(path: pathlib.Path | str, data: Any, **dumps: Any) -> None:
    """`data` as indented JSON to `path`, or to stdout for '-' (its folder made if missing)."""
    text = json.dumps(data, indent=2, **dumps)
    if str(path) == "-":
        print(text)
        return
    p = pathlib.Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text + "\n", encoding="utf-8")
