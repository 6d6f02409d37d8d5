"""Plant variants for the lag studies: the shipped plant with its PTFE sleeve on and one thing
changed (the sleeve's lag scaled, or another wire diameter), and a writer for their YAML.

Used by ``benchmarks/lag_study.py`` (IISMC vs PI against the lag), the two-node identification
tests and ``benchmarks/measure_two_node.py``: one definition of what "sleeve × 2" means.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

import yaml

#: variant name → (plant changes, what is varied, its value); the 0.127 mm wire in the sleeve ×1
#: is the paper's bench.
VARIANTS: dict[str, tuple[dict[str, Any], str, float]] = {
    "sleeve-x0.5": ({"lag_scale": 0.5}, "lag_scale", 0.5),
    "sleeve-x1": ({"lag_scale": 1.0}, "lag_scale", 1.0),
    "sleeve-x2": ({"lag_scale": 2.0}, "lag_scale", 2.0),
    "sleeve-x4": ({"lag_scale": 4.0}, "lag_scale", 4.0),
    "wire-0.25mm": ({"wire": "0.25mm"}, "wire_mm", 0.25),
    "wire-0.38mm": ({"wire": "0.38mm"}, "wire_mm", 0.38),
}


def variant_params(name: str) -> Any:
    """The shipped plant with the sleeve on and the variant's change (KeyError: unknown)."""
    from smactl.sim.plant.params import load_plant_params

    change, _, _ = VARIANTS[name]
    base = load_plant_params()
    sleeve = base.sleeve
    if "lag_scale" in change:
        sleeve = dataclasses.replace(sleeve, lag_scale=float(change["lag_scale"]))
    return dataclasses.replace(base, thermal_model="sleeve", sleeve=sleeve,
                               wire=change.get("wire", base.wire))


def write_plant(params: Any, path: pathlib.Path) -> None:
    """A plant's parameters as the plant YAML ``--plant`` and ``sim.plant`` read."""
    from smactl.controller.config.configfile import to_mapping

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("# a plant variant (sim/plant/variants.py; keys: sim/plant/params.py)\n"
                    + yaml.safe_dump(to_mapping(params), sort_keys=False), encoding="utf-8")
