"""`smactl plot`, `smactl log recover` and `smactl log info`: looking at run logs from the shell.

The work is in `controller.runlog` (plot, mcapread, mcaprecover); this module only parses the
command line, prints, and maps bad input to exit status 2 with a message naming the file.
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
import warnings
from pathlib import Path

from smactl.controller.cli.jsonout import JSON_HELP, write_json
from smactl.controller.runlog.folderlock import FileInUseError, FolderLock, holder
from smactl.controller.runlog.mcapread import LogDamageWarning, NotMcapError, info
from smactl.controller.runlog.mcaprecover import recover, recover_folder
from smactl.controller.runlog.plot import plot_run


def add_cli(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add `plot FILE [-o PNG]`, `log recover FILE|FOLDER` and `log info FILE`."""
    _add_plot(subparsers)
    _add_log(subparsers)


def _cmd_plot(args: argparse.Namespace) -> int:
    src = Path(args.file)
    if not src.is_file():
        print(f"smactl plot: {src}: no such file", file=sys.stderr)
        return 2
    out = Path(args.output) if args.output else src.with_suffix(".png")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LogDamageWarning)
        try:
            plot_run(src, out)
        except ValueError as exc:  # not MCAP, no cycles
            print(f"smactl plot: {exc}", file=sys.stderr)
            return 2
    for w in caught:
        print(f"smactl plot: warning: {w.message}", file=sys.stderr)
    print(out)
    return 0


def _add_plot(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    p = subparsers.add_parser("plot", help="draw a run log like the paper's Figure 12 (PNG)")
    p.add_argument("file", help="an .mcap run log")
    p.add_argument("-o", "--output", help="PNG path (default: next to the log, .png)")
    p.set_defaults(func=_cmd_plot)
    return p


def _cmd_recover(args: argparse.Namespace) -> int:
    target = Path(args.file)
    if not target.exists():
        print(f"smactl log recover: {target}: no such file", file=sys.stderr)
        return 2
    try:
        if target.is_dir():
            if FolderLock.is_held(target):
                print(f"note: {target} is in use by {holder(target) or 'a running daemon'}; "
                      f"its live log is left alone", file=sys.stderr)
            reports = recover_folder(target, keep_partial=not args.no_keep)
        else:
            reports = [recover(target, keep_partial=not args.no_keep, force=args.force)]
    except (NotMcapError, FileInUseError) as exc:
        print(f"smactl log recover: {exc}", file=sys.stderr)
        return 2
    if not reports:
        print(f"{target}: no unfinished logs")
    for r in reports:
        print(r.summary())
    return 2 if any(r.skipped.startswith(str(r.path) + ": not an MCAP") for r in reports) else 0


def _cmd_info(args: argparse.Namespace) -> int:
    p = Path(args.file)
    if not p.is_file():
        print(f"smactl log info: {p}: no such file", file=sys.stderr)
        return 2
    try:
        d = info(p)
    except NotMcapError as exc:
        print(f"smactl log info: {exc}", file=sys.stderr)
        return 2
    if args.json is not None:
        write_json(args.json, d)
        return 0
    start_dt = dt.datetime.fromtimestamp(d["start_ns"] / 1e9, dt.UTC)
    start = start_dt.isoformat(timespec="milliseconds")
    print(f"file:      {d['path']} ({d['size_bytes']} bytes)")
    state = "complete" if d["complete"] else "NOT complete (run `smactl log recover`)"
    print(f"state:     {state}" + (f"; scan stopped: {d['error']}" if d["error"] else ""))
    if d["damage"]:
        unknown = " (and an unknown number)" if d["messages_lost_unknown"] else ""
        print(f"DAMAGED:   {len(d['damage'])} region(s), {d['messages_lost']} messages "
              f"lost{unknown}; `smactl log recover --force {p}` keeps every intact chunk")
        for dm in d["damage"]:
            print(f"  {dm['text']}")
    else:
        print("integrity: every chunk's CRC checks out")
    print(f"start:     {start}")
    print(f"duration:  {d['duration_s']:.3f} s")
    print(f"messages:  {d['messages']}")
    for topic, c in sorted(d["channels"].items()):
        rate = c["messages"] / d["duration_s"] if d["duration_s"] > 0 else 0.0
        print(f"  {topic:<16} {c['messages']:>8}  {rate:7.1f} Hz  {c['schema']}")
    for a in d["attachments"]:
        print(f"attachment: {a['name']} ({a['media_type']}, {a['size_bytes']} bytes)")
    for name, md in d["metadata"].items():
        print(f"metadata:  {name}: {md}")
    return 0


def _add_log(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    log = subparsers.add_parser("log", help="inspect and recover MCAP run logs")
    sub = log.add_subparsers(dest="log_command", required=True)
    rec = sub.add_parser("recover", help="rewrite an unfinished (crashed) or damaged log into a "
                         "valid one, keeping every intact chunk")
    rec.add_argument("file", help="an .mcap file, or a folder: recover every unfinished log in it")
    rec.add_argument("--no-keep", action="store_true",
                     help="do not keep the original bytes as <file>.partial")
    rec.add_argument("--force", action="store_true",
                     help="rewrite a complete file even if every chunk is intact")
    rec.set_defaults(func=_cmd_recover)
    inf = sub.add_parser("info", help="channels, message counts, duration, attachments, damage")
    inf.add_argument("file", help="an .mcap run log")
    inf.add_argument("--json", type=Path, default=None, metavar="PATH", help=JSON_HELP)
    inf.set_defaults(func=_cmd_info)
    return log
