"""`smactl identify` in simulation: runs logged to MCAP, h and γ identified from the log alone."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from smactl.controller import cli
from smactl.controller.core.openloop import StepProfile
from smactl.controller.runlog.datasets import read_run
from smactl.controller.workflows import identify as identify_cli
from smactl.sim.plant.hem import load_plant_params


@pytest.fixture(scope="module")
def plant():  # type: ignore[no-untyped-def]
    return load_plant_params()


@pytest.fixture(scope="module")
def branch(plant):  # type: ignore[no-untyped-def]
    return identify_cli.sim_heating_curve(plant)


@pytest.fixture(scope="module")
def step_logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, pathlib.Path]:
    d = tmp_path_factory.mktemp("steps")
    a = identify_cli.run_and_log(StepProfile(3.4, 20.0, 20.0), d, "step", show_progress=False)
    b = identify_cli.run_and_log(StepProfile(3.6, 20.0, 20.0), d, "step", seed=1,
                                 show_progress=False)
    return a, b


def rel(est: float, true: float) -> float:
    return abs(est - true) / true


def test_step_log_has_the_loop_channels(step_logs: tuple[pathlib.Path, pathlib.Path]) -> None:
    run = read_run(step_logs[0])
    # cycle 0 arms the supervisor (0 V), then the profile's 2000 steps, then it has finished
    assert run.n == 2001 and run.controller == "openloop"
    assert run.volts[0] == 0.0
    assert np.all(run.volts[1:1001] == 3.4) and np.all(run.volts[1001:] == 0.0)
    assert set(run.safety) == {"armed"} and np.all(run.duty[1:1001] == (3.4 / 5.0) ** 2)
    assert np.all(np.isfinite(run.true_c)) and run.true_c.max() > 60.0
    assert run.config() is not None and run.config()["openloop"]["kind"] == "step"


def test_step_with_heating_branch_h_within_5_and_gamma_within_10_percent(
    step_logs: tuple[pathlib.Path, pathlib.Path], branch, plant  # type: ignore[no-untyped-def]
) -> None:
    res = identify_cli.analyse_step(step_logs[0], branch, plant.t_inf_c)
    assert res.h_method == "heating-branch"
    assert rel(res.h_per_s, plant.h_per_s) < 0.05
    assert res.gamma_k_per_s_v2 is not None
    assert rel(res.gamma_k_per_s_v2, plant.gamma_k_per_s_v2) < 0.10
    # without the lab's curve only the paper's (biased) eq 25 is left, and it is far off
    res25 = identify_cli.analyse_step(step_logs[0], None)
    assert res25.h_method == "eq25-angle-decay" and res25.gamma_k_per_s_v2 is None
    assert rel(res25.h_per_s, plant.h_per_s) > 0.5


def test_step_pair_h_within_5_percent(
    step_logs: tuple[pathlib.Path, pathlib.Path], plant  # type: ignore[no-untyped-def]
) -> None:
    pair = identify_cli.analyse_step_pair(*step_logs)
    assert rel(pair.h_per_s, plant.h_per_s) < 0.05


@pytest.mark.slow  # > 5 s: out of the quick subset and scripts/test's second pass
def test_ramp_gamma_within_10_percent(
    tmp_path: pathlib.Path, step_logs, branch, plant  # type: ignore[no-untyped-def]
) -> None:
    h = identify_cli.analyse_step(step_logs[0], branch, plant.t_inf_c).h_per_s
    path = identify_cli.run_and_log(identify_cli.ramp_profile(0.0245, 20.0, 2.0), tmp_path, "ramp",
                                    show_progress=False)
    run = read_run(path)
    assert run.measured_deg[-1] > 20.0 and run.n < 140 / 0.02  # cut after the hold
    temp_ss = float(branch.temp_at_angle(20.0))
    res = identify_cli.analyse_ramp(path, target_angle_deg=20.0, temp_ss_c=temp_ss, h_per_s=h,
                                    t_inf_c=plant.t_inf_c)
    assert rel(res.gamma_k_per_s_v2, plant.gamma_k_per_s_v2) < 0.10
    assert res.ramp_rate_v_per_s == pytest.approx(0.0245, rel=1e-3)


def test_heating_curve_csv_round_trip_and_errors(tmp_path: pathlib.Path, branch) -> None:  # type: ignore[no-untyped-def]
    csv = tmp_path / "curve.csv"
    rows = "\n".join(f"{t},{a}" for t, a in zip(branch.temp_c, branch.angle_deg, strict=True))
    csv.write_text("temp_c,angle_deg\n" + rows + "\n")
    loaded = identify_cli.load_heating_curve(csv)
    assert loaded.temp_at_angle(20.0) == pytest.approx(branch.temp_at_angle(20.0))
    bad = tmp_path / "bad.csv"
    bad.write_text("t,a\n1,2\n")
    with pytest.raises(ValueError, match="temp_c,angle_deg"):
        identify_cli.load_heating_curve(bad)
    bad.write_text("temp_c,angle_deg\n30,1\n40,x\n")
    with pytest.raises(ValueError, match=":3: expected two numbers"):
        identify_cli.load_heating_curve(bad)


def test_cli_step_from_log_and_hardware_refusal(
    step_logs, tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]  # type: ignore[no-untyped-def]
) -> None:
    out_json = tmp_path / "r.json"
    code = cli.main(["identify", "step", "--from-log", str(step_logs[0]),
                     "--from-log-b", str(step_logs[1]), "--json", str(out_json)])
    assert code == 0
    text = capsys.readouterr().out
    assert "eq25-angle-decay" in text and "step pair" in text  # no curve given: eq 25 + pair
    data = json.loads(out_json.read_text())
    assert abs(data["h_pair_per_s"] - 0.637) / 0.637 < 0.05
    assert cli.main(["identify", "step", "--config", "x.yaml"]) == 2  # through the daemon:
    assert "config error" in capsys.readouterr().err  # a missing config is a config error
