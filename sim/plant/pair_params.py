"""Parameters of the antagonistic tendon pair, loaded from ``config/plant-pair.yaml``.

A pair is two complete single-tendon parameter sets (:class:`PlantParams`), ``tendon_a`` and
``tendon_b``, on opposite sides of one beam (:mod:`sim.plant.pair`). Each tendon keeps its own
thermal model (single node or sleeve, wire size, h, γ), its own HEM material and grid, its own
pre-strain ``eps_p`` and its own moment arm (``offset_a_m``) and cross-section
(``tendon_radius_m``).

Some keys describe what the two tendons share and must agree (checked, the error names
``tendon_b.<key>``): the beam's bending stiffness ``ei_nm2`` and active length ``length_m`` (one
beam; the tendons span its length), the integration step ``dt_s`` (one coupled integrator) and
``noise`` (one tracker measures one angle). The shipped file writes the tendon once and gives
``tendon_b`` as a YAML merge of ``tendon_a`` (``<<: *tendon``), so a symmetric pair states every
value once; a key written under ``tendon_b`` after the merge overrides it for that tendon.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

from smactl.controller.config import shipped
from smactl.controller.config.configfile import ConfigError, check_instance, load
from smactl.sim.plant.params import NoiseParams, PlantParams, check_plant_params

DEFAULT_PAIR_CONFIG = shipped.data_file("plant-pair.yaml")  # package smactl_data (= config/)

#: keys the two tendons share (one beam, one integrator, one tracker) and why
SHARED_KEYS: dict[str, str] = {
    "ei_nm2": "one beam",
    "length_m": "one beam: both tendons span its active length",
    "dt_s": "one coupled integration step",
    "noise": "one tracker measures the one angle",
}


@dataclass(frozen=True)
class PairParams:
    """Two tendons on one beam: A at +offset (heating A bends to positive angles), B opposite."""

    tendon_a: PlantParams = field(
        default_factory=PlantParams,
        metadata={"doc": "the tendon on the positive side (a full plant.yaml tendon)"},
    )
    tendon_b: PlantParams = field(
        default_factory=PlantParams,
        metadata={"doc": "the tendon on the negative side (shared keys as tendon_a)"},
    )

    @property
    def ei_nm2(self) -> float:
        """The beam's bending stiffness EI, N m²."""
        return self.tendon_a.ei_nm2

    @property
    def length_m(self) -> float:
        """The beam's (and both tendons') active length L, m."""
        return self.tendon_a.length_m

    @property
    def dt_s(self) -> float:
        """The coupled integration step, s."""
        return self.tendon_a.dt_s

    @property
    def noise(self) -> NoiseParams:
        """Measurement noise on the one angle."""
        return self.tendon_a.noise

    @property
    def tendons(self) -> tuple[PlantParams, PlantParams]:
        return self.tendon_a, self.tendon_b


def load_pair_params(path: str | pathlib.Path | None = None) -> PairParams:
    """Load the pair's parameters (default: the shipped ``config/plant-pair.yaml``).

    As for one tendon, every key of each tendon must be present (a YAML merge counts), and the
    cross-key checks of :func:`check_plant_params` run per tendon; then the shared keys must
    agree (:data:`SHARED_KEYS`).
    """
    src = DEFAULT_PAIR_CONFIG if path is None else path
    params = load(PairParams, src, require_all=True)
    check_pair_params(params, str(src))
    return params


def is_pair_file(path: str | pathlib.Path) -> bool:
    """Does the plant file describe a tendon pair (a top-level ``tendon_a``)? False for a
    one-tendon file and for anything unreadable (its own loader then names the problem)."""
    import yaml

    try:
        data = yaml.safe_load(pathlib.Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False
    return isinstance(data, dict) and "tendon_a" in data


def check_pair_params(params: PairParams, source: str = "<pair parameters>") -> None:
    """Cross-key checks; a :class:`ConfigError` names ``source`` and the offending key."""
    for name, tendon in (("tendon_a", params.tendon_a), ("tendon_b", params.tendon_b)):
        check_plant_params(tendon, f"{source}: {name}")
    for key, why in SHARED_KEYS.items():
        a, b = getattr(params.tendon_a, key), getattr(params.tendon_b, key)
        if a != b:
            raise ConfigError(
                f"{source}: tendon_b.{key}: must equal tendon_a.{key} ({why}): {b!r} != {a!r}"
            )


def validated(params: PairParams, source: str = "<pair parameters>") -> PairParams:
    """``params`` built in code, checked by the file's rules (ranges, types, cross keys)."""
    out = check_instance(params, source)
    check_pair_params(out, source)
    return out
