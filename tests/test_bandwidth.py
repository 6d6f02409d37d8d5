"""``smactl bandwidth`` and controller.workflows.bandwidth on a coarse grid (issue 16's target)."""

from __future__ import annotations

import json


def test_bandwidth_workflow_on_a_coarse_grid() -> None:
    from smactl.controller.workflows import bandwidth as wb

    opts = wb.BandwidthOptions(freqs_hz=(0.05, 0.4), settle_s=4.0, stop_after_fail=False)
    res = wb.bandwidth(opts)
    assert [r.freq_hz for r in res.single] == [0.05, 0.4] == [r.freq_hz for r in res.pair]
    for runs in (res.single, res.pair):
        assert runs[1].rms_error_deg > runs[0].rms_error_deg  # 0.4 Hz is far out of reach
        assert runs[1].rms_error_deg > opts.limit_deg
        assert all(r.mean_v2 > 0 for r in runs)
    d = res.to_dict()
    assert {"single_hz", "pair_hz"} <= set(d) and d["single_centre_deg"] == 35.0
    assert d["single_hz"] in (0.0, 0.05) and d["pair_hz"] in (0.0, 0.05)



def test_bandwidth_command(tmp_path) -> None:
    from smactl.controller.cli.main import main

    out, png = tmp_path / "bw.json", tmp_path / "bw.png"
    rc = main(["bandwidth", "--freqs", "0.5", "--only", "pair", "--single-centre", "25",
               "--json", str(out),
               "--plot", str(png)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["pair_hz"] == 0.0 and data["single_hz"] == 0.0 and len(data["pair"]) == 1
    assert data["single_centre_deg"] == 25.0 and data["single"] == []
    assert png.stat().st_size > 1000
    assert main(["bandwidth", "--freqs", "0,1"]) == 2


def test_tuned_runs_each_plants_tuned_gains() -> None:
    from smactl.controller.config import shipped
    from smactl.controller.config.controller_config import ControllerConfig
    from smactl.controller.workflows import bandwidth as wb
    from smactl.controller.workflows import pair_fight as pf
    from smactl.controller.workflows.reproduce import load_tuned

    opts = wb.BandwidthOptions(tuned=True, v_max_volts=3.5)
    single = load_tuned([shipped.data_file("tuned-gains.yaml")], ControllerConfig())["iismc"][0]
    pair = pf.load_tuned([pf.TUNED_GAINS_PAIR])["pair-iismc"][0]
    s, p = wb.single_controller(opts), wb.pair_controller(opts)
    assert s.gains == single.smc and s.gain_l == single.observer_l and s.v_max_volts == 3.5
    assert p.gains == pair.smc and p.bias_temp_c == pair.bias_temp_c and p.v_max_volts == 3.5
    assert wb.pair_bias_temp_c(opts) == pair.bias_temp_c
    assert wb.pair_controller(wb.BandwidthOptions(tuned=True, bias_temp_c=45.0)).bias_temp_c == 45
    assert wb.pair_controller(wb.BandwidthOptions()).bias_temp_c == 49.0  # the untuned default
