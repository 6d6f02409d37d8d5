"""The installed import names live under one namespace, ``smactl``: importing every module of
``smactl.controller``, ``smactl.drivers`` and ``smactl.sim`` loads no top-level ``controller``,
``drivers`` or ``sim`` module (names that would squat generic ones in a user's environment, and
two copies of one module, with two copies of its classes, if both were imported)."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

REPO = pathlib.Path(__file__).resolve().parent.parent

PROBE = r"""
import importlib, json, pkgutil, sys
import smactl
failed = {}
names = []
for info in pkgutil.walk_packages(smactl.__path__, "smactl."):
    if info.name.endswith("__main__"):
        continue  # runs the CLI
    names.append(info.name)
    try:
        importlib.import_module(info.name)
    except ImportError as exc:  # an optional dependency (e.g. dask) missing here
        failed[info.name] = repr(exc)
bare = sorted(m for m in sys.modules if m.split(".")[0] in ("controller", "drivers", "sim"))
print(json.dumps({"names": names, "bare": bare, "failed": failed}))
"""


def test_every_module_imports_under_smactl_and_nothing_bare(tmp_path: pathlib.Path) -> None:
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300, check=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    assert len(result["names"]) > 100, result["names"]  # the walk did see the tree
    assert not result["bare"], result["bare"]
    ours = {k: v for k, v in result["failed"].items() if "smactl" in v or "controller" in v}
    assert not ours, ours


def test_the_repository_folders_are_the_namespace() -> None:
    for name in ("controller", "drivers", "sim"):
        link = REPO / "smactl" / name
        assert link.is_symlink() and link.resolve() == (REPO / name).resolve(), link
