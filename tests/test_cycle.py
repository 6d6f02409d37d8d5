"""The one cycle (controller/runtime/cycle.py) in lockstep against the plant, the in-process
tracker and the in-process MCU model; the controller registry and the constant controller; the
log records, their generated schemas and the reader's round trip."""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np
import pytest

from smactl.controller.config.configfile import ConfigError, from_mapping
from smactl.controller.config.controller_config import ControllerConfig, build_controller
from smactl.controller.core import pwm, registry
from smactl.controller.core.constant import Constant, ConstantDiagnostics
from smactl.controller.core.references import Reference, sine
from smactl.controller.runlog import records
from smactl.controller.runlog.mcapread import read_messages
from smactl.controller.runlog.reader import read_cycles, read_run
from smactl.controller.runlog.schema import SCHEMAS, Topics, validate
from smactl.controller.runtime import cycle as cy
from smactl.controller.runtime import replay
from smactl.controller.workflows.simrun import SimOptions, run_sim

FIXTURES = pathlib.Path(__file__).parent / "fixtures"


def test_one_volts_to_duty_for_loop_and_simulator() -> None:
    import smactl.controller.runtime.daemon as daemon
    import smactl.sim.plant.hem as hem

    assert daemon.volts_to_duty is pwm.volts_to_duty is hem.volts_to_duty
    assert pwm.volts_to_duty(-1.0, 5.0) == 0.0 and pwm.volts_to_duty(math.inf, 5.0) == 0.0
    assert pwm.volts_to_duty(2.5, 5.0) == 0.25 and pwm.volts_to_duty(9.0, 5.0) == 1.0
    assert pwm.duty_to_volts(0.25, 5.0) == 2.5


def test_registry_drives_config_and_factory() -> None:
    assert registry.configurable_kinds() == ("iismc", "pi", "constant", "pair-iismc", "pair-pi")
    cfg = from_mapping(ControllerConfig, {"kind": "constant", "constant": {"volts": 2.5}},
                       source="f.yaml", prefix="controller")
    c = build_controller(cfg)
    assert isinstance(c, Constant) and c.volts == 2.5
    with pytest.raises(ConfigError, match=r"f.yaml: controller.kind: must be one of"):
        from_mapping(ControllerConfig, {"kind": "openloop"}, source="f.yaml", prefix="controller")
    with pytest.raises(KeyError, match="unknown controller kind"):
        registry.entry("nope")
    # every registered diagnostics field is in the /control schema
    props = SCHEMAS[Topics.CONTROL][1]["properties"]
    for d in registry.diagnostics_types():
        assert {f.name for f in dataclasses.fields(d)} <= set(props)


def test_constant_controller_step() -> None:
    c = Constant(5.0, v_max_volts=4.0)
    state, r = c.step(c.initial_state(), 12.0, 3.0, 0.02)
    assert r.volts == 4.0 and r.diagnostics == ConstantDiagnostics(5.0)
    assert r.temp_obs_c is None and not r.finished and state == c.initial_state()


def test_constant_controller_through_the_cycle_drives_the_plant_via_the_mcu() -> None:
    r, _ = run_sim(Constant(3.0), Reference("constant"), 4.0)
    k = r.safety.index("armed")  # the arming cycle itself commands nothing
    assert k == 0 and np.all(r.volts[: k + 1] == 0.0)
    # the MCU applies duty 3²/5² = 0.36 on its PWM's 1/1024 grid (protocol v2: STATUS and the
    # output report the applied duty), so the plant gets 5 V · sqrt(that), not exactly 3 V
    from smactl.drivers.mcu import frame as fr
    applied = fr.applied_duty(3600) / fr.DUTY_FULL
    assert applied != 0.36
    np.testing.assert_allclose(r.volts[k + 1:], 5.0 * np.sqrt(applied), rtol=1e-12)
    assert np.all(r.duty[k + 1:] == 0.36) and r.temp_true_c[-1] > 40.0


def test_lockstep_cycle_is_deterministic_and_geometry_noise_enters() -> None:
    ctrl = build_controller(ControllerConfig(kind="pi"))
    a, _ = run_sim(ctrl, Reference("sine", 0.1), 3.0)
    b, _ = run_sim(ctrl, Reference("sine", 0.1), 3.0)
    c, _ = run_sim(ctrl, Reference("sine", 0.1), 3.0, SimOptions(seed=5))
    q, _ = run_sim(ctrl, Reference("sine", 0.1), 3.0, SimOptions(noise=0.0))
    np.testing.assert_array_equal(a.measured_deg, b.measured_deg)
    np.testing.assert_array_equal(a.volts, b.volts)
    assert not np.array_equal(a.measured_deg, c.measured_deg)
    noise = a.measured_deg - a.true_deg
    # config/sim.yaml: 1.4 mm and 0.1° per sensor. The angle comes from the sensors' tangents
    # (orientations), so the 0.1° orientation noise dominates (measured std 0.076°); the
    # position noise only moves the chord cross-check
    assert 0.02 < float(np.std(noise)) < 0.5
    np.testing.assert_allclose(q.measured_deg, q.true_deg, atol=1e-6)  # no noise: geometry exact


def test_tracker_dropout_faults_and_rearms_with_a_fresh_controller() -> None:
    ctrl = build_controller(ControllerConfig(kind="pi"))
    r, _ = run_sim(ctrl, Reference("sine", 0.1), 5.0,
                   SimOptions(dropout_at=lambda t: {"tip"} if 1.0 <= t < 1.4 else set()))
    modes = r.safety
    k = modes.index("fault")
    assert r.faults == 1 and 1.0 < r.time_s[k] < 1.4
    back = modes.index("armed", k)
    assert np.all(r.volts[k:back] == 0.0) and r.volts[back + 1:].max() > 0.0
    # the PI restarted: its integral starts from zero again after the re-arm
    i_volts = r.diagnostics["i_volts"]
    assert abs(i_volts[back + 1]) < abs(i_volts[k - 1])


def test_mcu_watchdog_is_in_the_loop() -> None:
    from smactl.sim.devices.inprocess_mcu import InProcessMcu
    from smactl.sim.devices.virtual_mcu import McuModel

    t = [0.0]
    mcu = InProcessMcu(McuModel(), lambda: t[0], watchdog_timeout_ms=100)
    mcu.connect()
    assert mcu.command(0.5).ok and mcu.applied_duty(0.05) == 0.5
    assert mcu.applied_duty(0.2) == 0.0  # no command for > 100 ms: the MCU switched off
    t[0] = 0.2
    st = mcu.command(0.5)
    assert not st.ok and st.fault_name == "COMM_TIMEOUT"


def test_every_logged_payload_validates_against_its_generated_schema() -> None:
    names = {}
    for path in sorted(FIXTURES.glob("*.mcap")):
        for topic, _t, payload in read_messages(path):
            schema_name, schema = SCHEMAS[topic]
            names[topic] = schema_name
            problems = validate(payload, schema, topic)
            assert not problems, (path.name, problems[:3])
    assert names[Topics.LOG] == "foxglove.Log" and names[Topics.TRACKER_TIP] == \
        "foxglove.FrameTransform"
    assert validate({"volts": "x", "duty": 0.1}, SCHEMAS[Topics.CONTROL][1]) != []
    assert validate({"duty": 0.1}, SCHEMAS[Topics.CONTROL][1]) == [".volts: required but missing"]


def test_fixture_channels_and_fields() -> None:
    path = FIXTURES / "iismc-fault-rearm.mcap"
    rows = read_cycles(path, Topics.ALL)
    angle, control = rows[Topics.ANGLE][200], rows[Topics.CONTROL][200]
    assert {"used_deg", "held"} <= set(angle)
    assert {"requested_volts", "safety", "dt_s", "u_eq", "u_sw", "temp_obs_c"} <= set(control)
    events = [p for _, _, p in read_messages(path, [Topics.EVENTS])]
    logs = [p for _, _, p in read_messages(path, [Topics.LOG])]
    assert len(events) == len(logs) and any(e["cause"] == "rearm" for e in events)
    assert {x["level"] for x in logs} <= {1, 2, 3, 4, 5} and 4 in {x["level"] for x in logs}
    pi = read_cycles(FIXTURES / "pi-sine-0.1hz.mcap", [Topics.CONTROL])[Topics.CONTROL][100]
    assert {"error_rad", "p_volts", "i_volts"} <= set(pi) and "u_eq" not in pi


def test_reader_round_trip_of_records() -> None:
    path = FIXTURES / "pi-sine-0.1hz.mcap"
    for topic, _t, payload in read_messages(path):
        cls = records.RECORD_OF_TOPIC[topic]
        rec = records.from_payload(cls, payload)
        again = records.to_payload(rec)
        for k, v in payload.items():
            w = again[k]
            if isinstance(w, float) and math.isnan(w):
                assert v is None, (topic, k)
            elif isinstance(v, dict):
                assert {a: float(b) for a, b in v.items()} == \
                    {a: float(b) for a, b in w.items()}
            else:
                assert w == v, (topic, k)
    run = read_run(path)
    assert run.has_cycle_inputs and run.n == 500 and run.dt_s is not None
    assert np.all(run.dt_s == 0.02) and set(run.link_state) == {"ok"}


def test_a_constant_run_log_replays_bit_identically(tmp_path: pathlib.Path) -> None:
    cfg = from_mapping(ControllerConfig, {"kind": "constant", "constant": {"volts": 2.0}},
                       source="x", prefix="controller")
    _, path = run_sim(build_controller(cfg), Reference("constant"), 2.0, log_folder=tmp_path,
                      controller_section=dataclasses.asdict(cfg))
    assert path is not None
    rep = replay.replay(path, tolerance_volts=0.0)
    assert rep.controller == "constant" and rep.identical, rep.summary()


def _gate_run(start_within_deg: float, angles: list[float]) -> list[cy.CycleRecord]:
    """Cycles of a constant 1 V controller on the given measured angles, a sine reference
    10…30° (its start, at t = 0, is 20°) and the start gate ``start_within_deg``."""
    from smactl.controller.core.geometry import AngleResult, BeamConvention
    from smactl.controller.runtime.safety_config import SafetyConfig
    from smactl.drivers.tracker.base import TrackerSample

    loose = SafetyConfig(max_jump_deg=90, max_rate_deg_per_s=1e4, noise_deg=90)
    cfg = cy.CycleConfig(Constant(1.0, 4.0), loose, BeamConvention(), 5.0, sine(0.1, 10.0, 30.0),
                         start_within_deg=start_within_deg)
    state = cy.initial_state(cfg)
    out = []
    for k, a in enumerate(angles):
        state, rec = cy.cycle(cfg, state, cy.CycleInputs(
            k * 0.02, 0.02, TrackerSample(None, None, math.nan, False),
            angle=AngleResult(a, True, "test")))
        out.append(rec)
    return out


def test_start_gate_holds_the_start_until_the_beam_is_there() -> None:
    # a cold beam at 0° rising 2° per cycle: within 1° of the 20° start at cycle 10
    angles = [min(2.0 * k, 40.0) for k in range(40)]
    held = _gate_run(1.0, angles)
    start = next(i for i, r in enumerate(held) if "reference_start" in {e.cause for e in r.events})
    assert start == 10 and all(r.reference_deg == 20.0 for r in held[: start + 1])
    # from there on the schedule runs from 0 at the start cycle
    ref = sine(0.1, 10.0, 30.0)
    for k in range(start + 1, 40):
        assert held[k].reference_deg == pytest.approx(ref.angle_deg((k - start) * 0.02))
    assert sum("reference_start" in {e.cause for e in r.events} for r in held) == 1
    # off (0): the loop's clock, as always
    free = _gate_run(0.0, angles)
    assert [r.reference_deg for r in free] == pytest.approx(
        [ref.angle_deg(k * 0.02) for k in range(40)])
    assert not any(e.cause == "reference_start" for r in free for e in r.events)
