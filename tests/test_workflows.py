"""The workflows library (controller/workflows): its one scorer, its one cache, the IISMC
variants, and the house rules the move out of the CLI set up (nothing below the CLI imports it;
a workflow never prints, exits or parses a command line; the benchmarks run from a checkout)."""

from __future__ import annotations

import ast
import os
import pathlib
import pickle
import subprocess
import sys

import numpy as np
import pytest

from smactl.controller.runtime.lockstep import RunResult

REPO = pathlib.Path(__file__).resolve().parent.parent


def _run(reference: np.ndarray, true: np.ndarray, volts: np.ndarray, dt_s: float) -> RunResult:
    n = reference.size
    nan = np.full(n, np.nan)
    return RunResult("test", dt_s * np.arange(n), reference, true.copy(), true, nan, volts, {})


def test_second_period_scores_only_the_second_period() -> None:
    from smactl.controller.workflows.scoring import second_period

    f, dt = 0.5, 0.02  # 2 s periods, 100 cycles each
    n = 200
    ref = np.full(n, 10.0)
    true = ref.copy()
    true[:100] += 3.0  # the first period: 3° over (the cold start), not scored
    true[100:] -= np.where(np.arange(100) % 2 == 0, 1.0, -1.0)  # ±1° in the second
    volts = np.zeros(n)
    volts[100:] = np.where(np.arange(100) % 2 == 0, 2.0, 1.0)  # alternating: ΔV of 1 V
    s = second_period(_run(ref, true, volts, dt), f)
    assert s.rms_error_deg == pytest.approx(1.0)
    assert s.overshoot_deg == pytest.approx(3.0)
    assert s.rms_volts == pytest.approx(np.sqrt((4.0 + 1.0) / 2))
    assert s.rms_dvolts == pytest.approx(1.0)
    under = second_period(_run(ref, ref - 2.0, volts, dt), f)
    assert under.overshoot_deg == 0.0 and under.rms_error_deg == pytest.approx(2.0)


def test_reproduce_rows_use_the_one_scorer() -> None:
    from smactl.controller.workflows.reproduce import score
    from smactl.controller.workflows.scoring import second_period

    n = 200
    rng = np.random.default_rng(3)
    r = _run(np.full(n, 10.0), 10.0 + rng.normal(0, 0.5, n), rng.uniform(0, 4, n), 0.02)
    row, s = score(r, "sine", 0.5, "x"), second_period(r, 0.5)
    assert (row.rms_error_deg, row.rms_volts) == (s.rms_error_deg, s.rms_volts)
    assert row.controller == "x"


def test_the_model_cache_loads_a_file_once(tmp_path: pathlib.Path) -> None:
    from smactl.controller.config.controller_config import DEFAULT_MODEL
    from smactl.controller.workflows import models

    path = tmp_path / "m.json"
    path.write_bytes(DEFAULT_MODEL.read_bytes())
    models.clear()
    a = models.load_model(path)
    path.unlink()  # a second load would fail: the cache answers
    assert models.load_model(str(path)) is a
    models.clear()
    with pytest.raises(Exception, match=r"m\.json"):
        models.load_model(path)


def test_recommended_is_the_all_variant_and_bad_options_are_value_errors() -> None:
    from smactl.controller.workflows import iismc_variants as iv

    rec = iv.recommended()
    assert rec.iismc.estimate_thermal
    assert rec.smc.tr_dot_tau_s == iv.ADDITIONS["4"]["smc.tr_dot_tau_s"]
    assert iv.options_for("paper", {"ref_ki_per_s": 3.0}) == {}  # an addition left off stays off
    assert iv.options_for("+1", {"ref_ki_per_s": 3.0})["ref_ki_per_s"] == 3.0
    assert iv.parse_set("estimate_thermal=true,smc.phi=2") == {"estimate_thermal": True,
                                                                "smc.phi": 2.0}
    with pytest.raises(ValueError, match="unknown option 'nope'"):
        iv.parse_set("nope=1")


def test_commissioning_twin_score_pickles_with_paths_only(tmp_path: pathlib.Path) -> None:
    from smactl.controller.config.controller_config import DEFAULT_MODEL
    from smactl.controller.core.thermal import ThermalModel
    from smactl.controller.workflows.commission import TwinScore
    from smactl.controller.workflows.simrun import SIM_CONFIG

    s = TwinScore(SIM_CONFIG, ThermalModel(0.5, 2.0, 21.0), str(DEFAULT_MODEL))
    assert pickle.loads(pickle.dumps(s)) == s
    tw = s.twin()
    assert tw.config.thermal.h_per_s == 0.5 and tw.config.tracker.seed == 1
    quiet = TwinScore(SIM_CONFIG, ThermalModel(), str(DEFAULT_MODEL), tracker_noise=False).twin()
    assert quiet.config.tracker.position_noise_m == 0.0


# --- house rules -------------------------------------------------------------------------------


def _imports(path: pathlib.Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.append(node.module)
    return out


def _py(*folders: str) -> list[pathlib.Path]:
    return [p for f in folders for p in sorted((REPO / f).rglob("*.py"))]


def test_nothing_below_the_cli_imports_it() -> None:
    below = [p for p in _py("controller", "drivers", "sim", "benchmarks")
             if "controller/cli" not in p.as_posix()]
    bad = [f"{p.relative_to(REPO)} imports {m}" for p in below for m in _imports(p)
           if m == "smactl.controller.cli" or m.startswith("smactl.controller.cli.")]
    assert not bad, bad


def test_workflows_never_print_exit_or_parse_a_command_line() -> None:
    bad = []
    for p in _py("controller/workflows"):
        tree = ast.parse(p.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                fn = node.func
                name = fn.id if isinstance(fn, ast.Name) else (
                    f"{getattr(fn.value, 'id', '?')}.{fn.attr}" if isinstance(fn, ast.Attribute)
                    else "")
                if name in ("print", "sys.exit", "exit", "SystemExit"):
                    bad.append(f"{p.name}:{node.lineno} {name}")
            if isinstance(node, ast.Raise) and "SystemExit" in ast.dump(node):
                bad.append(f"{p.name}:{node.lineno} raise SystemExit")
        bad += [f"{p.name} imports {m}" for m in _imports(p)
                if m == "argparse" or m.startswith("smactl.controller.cli")]
    assert not bad, bad


@pytest.mark.parametrize("script", ["lag_study", "iismc_study", "bench_core", "bench_link",
                                    "estimate_freeze", "pair_switch_trace"])
def test_a_benchmark_runs_from_a_checkout(script: str, tmp_path: pathlib.Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([sys.executable, str(REPO / "benchmarks" / f"{script}.py"), "--help"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"benchmarks/{script}.py" in r.stdout


def test_studies_are_no_longer_commands(capsys: pytest.CaptureFixture[str]) -> None:
    from smactl.controller import cli

    for gone in (["lag-study", "--help"], ["iismc-study", "--help"], ["bench", "core"]):
        with pytest.raises(SystemExit) as exc:
            cli.main(gone)
        assert exc.value.code == 2
        assert "invalid choice" in capsys.readouterr().err
