"""``smactl reproduce --plant SPEC --model HRNN.json --tuned A.yaml [B.yaml]``: any gains on any
plant, rows ``<kind>-tuned`` (short runs: one reference, the example user plant)."""

from __future__ import annotations

import json
import pathlib

import pytest

from smactl.controller.cli import reproduce as cli_reproduce
from smactl.controller.cli.main import main as smactl_main
from smactl.controller.config.controller_config import DEFAULT_MODEL, ControllerConfig
from smactl.controller.workflows import reproduce as rp

USER_PLANT = "smactl.sim.plant.example_user_plant:make_plant"
PI = "controller: {kind: pi, pi: {kp: 60.0, ki: 30.0}}\ntuning: {budget: 1}\n"
IISMC = "controller: {kind: iismc, smc: {k_switch: 60.0, phi: 10.0}}\n"


@pytest.fixture
def one_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rp, "REFERENCES", (("sine", 0.1),))
    monkeypatch.setattr(cli_reproduce, "REFERENCES", (("sine", 0.1),))


@pytest.fixture
def gains(tmp_path: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    a, b = tmp_path / "pi.yaml", tmp_path / "iismc.yaml"
    a.write_text(PI)
    b.write_text(IISMC)
    return a, b


def _forbid_the_hem_plant(monkeypatch: pytest.MonkeyPatch) -> None:
    import smactl.sim.plant.hem as hem

    def forbidden(*_a: object, **_k: object) -> None:
        raise AssertionError("the HEM plant was built")

    monkeypatch.setattr(hem.Plant, "__init__", forbidden)


def test_one_kind_of_gains_on_a_user_plant(one_reference: None, gains: tuple[pathlib.Path, ...],
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    _forbid_the_hem_plant(monkeypatch)
    tuned = rp.load_tuned([gains[0]], ControllerConfig(), require=())
    r = rp.reproduce(DEFAULT_MODEL, plots=False, progress=False, tuned=tuned, seeds=2,
                     plant_spec=USER_PLANT)
    assert {x.controller for x in r.rows} == {"pi-tuned"} and r.seeds == [0, 1]
    assert r.inverse is None and r.bound is None and r.summary["plant"] == USER_PLANT
    assert r.stats["ratios"] == []  # one kind: nothing to compare with
    assert all(0.0 < x.rms_error_deg < 10.0 for x in r.rows)
    json.dumps(r.summary, allow_nan=False)


@pytest.mark.slow
def test_plots_of_the_tuned_rows_on_a_user_plant(monkeypatch: pytest.MonkeyPatch,
                                                  gains: tuple[pathlib.Path, ...],
                                                  tmp_path: pathlib.Path) -> None:
    monkeypatch.setattr(rp, "REFERENCES", (("sine", 0.05), ("ramp", 0.1)))
    tuned = rp.load_tuned(list(gains), ControllerConfig(), require=())
    r = rp.reproduce(DEFAULT_MODEL, progress=False, tuned=tuned,
                     plant_spec=USER_PLANT, out_dir=tmp_path)
    assert sorted(p.name for p in r.plots) == ["fig10-iismc-sine-0.05.png", "fig13-sine.png",
                                               "fig14-ramp.png"]  # no Figure 9: no plant data


@pytest.mark.slow  # > 5 s: out of the quick subset and scripts/test's second pass
def test_a_plant_yaml_is_the_hem_plant_and_perturbs(one_reference: None,
                                                    gains: tuple[pathlib.Path, ...]) -> None:
    tuned = rp.load_tuned([gains[0]], ControllerConfig(), require=())
    plain = rp.reproduce(plots=False, progress=False, tuned=tuned)
    yaml_ = rp.reproduce(plots=False, progress=False, tuned=tuned, plant_spec="config/plant.yaml")
    pert = rp.reproduce(plots=False, progress=False, tuned=tuned, plant_spec="config/plant.yaml",
                        perturbation="h=0.75")
    (same,) = yaml_.rows
    assert same == next(x for x in plain.rows if x.controller == "pi-tuned")
    assert pert.rows[0].rms_error_deg != same.rms_error_deg


def test_bad_plant_requests_are_value_errors(gains: tuple[pathlib.Path, ...]) -> None:
    tuned = rp.load_tuned([gains[0]], ControllerConfig(), require=())
    with pytest.raises(ValueError, match="--tuned"):
        rp.reproduce(plots=False, progress=False, plant_spec=USER_PLANT)
    with pytest.raises(ValueError, match="--perturb"):
        rp.reproduce(plots=False, progress=False, tuned=tuned, plant_spec=USER_PLANT,
                     perturbation="h=0.75")
    with pytest.raises(ValueError, match="cannot load"):
        rp.reproduce(plots=False, progress=False, tuned=tuned, plant_spec="no.such:f")


def test_cli_scores_both_files_on_the_user_plant(
        one_reference: None, gains: tuple[pathlib.Path, ...], tmp_path: pathlib.Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.json"
    assert smactl_main(["reproduce", "--plant", USER_PLANT, "--model", str(DEFAULT_MODEL),
                     "--tuned", str(gains[0]), str(gains[1]), "--seeds", "1", "--no-plots",
                     "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "iismc-tuned/pi-tuned" in text and "1 tracker-noise seed (0)" in text
    summary = json.loads(out.read_text())
    assert {x["controller"] for x in summary["runs"]} == {"pi-tuned", "iismc-tuned"}
    assert summary["plant"] == USER_PLANT and summary["inverse_error"] is None
    (ratio,) = summary["statistics"]["ratios"]
    assert ratio["references"][0]["verdict"] == "no difference shown"  # one seed: no interval


def test_cli_refuses_a_plant_without_gains(capsys: pytest.CaptureFixture[str],
                                           gains: tuple[pathlib.Path, ...]) -> None:
    assert smactl_main(["reproduce", "--plant", USER_PLANT]) == 2
    assert "--tuned A.yaml" in capsys.readouterr().err
    assert smactl_main(["reproduce", "--plant", "nomodule", "--tuned", str(gains[0])]) == 2
    assert "module:factory" in capsys.readouterr().err
    assert smactl_main(["reproduce", "--tuned", str(gains[0])]) == 2  # no --plant: both kinds
    assert "no tuned gains for iismc" in capsys.readouterr().err
