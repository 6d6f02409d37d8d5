"""`smactl plot FILE`: a run log drawn like the paper's Figure 12 (four stacked panels). (a)
measured vs reference bending angle, (b) the voltage the controller asked for, (c) reference,
observed (and, in simulation, true) SMA temperature, (d) the equivalent and switching control
contributions u_eq and u_sw. A tendon pair's log adds tendon B's voltage and temperatures (the
single-tendon lines are then tendon A's) and the pair law's terms. Warning and error events are
drawn as thin vertical lines on every panel; samples marked invalid leave a gap in the measured
angle. A missing topic leaves its panel empty with a note instead of failing; a crashed
(unfinished) log plots what is readable.

Bad input is an error, not an empty figure: a file that is not MCAP, or a log with no cycle on
any plotted topic, raises ValueError naming the file (`smactl plot`, in controller.cli.logs,
exits 2 with it). A log with damaged chunks is plotted from its intact chunks (the gap shows)
with a warning naming what was lost: a plot is for looking, and the damage is said, not hidden.
"""

from __future__ import annotations

import math
import os
from collections import defaultdict
from pathlib import Path
from typing import Any

from smactl.controller.runlog.reader import read_series
from smactl.controller.runlog.schema import Topics

#: (topic, field, label, style) per panel, in the order drawn
PANELS: list[tuple[str, str, list[tuple[str, str, str, dict[str, Any]]]]] = [
    ("(a) bending angle", "angle [deg]", [
        (Topics.ANGLE, "reference_deg", "reference θr", {"color": "k", "ls": "--", "lw": 1.0}),
        (Topics.ANGLE, "measured_deg", "measured θm", {"color": "tab:blue", "lw": 1.2}),
    ]),
    ("(b) plant input", "voltage [V]", [
        (Topics.CONTROL, "volts", "V (a pair: tendon A)", {"color": "tab:green", "lw": 1.0}),
        (Topics.TENDON_B, "volts", "V tendon B", {"color": "tab:olive", "lw": 1.0}),
    ]),
    ("(c) SMA temperature", "temperature [°C]", [
        (Topics.TEMPERATURE, "reference_c", "reference Tr", {"color": "k", "ls": "--", "lw": 1.0}),
        (Topics.TEMPERATURE, "observed_c", "observed To", {"color": "tab:red", "lw": 1.2}),
        (Topics.TEMPERATURE, "true_c", "true T (sim)", {"color": "tab:orange", "lw": 0.8,
                                                         "alpha": 0.8}),
        (Topics.TENDON_B, "temp_ref_c", "reference Tr B", {"color": "0.4", "ls": ":",
                                                           "lw": 1.0}),
        (Topics.TENDON_B, "temp_obs_c", "observed To B", {"color": "tab:pink", "lw": 1.2}),
    ]),
    ("(d) control contributions", "u = V² [V²]", [
        (Topics.CONTROL, "u_eq", "u_eq (equivalent)", {"color": "tab:purple", "lw": 1.0}),
        (Topics.CONTROL, "u_sw", "u_sw (switching)", {"color": "tab:brown", "lw": 1.0}),
        (Topics.CONTROL, "u_active", "u active tendon (pair)", {"color": "tab:purple",
                                                                 "lw": 1.0}),
        (Topics.CONTROL, "assist_v2", "assist to the idle one (pair)", {"color": "tab:cyan",
                                                                        "lw": 1.0}),
    ]),
]


def _num(v: Any) -> float:
    if isinstance(v, bool) or v is None:
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def load_series(mcap_path: str | os.PathLike[str], on_damage: str = "warn"
                ) -> tuple[dict[str, dict[str, list[float]]], list[tuple[float, dict[str, Any]]]]:
    """Per topic: {"t": seconds since the first message, field: values}; and events.

    Raises NotMcapError (a ValueError) for a file that is not MCAP; damaged chunks: see
    `read_messages(on_damage=...)` (default here: a LogDamageWarning, intact chunks plotted)."""
    wanted = {Topics.ANGLE, Topics.CONTROL, Topics.TEMPERATURE, Topics.TENDON_B, Topics.EVENTS}
    raw: list[tuple[str, int, dict[str, Any]]] = read_series(mcap_path, wanted,
                                                             on_damage=on_damage)
    series: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    events: list[tuple[float, dict[str, Any]]] = []
    if not raw:
        return {}, []
    t0 = min(t for _, t, _ in raw)
    for topic, t_ns, payload in raw:
        t = (t_ns - t0) / 1e9
        if topic == Topics.EVENTS:
            events.append((t, payload))
            continue
        s = series[topic]
        s["t"].append(t)
        fields = {f for _, _, lines in PANELS for tp, f, _, _ in lines if tp == topic}
        for f in fields:
            s[f].append(_num(payload.get(f)))
        if topic == Topics.ANGLE:
            valid = bool(payload.get("valid", True))
            s["valid"].append(1.0 if valid else 0.0)
            if not valid:  # a dropout: the loop did not use this angle, draw a gap
                s["measured_deg"][-1] = math.nan
    return {k: dict(v) for k, v in series.items()}, events


def rms_error_deg(series: dict[str, dict[str, list[float]]]) -> float:
    a = series.get(Topics.ANGLE)
    if not a:
        return math.nan
    errs = [m - r for m, r, v in zip(a["measured_deg"], a["reference_deg"], a["valid"], strict=True)
            if v and math.isfinite(m) and math.isfinite(r)]
    return math.sqrt(sum(e * e for e in errs) / len(errs)) if errs else math.nan


def plot_run(mcap_path: str | os.PathLike[str], png_path: str | os.PathLike[str],
             title: str | None = None) -> Path:
    """Write the four-panel PNG of a run log; returns the PNG path. ValueError (naming the file)
    if it is not MCAP or has no cycle on any plotted topic."""
    series, events = load_series(mcap_path)
    if not series:
        topics = ", ".join(sorted({tp for _, _, lines in PANELS for tp, _, _, _ in lines}))
        raise ValueError(f"{mcap_path}: no cycles: no message on {topics} (nothing to plot)")
    # matplotlib is imported here, not at module level: the daemon loads this module for its
    # CLI and should not carry a plotting library in its memory.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after use("Agg"): the backend is chosen first

    fig, axes = plt.subplots(4, 1, figsize=(8.0, 10.0), sharex=True, constrained_layout=True)
    for ax, (panel_title, ylabel, lines) in zip(axes, PANELS, strict=True):
        drawn = 0
        for topic, f, label, style in lines:
            s = series.get(topic)
            if not s or f not in s or not any(math.isfinite(v) for v in s[f]):
                continue
            ax.plot(s["t"], s[f], label=label, **style)
            drawn += 1
        ax.set_title(panel_title, loc="left", fontsize=10)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if drawn:
            ax.legend(loc="best", fontsize=8, framealpha=0.8)
        else:
            topics = sorted({tp for tp, _, _, _ in lines})
            ax.text(0.5, 0.5, f"no data on {', '.join(topics)}", transform=ax.transAxes,
                    ha="center", va="center", color="0.5")
        for t, ev in events:
            if ev.get("level") in ("warning", "error"):
                ax.axvline(t, color="red" if ev.get("level") == "error" else "orange",
                           lw=0.6, alpha=0.7)
    axes[-1].set_xlabel("time [s]")
    rms = rms_error_deg(series)
    name = title or Path(mcap_path).name
    note = f" — RMS angle error (whole run) {rms:.2f}°" if math.isfinite(rms) else ""
    fig.suptitle(name + note, fontsize=11)
    out = Path(png_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
