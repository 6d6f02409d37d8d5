"""``smactl reproduce --seeds N``: every (reference, controller) over N tracker-noise seeds,
reproducible and independent, each figure as mean ± interval, ratios with their verdict
(short runs: one reference)."""

from __future__ import annotations

import io
import json

import pytest

from smactl.controller.workflows import reproduce as rp


@pytest.fixture
def one_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    from smactl.controller.cli import reproduce as cli

    monkeypatch.setattr(rp, "REFERENCES", (("sine", 0.1),))
    monkeypatch.setattr(cli, "REFERENCES", (("sine", 0.1),))


def _stats(rows: list[rp.RunRow]) -> dict:
    return rp.statistics(rows)


def test_noise_seeds_start_at_the_configs_seed() -> None:
    assert rp.noise_seeds(3) == [0, 1, 2]  # config/sim.yaml: sim.seed 0
    assert rp.noise_seeds(2, first=7) == [7, 8]
    with pytest.raises(ValueError):
        rp.noise_seeds(0)


def test_statistics_of_known_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rp, "REFERENCES", (("sine", 0.1), ("ramp", 0.1)))
    err = {("sine", "iismc-tuned"): [0.5, 0.6, 0.7], ("sine", "pi-tuned"): [1.0, 1.0, 1.0],
           ("ramp", "iismc-tuned"): [1.2, 0.9, 1.0], ("ramp", "pi-tuned"): [1.0, 1.0, 1.0]}
    rows = [rp.RunRow(k, 0.1, c, e[s], 2.0, s) for (k, c), e in err.items() for s in range(3)]
    stat = _stats(rows)
    assert stat["seeds"] == [0, 1, 2]
    sine = stat["controllers"]["iismc-tuned"]["references"][0]["rms_error_deg"]
    assert sine["per_seed"] == [0.5, 0.6, 0.7] and sine["mean"] == pytest.approx(0.6)
    assert sine["half_width"] == pytest.approx(4.302652729911275 * 0.1 / 3**0.5)
    (ratio,) = stat["ratios"]  # only the tuned pair ran
    assert ratio["pair"] == "iismc-tuned/pi-tuned"
    assert [r["verdict"] for r in ratio["references"]] == ["win", "no difference shown"]
    # the mean: per seed, the ratio of the means over references (0.85, 0.75, 0.85)
    assert ratio["mean"]["ratio"]["per_seed"] == pytest.approx([0.85, 0.75, 0.85])
    json.dumps(stat, allow_nan=False)


@pytest.mark.slow
def test_seeds_are_reproducible_independent_and_paired(one_reference: None) -> None:
    from smactl.controller.cli.reproduce import format_stats, print_reproduction
    from smactl.controller.workflows.tune import process_map

    r = rp.reproduce(plots=False, progress=False, seeds=2)
    assert r.seeds == [0, 1] and len(r.rows) == 4
    by = {(x.controller, x.seed): x.rms_error_deg for x in r.rows}
    # independent: another seed, another noise realisation, another score
    assert by[("iismc", 0)] != by[("iismc", 1)] and by[("pi", 0)] != by[("pi", 1)]
    # the first seed is the single-seed run (config/sim.yaml's seed)
    single = rp.reproduce(plots=False, progress=False)
    assert single.seeds == [0] and {x.controller: x.rms_error_deg for x in single.rows} == {
        "iismc": by[("iismc", 0)], "pi": by[("pi", 0)]}
    # reproducible, also on a process pool
    map_fn, pool = process_map(2)
    try:
        again = rp.reproduce(plots=False, progress=False, seeds=[1], map_fn=map_fn)
    finally:
        pool.shutdown()
    assert {x.controller: x.rms_error_deg for x in again.rows} == {
        "iismc": by[("iismc", 1)], "pi": by[("pi", 1)]}
    # the JSON carries the per-seed values; the table the interval and the verdict
    json.dumps(r.summary, allow_nan=False)
    assert {(x["controller"], x["seed"]) for x in r.summary["runs"]} == set(by)
    (ratio,) = r.stats["ratios"]
    assert ratio["references"][0]["ratio"]["per_seed"] == pytest.approx(
        [by[("iismc", s)] / by[("pi", s)] for s in (0, 1)])
    assert ratio["references"][0]["verdict"] == "win"  # paper gains: 0.28 × the PI's error
    text = format_stats(r.stats)
    assert "2 tracker-noise seeds (0, 1)" in text and "iismc/pi" in text and "| win" in text
    out = io.StringIO()
    print_reproduction(single, out)
    assert "paper: IISMC err" in out.getvalue()  # one seed: the single-run table


def test_cli_defaults_to_five_seeds_with_tuned_and_one_without(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from smactl.controller.cli import reproduce as cli
    from smactl.controller.cli.main import main

    seen: list[tuple[int, bool]] = []

    class Stop(Exception):
        pass

    def fake(*_a: object, seeds: int = 1, map_fn: object = None, **_k: object) -> None:
        seen.append((seeds, map_fn is not None))
        raise Stop

    monkeypatch.setattr(cli, "reproduce", fake)
    for argv, want in ((["reproduce", "--tuned"], (5, False)), (["reproduce"], (1, False)),
                       (["reproduce", "--tuned", "--seeds", "3"], (3, False)),
                       (["reproduce", "--seeds", "2", "--workers", "2"], (2, True))):
        with pytest.raises(Stop):
            main(argv)
        assert seen.pop() == want, argv
