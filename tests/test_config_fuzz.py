"""Config fuzz: mutants of config/sim.yaml never give a traceback or a hang (tests/config_fuzz.py).

Every mutant is either accepted and valid (the loaded config passes its own checks again, its
controller, reference, geometry and plant build) or rejected with a ConfigError whose message
starts with the file's name (`smactl run`/`sim` exit 2 with it). The in-process part checks
all mutants through `load_daemon_config`; the slow part runs a sample as real `smactl run` and
`smactl sim` processes, where a valid config may also exit 1 with a clear message (no tracker
or MCU answers: the mutants' base uses short connect timeouts and a port nobody serves).
Reproduce a failure with SMACTL_FUZZ_SEED=<seed> and the mutant's index in the message; hunt
longer with SMACTL_FUZZ_MUTANTS / SMACTL_FUZZ_PROCESSES.
"""

from __future__ import annotations

import math
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any

import pytest
import yaml

from smactl.controller.config.configfile import ConfigError, check_instance, to_mapping
from smactl.controller.config.controller_config import build_controller
from smactl.controller.config.daemon_config import (
    LoadedConfig,
    load_daemon_config,
    parse_daemon_config,
    require_writable_log_folder,
)
from smactl.sim.plant.params import load_plant_params
from tests.config_fuzz import mutants

REPO = pathlib.Path(__file__).resolve().parent.parent
SEED = int(os.environ.get("SMACTL_FUZZ_SEED", "20261216"))
N_MUTANTS = int(os.environ.get("SMACTL_FUZZ_MUTANTS", "240"))  # more for a longer hunt
N_PROCESSES = int(os.environ.get("SMACTL_FUZZ_PROCESSES", "20"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def base_config(folder: pathlib.Path, tracker_port: int) -> dict[str, Any]:
    """config/sim.yaml with absolute paths, its own log folder, MCU link and tracker port, and
    connect timeouts short enough that a valid mutant fails fast when nothing answers."""
    base = yaml.safe_load((REPO / "config" / "sim.yaml").read_text(encoding="utf-8"))
    base["controller"]["hrnn_model"] = str(REPO / "config" / "hrnn-default.json")
    base["sim"]["plant"] = str(REPO / "config" / "plant.yaml")
    base["log"]["folder"] = str(folder / "logs")
    base["mcu"]["port"] = str(folder / "mcu-link")
    base["mcu"]["connect_timeout_s"] = 0.3
    base["tracker"]["connect_timeout_s"] = 0.3
    base["tracker"]["port"] = tracker_port
    return base


@dataclass
class Outcome:
    name: str
    path: pathlib.Path
    accepted: bool  # by `smactl run`'s checks (files, model, log folder)
    parses: bool  # by `smactl sim`'s checks (the config and the plant file)
    message: str = ""


def assert_valid(loaded: LoadedConfig) -> None:
    """An accepted config passes its own checks again and every part of it can be built."""
    cfg, src = loaded.config, str(loaded.path)
    assert check_instance(cfg, src) == cfg
    assert parse_daemon_config(to_mapping(cfg), src) == cfg
    cfg.tracker.geometry.convention()
    loaded.reference()


def classify(name: str, path: pathlib.Path) -> Outcome:
    """Load like `smactl sim` and `smactl run` do; anything but ConfigError is a failure."""
    try:
        loaded = load_daemon_config(path, check_files=False)
        assert_valid(loaded)
        load_plant_params(loaded.plant_path)
    except ConfigError as exc:
        return Outcome(name, path, False, False, str(exc))
    try:
        loaded = load_daemon_config(path)
        build_controller(loaded.config.controller, loaded.folder, source=str(path))
        require_writable_log_folder(loaded)
    except ConfigError as exc:
        return Outcome(name, path, False, True, str(exc))
    return Outcome(name, path, True, True)


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory: pytest.TempPathFactory) -> list[Outcome]:
    folder = tmp_path_factory.mktemp("fuzz")
    base = base_config(folder, _free_port())
    out = []
    for i, (name, data) in enumerate(mutants(base, SEED, N_MUTANTS)):
        path = folder / f"mutant-{i:03d}.yaml"
        path.write_bytes(data)
        try:
            out.append(classify(name, path))
        except Exception as exc:  # the point: report it, with its mutant
            pytest.fail(f"seed {SEED} mutant {name}: {type(exc).__name__}: {exc}"[:2000])
    return out


@pytest.mark.slow  # > 5 s: out of the quick subset and scripts/test's second pass
def test_every_mutant_accepted_and_valid_or_rejected_naming_the_file(
    fuzzed: list[Outcome],
) -> None:
    accepted = sum(o.accepted for o in fuzzed)
    rejected = [o for o in fuzzed if not o.accepted]
    print(f"config fuzz seed {SEED}: {len(fuzzed)} mutants, {accepted} accepted, "
          f"{len(rejected)} rejected")
    for o in rejected:
        assert o.message.startswith(f"{o.path}: "), (o.name, o.message[:500])
    # The generator must exercise both sides (a fuzzer whose mutants all fail to parse tests
    # nothing about validation).
    assert len(fuzzed) >= 200 and accepted >= 10 and len(rejected) >= 100


def _sample(fuzzed: list[Outcome]) -> list[Outcome]:
    """N_PROCESSES mutants: about 40 % accepted ones, the rest rejected, spread over the list."""
    acc = [o for o in fuzzed if o.accepted]
    rej = [o for o in fuzzed if not o.accepted]
    n_acc = min(len(acc), N_PROCESSES * 2 // 5)
    pick = acc[:: max(1, len(acc) // n_acc)][:n_acc] if n_acc else []
    n_rej = N_PROCESSES - len(pick)
    pick += rej[:: max(1, len(rej) // n_rej)][:n_rej]
    return pick


def _no_traceback(stderr: str, what: str) -> None:
    assert "Traceback" not in stderr, f"{what}: traceback:\n{stderr[-3000:]}"


def run_daemon_process(o: Outcome) -> int:
    cmd = [sys.executable, "-m", "smactl", "run", "--config", str(o.path),
           "--duration", "0.5"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=REPO)
    except subprocess.TimeoutExpired:
        pytest.fail(f"seed {SEED} mutant {o.name}: smactl run hung (> 60 s)")
    what = f"seed {SEED} mutant {o.name}: smactl run exit {proc.returncode}"
    _no_traceback(proc.stderr, what)
    if not o.accepted:
        assert proc.returncode == 2, f"{what}\n{proc.stderr[-2000:]}"
        assert f"smactl run: config error: {o.path}: " in proc.stderr, what
        return 2
    assert proc.returncode in (0, 1), f"{what}\n{proc.stderr[-2000:]}"
    if proc.returncode == 1:  # nothing serves the tracker port: one clear line says so
        errors = [ln for ln in proc.stderr.splitlines() if " ERROR " in ln]
        assert errors and ("tracker" in errors[0] or "MCU" in errors[0]), f"{what}\n{proc.stderr}"
    return proc.returncode


def run_sim_process(o: Outcome, out_path: pathlib.Path) -> int:
    cmd = [sys.executable, "-m", "smactl", "sim", "--config", str(o.path)]
    with out_path.open("w") as out, subprocess.Popen(
        cmd, stdout=out, stderr=subprocess.PIPE, text=True, cwd=REPO
    ) as proc:
        try:
            deadline = time.monotonic() + 60
            while proc.poll() is None and "ready" not in out_path.read_text():
                if time.monotonic() > deadline:
                    pytest.fail(f"seed {SEED} mutant {o.name}: smactl sim hung before ready")
                time.sleep(0.05)
            if proc.poll() is None:  # serving: it must stop cleanly on SIGTERM
                proc.send_signal(signal.SIGTERM)
                proc.wait(timeout=20)
            stderr = proc.stderr.read() if proc.stderr else ""
        finally:
            if proc.poll() is None:
                proc.kill()
    what = f"seed {SEED} mutant {o.name}: smactl sim exit {proc.returncode}"
    _no_traceback(stderr, what)
    if not o.parses:
        assert proc.returncode == 2, f"{what}\n{stderr[-2000:]}"
        assert f"smactl sim: config error: {o.path}: " in stderr, what
    elif proc.returncode == 1:
        lines = [ln for ln in stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("smactl sim: "), f"{what}\n{stderr}"
    else:
        assert proc.returncode == 0, f"{what}\n{stderr[-2000:]}"
    return proc.returncode


@pytest.mark.slow
def test_sample_as_real_processes(fuzzed: list[Outcome], tmp_path: pathlib.Path) -> None:
    sample = _sample(fuzzed)
    assert len(sample) == N_PROCESSES
    codes: dict[str, list[int]] = {"run": [], "sim": []}
    for i, o in enumerate(sample):
        if i % 2 == 0:
            codes["run"].append(run_daemon_process(o))
        else:
            codes["sim"].append(run_sim_process(o, tmp_path / f"sim-{i}.out"))
    print(f"config fuzz seed {SEED}, processes: " + "; ".join(
        f"{cmd}: " + ", ".join(f"exit {c} x{v.count(c)}" for c in sorted(set(v)))
        for cmd, v in codes.items()))


@pytest.mark.slow  # > 5 s: out of the quick subset and scripts/test's second pass
def test_plant_file_mutants(tmp_path: pathlib.Path) -> None:
    """config/plant.yaml mutants: a ConfigError naming the file, or parameters with which the
    plant runs and stays finite (every key is bounded, so no accepted value can blow it up)."""
    from smactl.sim.plant.hem import Plant

    base = yaml.safe_load((REPO / "config" / "plant.yaml").read_text(encoding="utf-8"))
    accepted = 0
    # 240: the sleeve keys made the file larger, so fewer single mutations leave it valid
    for i, (name, data) in enumerate(mutants(base, SEED + 1, 240)):
        path = tmp_path / f"plant-{i:03d}.yaml"
        path.write_bytes(data)
        what = f"seed {SEED + 1} plant mutant {name}"
        try:
            params = load_plant_params(path)
        except ConfigError as exc:
            assert str(exc).startswith(f"{path}: "), (what, str(exc)[:300])
            continue
        accepted += 1
        plant = Plant(params)
        for volts in (params.supply_volts, 0.0):
            for _ in range(25):
                plant.step(volts, 0.02)
            assert all(map(math.isfinite, (plant.temp_c, plant.angle_deg))), what
    assert accepted >= 3


def _bounds(cls: type, prefix: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], float]]:
    """(key path, value) at each numeric key's lower and upper bound (exclusive ones nudged)."""
    import dataclasses
    import typing

    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            out += _bounds(hints[f.name], (*prefix, f.name))
            continue
        m = f.metadata
        upper = m.get("max", m.get("exclusive_max", 1.0))
        for key in ("min", "exclusive_min", "max", "exclusive_max"):
            if key not in m:
                continue
            v = m[key]
            if key == "exclusive_min":  # just inside: a millionth of the range above 0
                v = upper * 1e-6 if v == 0 else v + abs(v) * 1e-9
            elif key == "exclusive_max":
                v = v - abs(v) * 1e-9
            out.append(((*prefix, f.name), int(v) if hints[f.name] is int else float(v)))
    return out


def test_plant_runs_at_every_bound(tmp_path: pathlib.Path) -> None:
    """Each plant key at its lower and its upper bound (the others nominal): accepted, and the
    plant runs and stays finite at full and zero voltage."""
    from smactl.sim.plant.hem import Plant
    from smactl.sim.plant.params import PlantParams

    base = yaml.safe_load((REPO / "config" / "plant.yaml").read_text(encoding="utf-8"))
    cases = _bounds(PlantParams)
    assert len(cases) > 50
    for i, (key, value) in enumerate(cases):
        data = yaml.safe_load(yaml.safe_dump(base))
        target = data
        for k in key[:-1]:
            target = target[k]
        target[key[-1]] = value
        path = tmp_path / f"bound-{i:03d}.yaml"
        path.write_text(yaml.safe_dump(data), encoding="utf-8")
        params = load_plant_params(path)
        plant = Plant(params)
        for volts in (params.supply_volts, 0.0):
            for _ in range(25):
                plant.step(volts, 0.02)
            assert all(map(math.isfinite, (plant.temp_c, plant.angle_deg))), (key, value)
