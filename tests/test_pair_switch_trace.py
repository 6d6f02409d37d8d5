"""benchmarks/pair_switch_trace.py: the crossing figures it reports (pure) and one real run."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import pair_switch_trace as st


def test_the_next_tendon_is_read_at_each_crossing() -> None:
    t = np.arange(0.0, 10.0, 0.02)
    ref = 20.0 * np.sin(2 * np.pi * 0.1 * t + 0.3)  # down through 0 at 4.52 s, up at 9.52 s
    volts = np.zeros((t.size, 2))
    volts[:, 0] = np.where(t > 9.3, 4.0, 1.0)  # A: 4 V from 9.3 s
    volts[:, 1] = 2.0
    temps = np.column_stack([30.0 + t, 60.0 - t])
    out = st.at_crossings(t, ref, volts, temps, before_s=0.5)
    assert [c["tendon"] for c in out] == ["B", "A"]
    t_down = (np.pi - 0.3) / (2 * np.pi * 0.1)
    t_up = (2 * np.pi - 0.3) / (2 * np.pi * 0.1)
    assert out[0]["t_s"] == pytest.approx(t_down, abs=1e-3)
    assert out[1]["t_s"] == pytest.approx(t_up, abs=1e-3)
    assert out[0]["wire_c"] == pytest.approx(60.0 - t_down, abs=1e-6)  # B's temperature
    assert out[1]["wire_c"] == pytest.approx(30.0 + t_up, abs=1e-6)  # A's
    assert out[0]["mean_volts_before"] == pytest.approx(2.0)
    # A was at 4 V for 0.22 of the 0.5 s before its crossing, at 1 V before that: ~2.3 V
    assert 2.1 < out[1]["mean_volts_before"] < 2.5


def test_a_reference_that_never_crosses_has_no_crossing() -> None:
    t = np.arange(0.0, 2.0, 0.02)
    out = st.at_crossings(t, 5.0 + t, np.ones((t.size, 2)), np.ones((t.size, 2)), 0.5)
    assert out == []


@pytest.mark.slow
def test_the_trace_runs_both_tuned_controllers(tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "t.json"
    assert st.main(["--freq", "0.1", "--json", str(out), "--plot", str(tmp_path / "t.png")]) == 0
    import json

    doc = json.loads(out.read_text())
    for kind in ("pair-iismc", "pair-pi"):
        assert doc[kind]["rms_error_deg"] > 0
        assert {c["tendon"] for c in doc[kind]["crossings"]} == {"A", "B"}
    assert (tmp_path / "t.png").stat().st_size > 10_000
    assert st.main(["--perturb", "nonsense=1"]) == 2
