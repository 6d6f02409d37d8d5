"""The live Foxglove view (controller/runtime/live.py) with a real WebSocket client
(controller/runtime/live_client.py, protocol foxglove.sdk.v1): a lockstep run published to a real
server; nothing handed over without a client; the drop counter; only subscribed channels
encoded; the beam's arc; the LiveConfig section; the shipped layout; and (slow, realtime) a real
`smactl run` with `live.enabled` beside `smactl sim --live`."""

from __future__ import annotations

import json
import math
import pathlib
import socket

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl.controller.config.configfile import ConfigError
from smactl.controller.config.controller_config import build_controller
from smactl.controller.config.daemon_config import LiveConfig, parse_daemon_config
from smactl.controller.core.geometry import BeamConvention, axis_angle_matrix, beam_tip_pose
from smactl.controller.runlog.schema import SCHEMAS, Topics, validate
from smactl.controller.runtime import live as lv
from smactl.controller.runtime.clock import SimClock
from smactl.controller.runtime.cyclelog import mcu_record
from smactl.controller.runtime.live_client import SUBPROTOCOL, FoxgloveClient
from smactl.controller.runtime.lockstep import run_lockstep
from smactl.controller.workflows.simrun import SimOptions, cycle_config, devices, load_sim_config

REPO = pathlib.Path(__file__).resolve().parent.parent
DROPOUT_S = (1.0, 1.2)  # tracker dropout in the lockstep run: tracker_invalid hold events


def lockstep_run(publisher: lv.LivePublisher, duration_s: float = 3.0,
                 config: pathlib.Path | None = None, opts: SimOptions | None = None) -> int:
    """A noise-free lockstep run of ``config`` (default config/sim.yaml: the IISMC, with a
    tracker dropout), every cycle handed to ``publisher``; returns the number of cycles. A
    two-channel controller's cycles are published with both tendons."""
    loaded = load_sim_config(config) if config is not None else load_sim_config()
    clock = SimClock(wall_epoch_ns=1_765_620_000_000_000_000)
    if opts is None:
        opts = SimOptions(noise=0.0, dropout_at=lambda t: (
            ("base", "tip") if DROPOUT_S[0] <= t < DROPOUT_S[1] else ()))
    devs = devices(loaded, opts, clock)
    ctrl = build_controller(loaded.config.controller, loaded.folder)
    cfg = cycle_config(loaded, ctrl, loaded.reference())
    pair = getattr(ctrl, "channels", 1) == 2
    n = 0

    def on_cycle(rec, status, temp_c) -> None:  # type: ignore[no-untyped-def]
        nonlocal n
        n += 1
        publisher.publish_cycle(rec, mcu_record(status, devs.mcu.state.value, 0, rec.cycle,
                                                rec.t_s, pair=pair),
                                wall_ns=clock.wall_time_ns(), true_c=temp_c)

    run_lockstep(cfg, devs, duration_s, 0.02, on_cycle=on_cycle)
    return n


@pytest.fixture
def publisher() -> lv.LivePublisher:
    loaded = load_sim_config()
    p = lv.LivePublisher("127.0.0.1", 0, convention=loaded.config.tracker.geometry.convention(),
                         queue_cycles=10_000, handoff_delay_s=0.0)
    yield p
    p.close()


def subscribe(p: lv.LivePublisher, topics: set[str] | None = None) -> FoxgloveClient:
    c = FoxgloveClient(f"ws://127.0.0.1:{p.port}", topics).start()
    c.wait_subscribed()
    want = len(lv.LIVE_SCHEMAS) if topics is None else len(topics)
    assert c.wait_for(lambda _: p._listener.subscriptions == want, 5.0), \
        f"{p._listener.subscriptions} of {want} subscriptions seen by the server"
    return c


def test_lockstep_run_reaches_a_real_client(publisher: lv.LivePublisher) -> None:
    with subscribe(publisher) as client:
        n = lockstep_run(publisher)
        # A cycle's messages arrive one by one (/mcu, /events and /beam after /angle): count
        # only once every message the server sent has arrived (checking /mcu right after the
        # n-th /angle found 149 of 150 on a loaded machine).
        assert client.wait_for(lambda _: publisher.published_cycles == n, 10.0)
        assert client.wait_for(lambda c: sum(c.counts.values()) == publisher.messages_sent,
                               10.0), f"{dict(client.counts)} of {publisher.messages_sent}"
        assert client.subprotocol == SUBPROTOCOL
        assert client.server_info["op"] == "serverInfo"
        # every channel advertised with its JSON schema (the log's, for the log's topics)
        adv = {ch["topic"]: ch for ch in client.channels.values()}
        assert set(adv) == set(Topics.ALL) | {lv.BEAM_TOPIC}
        for topic, (name, schema) in lv.LIVE_SCHEMAS.items():
            ch = adv[topic]
            assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == (
                "json", "jsonschema", name)
            assert json.loads(ch["schema"]) == schema
        # /angle: the expected fields, valid against the schema, every cycle once, in order
        angles = client.json_of(Topics.ANGLE)
        assert [a["cycle"] for a in angles] == list(range(n))
        for a in angles:
            assert validate(a, SCHEMAS[Topics.ANGLE][1]) == []
            assert {"measured_deg", "reference_deg", "valid", "t_s", "used_deg",
                    "held"} <= set(a)
        good = [a for a in angles if a["valid"]]
        assert len(good) > 0.8 * n and all(math.isfinite(a["measured_deg"]) for a in good)
        assert any(not a["valid"] for a in angles)  # the dropout
        # the IISMC's terms for plot (d), the temperatures for (c), with the plant's truth
        control = client.json_of(Topics.CONTROL)
        assert any(c.get("u_eq") is not None and c.get("u_sw") is not None for c in control)
        temps = client.json_of(Topics.TEMPERATURE)
        assert all(t["true_c"] is not None for t in temps)
        assert any(t["observed_c"] is not None for t in temps)
        # the dropout's events as foxglove.Log (warning = 3) and on /events
        logs = client.json_of(Topics.LOG)
        # (the safety filter names a held sample by its cause: tracker_invalid for a dropout)
        holds = [m for m in logs
                 if m["message"].startswith("tracker_invalid") and "holding" in m["message"]]
        assert holds and holds[0]["level"] == 3 and holds[0]["name"] == "smactl.tracker_invalid"
        assert {"sec", "nsec"} <= set(holds[0]["timestamp"])
        assert any(e["cause"] == "tracker_invalid" and "holding" in e["message"]
                   for e in client.json_of(Topics.EVENTS))
        assert client.count(Topics.MCU) == n and client.count(Topics.TIMING) == 0
        # the beam: a line strip from the base sensor to the tip sensor (noise-free tracker)
        beams = client.messages[lv.BEAM_TOPIC]
        bases = dict(client.messages[Topics.TRACKER_BASE])
        tips = dict(client.messages[Topics.TRACKER_TIP])
        assert len(beams) > 0.8 * n
        for log_ns, raw in beams[::20]:
            msg = json.loads(raw)
            assert validate(msg, lv.SCENE_UPDATE_SCHEMA) == []
            line = msg["entities"][0]["lines"][0]
            assert line["type"] == lv.LINE_STRIP and len(line["points"]) == lv.ARC_POINTS
            assert msg["entities"][0]["frame_id"] == "tracker"
            pts = np.array([[p["x"], p["y"], p["z"]] for p in line["points"]])
            base = json.loads(bases[log_ns])["translation"]
            tip = json.loads(tips[log_ns])["translation"]
            assert np.allclose(pts[0], [base["x"], base["y"], base["z"]], atol=1e-9)
            # float32 on the simulated wire: within 0.1 mm of the tip sensor
            assert np.allclose(pts[-1], [tip["x"], tip["y"], tip["z"]], atol=1e-4)
        assert client.wait_for(lambda _: publisher.published_cycles == n, 5.0)
    assert publisher.dropped_cycles == 0 and publisher.encode_errors == 0
    assert publisher.published_cycles == n


def test_no_client_nothing_is_handed_over(publisher: lv.LivePublisher) -> None:
    n = lockstep_run(publisher, duration_s=1.0)
    assert n == 50 and not publisher.subscribed
    assert len(publisher._pending) == 0
    assert publisher.published_cycles == publisher.messages_sent == publisher.dropped_cycles == 0


def test_only_subscribed_channels_are_encoded(publisher: lv.LivePublisher) -> None:
    with subscribe(publisher, {Topics.ANGLE}) as client:
        n = lockstep_run(publisher, duration_s=1.0)
        assert client.wait_for(lambda c: c.count(Topics.ANGLE) == n, 10.0)
        assert client.wait_for(lambda _: publisher.published_cycles == n, 5.0)
    assert publisher.messages_sent == n  # /angle only: nothing else was built


def test_a_worker_behind_drops_cycles_and_counts_them() -> None:
    p = lv.LivePublisher("127.0.0.1", 0, queue_cycles=2, handoff_delay_s=0.05)
    try:
        with subscribe(p, {Topics.ANGLE}) as client:
            n = lockstep_run(p, duration_s=0.4)  # 20 cycles, handed over in a few ms
            assert p.dropped_cycles >= n - 4
            assert client.wait_for(lambda c: c.count(Topics.ANGLE) == n - p.dropped_cycles,
                                   5.0)
            assert p.published_cycles + p.dropped_cycles == n
    finally:
        p.close()


def test_a_taken_port_runs_without_the_view() -> None:
    events: list[tuple[str, str, str]] = []
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        got = lv.start_live(LiveConfig(enabled=True, port=port), BeamConvention(),
                            event=lambda *e: events.append(e))
    assert got is None
    assert events and events[0][:2] == ("error", "live_unavailable")
    assert f"127.0.0.1:{port}" in events[0][2]
    assert lv.start_live(LiveConfig(), BeamConvention()) is None  # off by default


@pytest.mark.parametrize(("section", "match"), [
    ({"port": 0}, r"f.yaml: live.port: "),
    ({"port": 70000}, r"f.yaml: live.port: "),
    ({"enabled": "yes"}, r"f.yaml: live.enabled: "),
    ({"host": "not a host!"}, r"f.yaml: live.host: "),
    ({"hots": "x"}, r"f.yaml: live.hots: "),
])
def test_live_config_is_validated(section: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_daemon_config({"live": section}, "f.yaml")


def test_live_config_defaults() -> None:
    cfg = parse_daemon_config({}, "f.yaml").live
    assert cfg == LiveConfig(enabled=False, host="127.0.0.1", port=8765)
    assert parse_daemon_config({"live": {"enabled": True, "port": 9000}}, "f.yaml").live.port \
        == 9000


@settings(max_examples=60, deadline=None)
@given(angle=st.floats(-170, 170), length=st.floats(0.01, 0.5),
       yaw=st.floats(-math.pi, math.pi), x=st.floats(-1, 1))
def test_arc_ends_at_the_constant_curvature_tip(angle: float, length: float, yaw: float,
                                                x: float) -> None:
    """The arc's end is `beam_tip_pose`'s tip, its start the base, and every point lies on
    the circle (or the line) of the bend."""
    base = np.eye(4)
    base[:3, :3] = axis_angle_matrix([0.3, 1.0, 0.2], yaw)
    base[:3, 3] = [x, 0.2, -0.1]
    t, n = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    pts = lv.arc_points(angle, length, base[:3, 3], base[:3, :3], t, np.cross(n, t))
    tip = beam_tip_pose(angle, length, base, t, n)
    assert np.allclose(pts[0], base[:3, 3], atol=1e-12)
    assert np.allclose(pts[-1], tip[:3, 3], atol=1e-9)
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert np.all(steps <= length / (lv.ARC_POINTS - 1) + 1e-12)  # chords of equal arcs
    assert np.allclose(steps, steps[0], rtol=1e-6, atol=1e-12)


def test_shipped_layout_is_generated_and_names_real_fields() -> None:
    from smactl.controller.runtime.live_layout import PLOTS, layout_json

    shipped = (REPO / "config" / "foxglove-layout.json").read_text(encoding="utf-8")
    assert shipped == layout_json(), "regenerate: python -m smactl.controller.runtime.live_layout"
    text = json.loads(shipped)
    for _title, series in PLOTS:
        for path, _label, _colour in series:
            topic, field = path.split(".")
            assert field in lv.LIVE_SCHEMAS[topic][1]["properties"], path
            assert f'"{path}"' in shipped
    panels = json.dumps(text)
    for kind in ('"Plot"', '"ThreeDee"', '"Log"'):
        assert kind in panels
    assert '"/beam"' in panels and '"/log"' in panels


# --- the daemon, for real ----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.realtime
def test_smactl_run_serves_foxglove_beside_smactl_sim(tmp_path: pathlib.Path) -> None:
    from tests.test_daemon_e2e import PY, Proc, free_port, start_bench

    sim_port = free_port()
    bench = start_bench(tmp_path, "--dropout", "5:5.3", "--live", str(sim_port))
    try:
        with FoxgloveClient(f"ws://127.0.0.1:{sim_port}") as sim_client:  # the plant's truth
            sim_client.wait_subscribed(10.0)
            assert sim_client.wait_for(lambda c: c.count("/sim/plant") >= 10, 10.0)
            plant = sim_client.json_of("/sim/plant")
        assert [ch["topic"] for ch in sim_client.channels.values()] == ["/sim/plant"]
        assert {"t_s", "angle_deg", "temp_c", "duty", "volts", "unplugged", "dropout"} <= set(
            plant[-1])
        assert all(math.isfinite(p["angle_deg"]) and math.isfinite(p["temp_c"]) for p in plant)
        port = free_port()
        cfg = yaml.safe_load(bench.config.read_text())
        cfg["live"] = {"enabled": True, "port": port}
        bench.config.write_text(yaml.safe_dump(cfg, sort_keys=False))
        daemon = Proc([PY, "-m", "smactl", "run", "--config", str(bench.config),
                       "--duration", "9"])
        try:
            with FoxgloveClient(f"ws://127.0.0.1:{port}") as client:
                client.wait_subscribed(30.0)
                assert client.wait_for(lambda c: any(
                    b"tracker_invalid" in m and b"holding" in m
                    for _, m in c.messages[Topics.LOG]), 20.0), \
                    f"no tracker_invalid hold on /log; stderr: {''.join(daemon.err)[-2000:]}"
                assert client.wait_for(lambda c: c.count(Topics.ANGLE) > 150, 20.0)
                timing = client.json_of(Topics.TIMING)
                angles = client.json_of(Topics.ANGLE)
                mcu = client.json_of(Topics.MCU)
                beams = client.json_of(lv.BEAM_TOPIC)
            assert timing and {"lateness_ms", "read_ms", "control_ms", "write_ms"} <= set(
                timing[-1])
            assert sum(a["valid"] for a in angles) > 100
            cycles = [a["cycle"] for a in angles]
            assert cycles == sorted(cycles) and len(set(cycles)) == len(cycles)
            assert mcu and mcu[-1]["link_state"] == "ok"
            assert beams and beams[-1]["entities"][0]["lines"][0]["type"] == lv.LINE_STRIP
            assert daemon.p.wait(timeout=30) == 0
            text = daemon.text()
            assert f"ws://127.0.0.1:{port}" in text and "live_dropped_cycles=" in text
        finally:
            daemon.stop()
    finally:
        bench.sim.stop()
