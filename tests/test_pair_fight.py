"""controller.workflows.pair_fight: the pair's bidirectional Table 2, tuned alike, and its CLI."""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np
import pytest

from smactl.controller.core import defaults
from smactl.controller.workflows import pair_fight as pf


def test_references_are_table2_scaled_to_plus_minus_20_deg() -> None:
    assert tuple(defaults.TABLE2) == pf.REFERENCES  # same kinds and frequencies, same order
    for kind, f in pf.REFERENCES:
        ref = pf.pair_reference(kind, f)
        t = np.linspace(0.0, 2.0 / f, 2001)
        a = np.array([ref.angle_deg(x) for x in t])
        assert a.min() == pytest.approx(-20.0, abs=0.05)
        assert a.max() == pytest.approx(20.0, abs=0.05)
        assert float(np.mean(a)) == pytest.approx(0.0, abs=0.1)  # about 0°
    s, r = pf.pair_reference("sine", 0.05), pf.pair_reference("ramp", 0.05)
    assert s.angle_deg(0.0) == pytest.approx(0.0) and s.angle_deg(5.0) == pytest.approx(20.0)
    assert s.angle_deg(15.0) == pytest.approx(-20.0)
    assert r.angle_deg(0.0) == pytest.approx(-20.0) and r.angle_deg(10.0) == pytest.approx(20.0)
    assert r.angle_deg(5.0) == pytest.approx(0.0)
    with pytest.raises(ValueError):
        pf.pair_reference("step", 0.05)


def test_tuning_plants_cover_table2_once_and_are_not_the_scoring_plant() -> None:
    refs = [r for p in pf.DEFAULT_TUNING_PLANTS for r in p.references]
    assert sorted(refs) == sorted(pf.REFERENCES)
    nominal = pf.nominal_params()
    for p in pf.DEFAULT_TUNING_PLANTS:
        q = p.params(nominal)
        assert q != nominal
        pairs = zip(q.tendons, nominal.tendons, strict=True)
        assert any(getattr(a, k) != getattr(b, k) for a, b in pairs
                   for k in ("h_per_s", "gamma_k_per_s_v2", "t_inf_c"))
    from smactl.controller.workflows.reproduce import noise_seeds

    assert not {p.tracker_seed for p in pf.DEFAULT_TUNING_PLANTS} & set(noise_seeds(20))


def test_both_pair_controllers_get_the_same_search_and_budget(monkeypatch) -> None:
    calls: dict[str, int] = {}

    def fake(self: pf.PairEvaluator, cfg: pf.PairControllerConfig) -> float:
        calls[cfg.kind] = calls.get(cfg.kind, 0) + 1
        g = (math.log10(cfg.smc.k_switch) - 1.5) ** 2 + (cfg.bias_temp_c - 45) ** 2 / 100 \
            if cfg.kind == "pair-iismc" else \
            (math.log10(cfg.pi.kp) - 2.0) ** 2 + (cfg.bias_volts - 2.0) ** 2
        return 1.0 + g

    monkeypatch.setattr(pf.PairEvaluator, "__call__", fake)
    res = {k: pf.tune_pair(k, 24, seed=3) for k in pf.KINDS}
    assert calls == {"pair-iismc": 24, "pair-pi": 24}
    assert {r.evaluations for r in res.values()} == {24}
    runs = {r.provenance["plant_runs_per_candidate"] for r in res.values()}
    assert runs == {6}
    assert set(res["pair-iismc"].gains) == {p.path for p in pf.PAIR_TUNABLE["pair-iismc"]}
    assert set(res["pair-pi"].gains) == {"pi.kp", "pi.ki", "bias_volts"}
    for r in res.values():
        assert "compass search" in r.provenance["search"]
        assert r.score == pytest.approx(min(e.score for e in r.history))  # the best seen
        assert r.to_dict()["controller"]["kind"] == r.kind


def test_a_held_out_plant_perturbs_both_tendons() -> None:
    nominal = pf.nominal_params()
    assert pf.perturbed_params("") is nominal
    q = pf.perturbed_params("h=0.98,t_inf=-1")
    for a, b in zip(q.tendons, nominal.tendons, strict=True):
        assert a.h_per_s == pytest.approx(0.98 * b.h_per_s)
        assert a.t_inf_c == pytest.approx(b.t_inf_c - 1.0)
        assert a.gamma_k_per_s_v2 == b.gamma_k_per_s_v2
    with pytest.raises(ValueError):
        pf.perturbed_params("h=-1")


def _rows(num: list[float], den: list[float]) -> list[pf.PairRun]:
    out = []
    for s, (a, b) in enumerate(zip(num, den, strict=True)):
        out += [pf.PairRun("sine", 0.05, "i", s, a, 10.0 + s),
                pf.PairRun("sine", 0.05, "p", s, b, 5.0)]
    return out


def test_statistics_intervals_ratios_and_target() -> None:
    st = pf.statistics(_rows([1.0, 2.0, 3.0], [10.0, 10.0, 10.0]), "i", "p")
    e = st["controllers"]["i"]["mean"]["rms_error_deg"]
    assert e["mean"] == pytest.approx(2.0)
    # t(0.975, 2) = 4.303, s = 1: half width 4.303 / sqrt(3)
    assert e["half_width"] == pytest.approx(4.3027 / math.sqrt(3), rel=1e-3)
    assert st["controllers"]["i"]["mean"]["mean_v2"]["per_seed"] == [10.0, 11.0, 12.0]
    m = st["ratio"]["mean"]
    assert m["ratio"]["per_seed"] == pytest.approx([0.1, 0.2, 0.3])
    assert m["verdict"] == "win" and m["target_verdict"] == "met"
    # ratios about 0.8 ± a lot: the target is neither met nor missed
    st2 = pf.statistics(_rows([6.0, 8.0, 10.0], [10.0, 10.0, 10.0]), "i", "p")
    assert st2["ratio"]["mean"]["target_verdict"] == "not shown either way"
    assert st2["ratio"]["mean"]["verdict"] == "no difference shown"
    st3 = pf.statistics(_rows([9.0, 9.1, 9.2], [10.0, 10.0, 10.0]), "i", "p")
    assert st3["ratio"]["mean"]["verdict"] == "win"
    assert st3["ratio"]["mean"]["target_verdict"] == "missed"
    with pytest.raises(ValueError, match="missing"):
        pf.statistics(_rows([1.0, 2.0], [3.0, 4.0])[:-1], "i", "p")


def _gains_file(path: pathlib.Path) -> pathlib.Path:
    path.write_text(
        "controller:\n  kind: pair-pi\n  pi: {kp: 150.0, ki: 60.0}\n  bias_volts: 2.0\n"
        "tuning: {score: 1.0, tuning_plants: [{tracker_seed: 1001}]}\n---\n"
        "controller:\n  kind: pair-iismc\n  smc: {k_switch: 40.0}\n  bias_temp_c: 49.0\n")
    return path


def test_a_tiny_scoring_run(tmp_path) -> None:
    tuned = pf.load_tuned([_gains_file(tmp_path / "g.yaml")])
    assert tuned["pair-pi"][0].pi.kp == 150.0 and tuned["pair-iismc"][0].smc.k_switch == 40.0
    summary = pf.fight(tuned, [0, 1], refs=[("sine", 0.1)])
    assert len(summary["runs"]) == 4
    st = summary["statistics"]
    assert st["seeds"] == [0, 1] and set(st["controllers"]) == {pf.IISMC_LABEL, pf.PI_LABEL}
    for c in st["controllers"].values():
        (ref,) = c["references"]
        e, v = ref["rms_error_deg"], ref["mean_v2"]
        assert len(e["per_seed"]) == 2 and e["low"] <= e["mean"] <= e["high"]
        assert all(x > 0 for x in e["per_seed"]) and all(x > 0 for x in v["per_seed"])
        assert v["mean"] <= 2 * 4.0 ** 2  # two tendons at 4 V at most
    r = st["ratio"]["references"][0]
    i = st["controllers"][pf.IISMC_LABEL]["references"][0]["rms_error_deg"]["per_seed"]
    p = st["controllers"][pf.PI_LABEL]["references"][0]["rms_error_deg"]["per_seed"]
    assert r["ratio"]["per_seed"] == pytest.approx([a / b for a, b in zip(i, p, strict=True)])
    assert r["verdict"] in ("win", "loss", "no difference shown")
    assert summary["tuned"][pf.PI_LABEL]["gains"]["bias_volts"] == 2.0
    json.dumps(summary)  # JSON-ready
    with pytest.raises(ValueError, match="tracker seed"):
        pf.fight(tuned, [1001], refs=[("sine", 0.1)])


def test_cli_error_paths(tmp_path, capsys) -> None:
    from smactl.controller.cli.main import main

    good = _gains_file(tmp_path / "g.yaml")
    assert main(["reproduce", "--pair", "--tuned", str(good), "--plant", "x.yaml"]) == 2
    assert "--plant" in capsys.readouterr().err
    assert main(["reproduce", "--pair", "--tuned", str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml" in capsys.readouterr().err
    only_pi = tmp_path / "pi.yaml"
    only_pi.write_text("controller: {kind: pair-pi, pi: {kp: 1.0}}\n")
    assert main(["reproduce", "--pair", "--tuned", str(only_pi)]) == 2
    assert "pair-iismc" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller: {kind: pair-pi, pi: {kp: -1.0}}\n")
    assert main(["reproduce", "--pair", "--tuned", str(bad)]) == 2
    assert "controller.pi.kp" in capsys.readouterr().err
    single = tmp_path / "single.yaml"
    single.write_text("controller: {kind: pi}\n")
    assert main(["reproduce", "--pair", "--tuned", str(single)]) == 2
    assert "controller.kind" in capsys.readouterr().err
    assert main(["reproduce", "--with-default"]) == 2
    assert main(["reproduce", "--pair", "--tuned", str(good), "--perturb", "h=abc"]) == 2
    assert "h=abc" in capsys.readouterr().err
    out = str(tmp_path / "o.yaml")
    assert main(["tune", "--controller", "pair-pi", "--twin", "t.yaml", "-o", out]) == 2
    assert "--twin" in capsys.readouterr().err
    assert main(["tune", "--controller", "pi", "-o", out]) == 2
    assert "--twin" in capsys.readouterr().err
    assert not pathlib.Path(out).exists()
