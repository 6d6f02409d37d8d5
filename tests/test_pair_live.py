"""The live view of an antagonistic pair: a lockstep pair run (config/sim-pair.yaml) published to
a real WebSocket client — the per-tendon channels arrive valid against their schemas, and the
beam is drawn bending both ways (its arc ends at the tip sensor on either side)."""

from __future__ import annotations

import json

import numpy as np

from smactl.controller.config import shipped
from smactl.controller.runlog.schema import SCHEMAS, Topics, validate
from smactl.controller.runtime import live as lv
from smactl.controller.workflows.simrun import SimOptions, load_sim_config
from tests.test_live import lockstep_run, subscribe

PAIR = shipped.data_file("sim-pair.yaml")


def test_pair_run_reaches_a_real_client_with_each_tendon_and_the_beam_both_ways() -> None:
    loaded = load_sim_config(PAIR)
    pub = lv.LivePublisher("127.0.0.1", 0, convention=loaded.config.tracker.geometry.convention(),
                           queue_cycles=10_000, handoff_delay_s=0.0)
    try:
        with subscribe(pub) as client:
            # 0.05 Hz sine −20…+20°: at +20° by 5 s, through 0 at 10 s, towards −20° after
            n = lockstep_run(pub, 14.0, PAIR, SimOptions(config=PAIR, noise=0.0))
            assert client.wait_for(lambda _: pub.published_cycles == n, 20.0)
            assert client.wait_for(lambda c: sum(c.counts.values()) == pub.messages_sent, 20.0)
            for topic in (Topics.TENDON_A, Topics.TENDON_B):
                msgs = client.json_of(topic)
                assert [m["cycle"] for m in msgs] == list(range(n))
                assert all(validate(m, SCHEMAS[topic][1]) == [] for m in msgs)
                assert all(m["true_c"] is not None for m in msgs)
            b = client.json_of(Topics.TENDON_B)
            assert max(m["duty"] for m in b) > 0.4  # B pulls on the negative half
            angles = {a["cycle"]: a["measured_deg"] for a in client.json_of(Topics.ANGLE)}
            assert max(angles.values()) > 15.0 and min(angles.values()) < -5.0
            tips = dict(client.messages[Topics.TRACKER_TIP])
            sides = set()
            for log_ns, raw in client.messages[lv.BEAM_TOPIC][::10]:
                pts = np.array([[p["x"], p["y"], p["z"]]
                                for p in json.loads(raw)["entities"][0]["lines"][0]["points"]])
                tip = json.loads(tips[log_ns])["translation"]
                assert np.allclose(pts[-1], [tip["x"], tip["y"], tip["z"]], atol=1e-4)
                # which side of the base tangent the arc's middle lies on
                mid = pts[len(pts) // 2] - pts[0]
                chord = pts[-1] - pts[0]
                sides.add(float(np.sign(np.cross(pts[1] - pts[0], mid)[2])) if
                          np.linalg.norm(chord) > 0 else 0.0)
            assert {1.0, -1.0} <= sides, sides  # drawn bending both ways
    finally:
        pub.close()
    assert pub.dropped_cycles == 0 and pub.encode_errors == 0
