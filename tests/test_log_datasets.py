"""HRNN datasets from logged excitation runs (log_datasets.py) and `smactl train LOG…`."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from smactl.controller import cli
from smactl.controller.core.openloop import TableProfile
from smactl.controller.core.thermal import ThermalModel
from smactl.controller.runlog.datasets import (
    ThermalModelMissingError,
    dataset_from_log,
    datasets_from_logs,
    eq13_temperature,
    read_run,
)
from smactl.controller.runlog.mcaplog import RunLogger, Topics
from smactl.controller.workflows.identify import run_and_log, run_sim

SHORT = TableProfile((0.0, 8.0, 20.0, 28.0, 36.0, 40.0, 55.0), (0.0, 2.4, 3.6, 2.4, 0.0, 0.0, 0.0))


def short_log(folder: pathlib.Path, drop_true_c: bool = False) -> pathlib.Path:
    _, path = run_sim(SHORT, log_folder=folder, name_prefix="short",
                      log_true_temp=not drop_true_c)
    assert path is not None
    return path


@pytest.mark.slow  # > 5 s: out of the quick subset and scripts/test's second pass
def test_true_temperature_is_used_when_logged(tmp_path: pathlib.Path) -> None:
    d = dataset_from_log(short_log(tmp_path))
    assert d.temperature_source == "true_c"
    assert d.dataset.temp_c.size == 2750 and d.dataset.temp_c.max() > 60.0


@pytest.mark.slow  # > 5 s: out of the quick subset and scripts/test's second pass
def test_eq13_temperature_when_not_logged_matches_the_plant(tmp_path: pathlib.Path) -> None:
    true = read_run(short_log(tmp_path / "a")).true_c
    d = dataset_from_log(short_log(tmp_path / "b", drop_true_c=True), ThermalModel())
    assert d.temperature_source == "eq13" and d.thermal_source == "given"
    # the plant's thermal model is eq 13 with the paper's h, γ (latent heat off): same curve,
    # but the plant heats with the MCU's duty (0.01 % steps), the log holds the volts asked for
    np.testing.assert_allclose(d.dataset.temp_c, true[1:], atol=0.05)


@pytest.mark.slow  # > 5 s: out of the quick subset and scripts/test's second pass
def test_training_refuses_to_guess_the_thermal_model(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A log without a temperature and without controller.thermal: no dataset, no model, an
    error that says how to give the model; with --thermal the values are printed."""
    log = short_log(tmp_path, drop_true_c=True)  # config/sim.yaml: no controller.thermal
    with pytest.raises(ThermalModelMissingError, match="--thermal h,gamma,t_inf"):
        dataset_from_log(log)
    with pytest.raises(ThermalModelMissingError):  # eq13 forced on a log with true_c too
        dataset_from_log(short_log(tmp_path / "t"), temperature="eq13")
    out = tmp_path / "m.json"
    assert cli.main(["train", str(log), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no controller.thermal" in err and not out.exists()
    assert cli.main(["train", str(log), "--thermal", "0.6,2.2,21", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "h = 0.6 1/s, γ = 2.2 K/(s V²), T∞ = 21 °C; from given" in err and out.is_file()
    assert cli.main(["train", str(log), "--thermal", "0.6,-1,21", "-o", str(out)]) == 2
    assert "gamma_k_per_s_v2" in capsys.readouterr().err
    d = dataset_from_log(log, ThermalModel(0.6, 2.2, 21.0))
    assert d.dataset.temp_c[0] == 21.0 and d.thermal == ThermalModel(0.6, 2.2, 21.0)


def test_eq13_by_hand() -> None:
    th = ThermalModel(h_per_s=0.5, gamma_k_per_s_v2=2.0, t_inf_c=20.0)
    temp = eq13_temperature(np.array([0.0, 1.0, 2.0]), np.array([2.0, 0.0, 0.0]), th)
    # Tss(2 V) = 20 + 2/0.5·4 = 36; after 1 s: 36 − 16 e^{−0.5}; then cooling for 1 s
    t1 = 36.0 - 16.0 * np.exp(-0.5)
    np.testing.assert_allclose(temp, [20.0, t1, 20.0 + (t1 - 20.0) * np.exp(-0.5)])


@pytest.mark.slow  # > 5 s: out of the quick subset and scripts/test's second pass
def test_one_log_is_split_at_a_cold_rest(tmp_path: pathlib.Path) -> None:
    train, test = datasets_from_logs([short_log(tmp_path)])
    assert train.temp_c.size + test.temp_c.size == 2750
    assert test.temp_c[0] < 21.0 and 0.2 < train.temp_c.size / 2750 < 0.8


def test_errors_name_the_file_and_the_channel(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ValueError, match="no logs given"):
        datasets_from_logs([])
    with pytest.raises(ValueError, match="no such file"):
        datasets_from_logs([tmp_path / "missing.mcap"])
    with RunLogger(tmp_path, "empty", fsync_period_s=None) as lg:  # events only
        lg.event("info", "start", "nothing else")
    empty = next(tmp_path.glob("empty-*.mcap"))
    with pytest.raises(ValueError, match=rf"{empty.name}: no /angle messages"):
        datasets_from_logs([empty])
    with RunLogger(tmp_path, "nullangle", fsync_period_s=None) as lg:
        for c in range(5):
            lg.log(Topics.ANGLE, {"t_s": c * 0.02, "cycle": c, "measured_deg": None,
                                  "reference_deg": 0.0, "valid": False})
            lg.log(Topics.CONTROL, {"t_s": c * 0.02, "cycle": c, "volts": 0.0, "duty": 0.0})
    nulls = next(tmp_path.glob("nullangle-*.mcap"))
    with pytest.raises(ValueError, match="measured_deg is missing or null in 5 of 5"):
        datasets_from_logs([nulls])


@pytest.mark.slow
def test_excite_train_and_test_logs_train_the_hrnn(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from smactl.controller.ident.excitation import excitation_profile

    # the excitations at half length (CI time): measured train 0.12°, test 0.72° RMS on this
    # machine, inside the bounds below that the full-length data were held to
    train_log = run_and_log(excitation_profile("train", 0.5), tmp_path, "excite-train",
                            show_progress=False, extra_metadata={"excitation": "train"})
    test_log = run_and_log(excitation_profile("test", 0.5), tmp_path, "excite-test", seed=1,
                           show_progress=False, extra_metadata={"excitation": "test"})
    train, test = datasets_from_logs([test_log, train_log])  # roles from the metadata
    assert train.temp_c.size == 6650 and test.temp_c.size == 7250
    model_path = tmp_path / "model.json"
    assert cli.main(["train", str(train_log), str(test_log), "-o", str(model_path)]) == 0
    out = capsys.readouterr().out
    assert "cost (19)" in out and model_path.is_file()
    rms = [float(x.rstrip("°")) for x in out.split("RMS error")[1].split()[1:4:2]]
    assert rms[0] < 1.0 and rms[1] < 1.5, out


def test_role_from_the_excitation_attachment(tmp_path: pathlib.Path) -> None:
    """The daemon path (`identify excite --config`) writes its own run metadata; the role
    comes from the excitation.yaml attachment it adds, so the test log need not be last."""
    from smactl.controller.runlog.datasets import EXCITATION_ATTACHMENT
    from smactl.controller.workflows.identify import excitation_yaml

    paths = []
    for which in ("test", "train"):
        with RunLogger(tmp_path / which, "daemon", fsync_period_s=None) as lg:
            lg.attach(EXCITATION_ATTACHMENT, excitation_yaml(which, SHORT))
            lg.metadata("run", {"controller": "openloop"})  # as the daemon writes it
            for c in range(50):
                lg.log(Topics.ANGLE, {"t_s": c * 0.02, "cycle": c, "measured_deg": float(c),
                                      "reference_deg": 0.0, "valid": True})
                lg.log(Topics.CONTROL, {"t_s": c * 0.02, "cycle": c, "volts": 3.0,
                                        "duty": 0.36})
        paths.append(next((tmp_path / which).glob("daemon-*.mcap")))
    th = ThermalModel(0.6, 2.2, 21.0)
    assert [dataset_from_log(p, th).role for p in paths] == ["test", "train"]
    train, test = datasets_from_logs(paths, th)  # the test log given first
    np.testing.assert_allclose(test.angle_deg, np.arange(50.0))
    assert test.temp_c[0] == 21.0 and train.temp_c.size == 50
