"""A normal (non-editable) install works: the wheel carries the shipped model and plant defaults
(package smactl_data) and the installed commands find them through importlib.resources, run
from a folder outside the repository: `smactl init`, `smactl demo` and the first stage of
`smactl commission --sim`, with logs where the user said and nothing inside site-packages.

The wheel is built from a copy of the source tree (so the build leaves nothing in the
checkout) and installed with --no-deps into a fresh venv. Its dependencies come from this test
environment's site-packages through a .pth file (a path line only: this environment's own
editable smactl is not activated), so nothing is downloaded.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys
import sysconfig

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent


def _run(args: list[str], cwd: pathlib.Path, timeout_s: float = 600.0,
         returncode: int = 0) -> str:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV", "SMACTL_LOG_DIR")}
    out = subprocess.run(
        args, cwd=cwd, capture_output=True, text=True, timeout=timeout_s, check=False, env=env
    )
    assert out.returncode == returncode, f"{args} failed:\n{out.stdout}\n{out.stderr}"
    return out.stdout + out.stderr


@pytest.mark.slow
def test_wheel_install_runs_init_demo_and_commission_outside_the_repo(
        tmp_path: pathlib.Path) -> None:
    src = tmp_path / "src"
    shutil.copytree(
        REPO,
        src,
        symlinks=True,
        ignore=shutil.ignore_patterns(
            ".git", ".venv", "logs", "build", "dist", "*.egg-info", "__pycache__", ".*_cache",
            ".hypothesis", "tests",
        ),
    )
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "-q", "-w", str(wheels)], src)
    (wheel,) = wheels.glob("smactl-*.whl")

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], tmp_path)
    py = venv / "bin" / "python"
    _run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)], tmp_path)
    site = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                tmp_path).strip()
    deps = sysconfig.get_paths()["purelib"]  # numpy, scipy, ... of this test environment
    (pathlib.Path(site) / "smactl-test-deps.pth").write_text(deps + "\n")

    work = tmp_path / "elsewhere"
    work.mkdir()
    where = json.loads(_run([str(py), "-c", (
        "import json, smactl.controller as controller, smactl_data;"
        "from smactl.controller.config.controller_config import DEFAULT_MODEL;"
        "from smactl.sim.plant.params import DEFAULT_PLANT_CONFIG;"
        "print(json.dumps([controller.__file__, str(DEFAULT_MODEL), str(DEFAULT_PLANT_CONFIG)]))"
    )], work))
    for path in where:  # the installed copy, not the checkout
        assert pathlib.Path(path).is_relative_to(venv), where
    assert pathlib.Path(where[1]).is_file() and pathlib.Path(where[2]).is_file()
    # one namespace: the wheel installs no generic top-level controller/drivers/sim
    squat = subprocess.run([str(py), "-c", "import controller"], cwd=work, capture_output=True,
                           text=True, check=False)
    assert squat.returncode != 0 and "No module named 'controller'" in squat.stderr

    smactl = venv / "bin" / "smactl"
    assert _run([str(smactl), "--version"], work).strip() == "smactl 0.1.0"

    # init: the shipped configs copied out, with a log folder, the unit filled in
    out = _run([str(smactl), "init", "lab"], work)
    lab = work / "lab"
    assert f"wrote {lab / 'sim.yaml'}" in out and (lab / "logs").is_dir(), out
    unit = (lab / "smactl.service").read_text()
    assert f"ExecStart={smactl} run --config {lab / 'hardware.yaml'}" in unit
    _run([str(smactl), "init", "lab"], work, returncode=2)  # no silent overwrite

    out = _run([str(smactl), "demo", "--periods", "0.2", "--logs", str(work / "demo-logs"),
                "--json", str(work / "demo.json")], work)
    summary = json.loads((work / "demo.json").read_text())
    assert summary["controller"] == "iismc", out
    assert list((work / "demo-logs").rglob("*.mcap")), "the demo wrote no MCAP log"

    # commission on the simulator, first stage (its logs under --out), from the shipped config
    out = _run([str(smactl), "commission", "--sim", "--out", "comm", "--until", "identify",
                "--no-progress"], work)
    assert len(list((work / "comm" / "logs").rglob("*.mcap"))) == 3, out  # 2 steps, 1 ramp

    # the daemon config's log folder: a copy's is beside it; the shipped one's is ./logs
    where = json.loads(_run([str(py), "-c", (
        "import json; from smactl.controller.config import shipped;"
        "from smactl.controller.config.daemon_config import load_daemon_config as L;"
        "print(json.dumps([str(L('lab/sim.yaml').log_folder),"
        " str(L(shipped.data_file('sim.yaml')).log_folder)]))"
    )], work))
    assert where == [str(lab / "logs"), str(work / "logs")]

    # the simavr harness needs the source checkout: a clear message, exit 2
    out = _run([str(smactl), "sim", "--config", "lab/sim.yaml", "--mcu", "simavr"], work,
               returncode=2)
    assert "source checkout" in out and "Traceback" not in out, out

    # nothing was written inside the installed package
    written = [p for p in pathlib.Path(site).rglob("*")
               if p.suffix in (".mcap", ".png") or p.name == "logs"]
    assert not written, written
