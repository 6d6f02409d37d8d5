"""The shipped Foxglove layout, ``config/foxglove-layout.json``, built here with the SDK's
layout types (``foxglove.layouts``) so that it only names topics and fields that exist.

It shows what the paper's Figure 12 shows, live or from a run log: (a) the bending angle against
the reference (``/angle``), (b) the plant input, the volts allowed by the supervisor and those
the controller asked for (``/control``), (c) the observed and the reference tendon temperature
(``/temperature``), (d) the IISMC's equivalent and switching terms u_eq, u_sw (``/control``,
V², eq 10); beside them a 3-D panel in the tracker frame with the beam's arc (``/beam``) and the
sensor frames (``/tracker/base``, ``/tracker/tip``), and a Log panel of ``/log``.

``python -m smactl.controller.runtime.live_layout [PATH]`` writes it (default: the shipped file);
a test checks that the shipped file is this function's output.
"""

from __future__ import annotations

import json
import pathlib
import sys
from typing import Any

from smactl.controller.runtime.live import BEAM_TOPIC, TRACKER_FRAME

#: (title, [(message path, label, colour)]): Figure 12's panels (a)-(d)
PLOTS: tuple[tuple[str, tuple[tuple[str, str, str], ...]], ...] = (
    ("(a) bending angle [deg]", (("/angle.measured_deg", "measured", "#1f77b4"),
                                 ("/angle.reference_deg", "reference", "#d62728"))),
    ("(b) plant input [V]", (("/control.volts", "volts (allowed)", "#1f77b4"),
                             ("/control.requested_volts", "requested", "#7f7f7f"))),
    ("(c) tendon temperature [°C]", (("/temperature.observed_c", "observed", "#1f77b4"),
                                     ("/temperature.reference_c", "reference", "#d62728"))),
    ("(d) control terms [V²]", (("/control.u_eq", "u_eq", "#2ca02c"),
                                ("/control.u_sw", "u_sw", "#ff7f0e"))),
)


def layout() -> Any:
    """The layout (a ``foxglove.layouts.Layout``)."""
    import foxglove.layouts as fl

    def plot(title: str, series: tuple[tuple[str, str, str], ...]) -> Any:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=path, label=label, color=colour, enabled=True,
                                 timestamp_method="receiveTime")
                   for path, label, colour in series],
            show_legend=True, legend_display="top", show_x_axis_labels=True,
            show_y_axis_labels=True, x_axis_val="timestamp", following_view_width=30.0))

    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=plot(title, series)) for title, series in PLOTS])
    scene = fl.ThreeDeePanel(title="beam (tracker frame)", config=fl.ThreeDeeConfig(
        follow_tf=TRACKER_FRAME, follow_mode="follow-pose",
        topics={BEAM_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        layers={"grid": fl.BaseRendererGridLayerSettings(size=0.2, divisions=20)}))
    logs = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render="/log",
                                                           min_log_level=1))
    side = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=scene), fl.SplitItem(proportion=1, content=logs)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=plots), fl.SplitItem(proportion=2, content=side)]))


def layout_json() -> str:
    """The layout as the shipped file holds it (indented, a final newline)."""
    return json.dumps(json.loads(layout().to_json()), indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str]) -> int:
    from smactl.controller.config import shipped

    path = pathlib.Path(argv[0]) if argv else shipped.data_file("foxglove-layout.json")
    path.write_text(layout_json(), encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
