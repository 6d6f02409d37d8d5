"""Hysteretic recurrent neural network (HRNN), paper section 2.6, eq 16-18.

Each neuron i has a forward temperature T_F,i and a reverse temperature T_R,i < T_F,i (both in
normalised temperature). Its activation follows eq (16):

    f_i(q) = (1 − f_i(q−1)) σ((T̂(q) − T_F,i) χ) + f_i(q−1) σ((T̂(q) − T_R,i) χ)

with σ the logistic function, and the network output is eq (17): θ̂(q) = Σ_i w_i² f_i(q), a
normalised angle. Eq (18) asks Σ_i w_i² = 1.

Project decisions (the paper is silent or inexact here):
- Neuron grid: 151 forward temperatures ``linspace(0, 1, 151)`` (step 1/150 ≈ 0.00667), each
  paired with reverse temperatures T_F − 0.05 j, j = 0…20, keeping only T_R > 0 (strictly
  positive, as the paper says). That gives **1580 neurons**; the paper reports 1561, which no
  reading of its stated rule reproduces (T_R ≥ 0 gives 1591). The pair with j = 0 (T_R = T_F) is a
  non-hysteretic neuron; it is kept, as the paper's range "T_F − 0.0" says.
- χ (the same for every neuron): ``DEFAULT_CHI = 300`` per unit of normalised temperature. The
  transition of one sigmoid (10 %→90 %) then spans 2 ln 9 / χ ≈ 0.0146, about two grid steps: smooth
  enough that the model's output and its inverse are continuous in temperature (so Ṫr stays
  finite), sharp enough that repeated samples at a constant temperature barely creep (the model
  stays nearly rate independent between the training sample rate and the 50 Hz loop).
- The model is stored with its normalisation: temp_norm = (T − temp_min_c) / (temp_max_c −
  temp_min_c) and angle_norm = (θ − angle_min_deg) / (angle_max_deg − angle_min_deg).
- Weights are stored as c_i = w_i² (non-negative); w_i = sqrt(c_i). The output is linear in c.

File format (JSON, ``format: "smactl-hrnn"``, ``version: 1``): the grid (t_forward, t_reverse),
chi, weights_sq (= w²), normalisation, and free-form ``training`` metadata. See ``save``/``load``.
"""

from __future__ import annotations

import json
import pathlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import expit

from smactl.controller.core import defaults

FloatArray = NDArray[np.float64]

DEFAULT_CHI = 300.0
FORMAT_NAME = "smactl-hrnn"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class Dataset:
    """A temperature/angle sequence (the HRNN's input and output), e.g. sampled from the plant
    open loop or read from a run log; what training and the model-error bound take."""

    temp_c: FloatArray
    angle_deg: FloatArray

    def __post_init__(self) -> None:
        if self.temp_c.ndim != 1 or self.temp_c.shape != self.angle_deg.shape:
            raise ValueError("temp_c and angle_deg must be 1-D arrays of one length")
        if self.temp_c.size < 2:
            raise ValueError("a dataset needs at least two samples")
        if not (np.all(np.isfinite(self.temp_c)) and np.all(np.isfinite(self.angle_deg))):
            raise ValueError("dataset holds non-finite samples")


class HrnnModelError(ValueError):
    """A model file or model arrays that cannot be used."""


def neuron_grid(
    n_forward: int = defaults.HRNN_N_FORWARD,
    n_reverse: int = defaults.HRNN_N_REVERSE,
    reverse_step: float = defaults.HRNN_REVERSE_STEP,
) -> tuple[FloatArray, FloatArray]:
    """The neuron grid of section 3.2: (t_forward, t_reverse), normalised temperatures.

    Forward temperatures linspace(0, 1, n_forward); for each, reverse temperatures
    T_F − reverse_step·j for j = 0 … n_reverse−1, keeping only T_R > 0.
    """
    t_f = np.linspace(0.0, 1.0, n_forward)
    t_r_all = t_f[:, None] - reverse_step * np.arange(n_reverse)[None, :]
    keep = t_r_all > 1e-12
    t_forward = np.broadcast_to(t_f[:, None], t_r_all.shape)[keep]
    return np.ascontiguousarray(t_forward), np.ascontiguousarray(t_r_all[keep])


@dataclass(frozen=True)
class Normalisation:
    """Affine maps between physical and normalised temperature and angle."""

    temp_min_c: float
    temp_max_c: float
    angle_min_deg: float
    angle_max_deg: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.temp_min_c) and np.isfinite(self.temp_max_c)):
            raise HrnnModelError("normalisation: temperatures must be finite")
        if not (np.isfinite(self.angle_min_deg) and np.isfinite(self.angle_max_deg)):
            raise HrnnModelError("normalisation: angles must be finite")
        if self.temp_max_c <= self.temp_min_c:
            raise HrnnModelError("normalisation: temp_max_c must exceed temp_min_c")
        if self.angle_max_deg <= self.angle_min_deg:
            raise HrnnModelError("normalisation: angle_max_deg must exceed angle_min_deg")

    @property
    def temp_span_c(self) -> float:
        return self.temp_max_c - self.temp_min_c

    @property
    def angle_span_deg(self) -> float:
        return self.angle_max_deg - self.angle_min_deg

    def temp_to_norm(self, temp_c: float | FloatArray) -> Any:
        return (np.asarray(temp_c) - self.temp_min_c) / self.temp_span_c

    def norm_to_temp(self, temp_norm: float | FloatArray) -> Any:
        return self.temp_min_c + np.asarray(temp_norm) * self.temp_span_c

    def angle_to_norm(self, angle_deg: float | FloatArray) -> Any:
        return (np.asarray(angle_deg) - self.angle_min_deg) / self.angle_span_deg

    def norm_to_angle(self, angle_norm: float | FloatArray) -> Any:
        return self.angle_min_deg + np.asarray(angle_norm) * self.angle_span_deg


@dataclass(frozen=True)
class HrnnModel:
    """A trained (or initial) HRNN: grid, sharpness, weights c = w², normalisation."""

    t_forward: FloatArray
    t_reverse: FloatArray
    weights_sq: FloatArray
    norm: Normalisation
    chi: float = DEFAULT_CHI
    training: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.t_forward.shape
        if self.t_forward.ndim != 1 or self.t_reverse.shape != n or self.weights_sq.shape != n:
            raise HrnnModelError(
                "t_forward, t_reverse and weights_sq must be 1-D arrays of one length"
            )
        if n[0] == 0:
            raise HrnnModelError("the model has no neurons")
        for name in ("t_forward", "t_reverse", "weights_sq"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise HrnnModelError(f"{name} has non-finite values")
        if np.any(self.t_reverse > self.t_forward + 1e-12):
            raise HrnnModelError("every neuron needs t_reverse <= t_forward")
        if np.any(self.weights_sq < 0):
            raise HrnnModelError("weights_sq (w²) must be non-negative")
        if not (np.isfinite(self.chi) and self.chi > 0):
            raise HrnnModelError("chi must be a positive number")

    @property
    def n_neurons(self) -> int:
        return int(self.t_forward.shape[0])

    @property
    def constraint_sum(self) -> float:
        """Σ w² — eq (18) asks for 1."""
        return float(self.weights_sq.sum())

    def initial_state(self, active: bool = False) -> FloatArray:
        """Activations of a cold (all inactive) or hot (all active) tendon."""
        return np.full(self.n_neurons, 1.0 if active else 0.0)

    def with_weights(self, weights_sq: FloatArray, **training: Any) -> HrnnModel:
        return HrnnModel(
            self.t_forward,
            self.t_reverse,
            np.ascontiguousarray(weights_sq, dtype=float),
            self.norm,
            self.chi,
            {**self.training, **training},
        )


def initial_model(
    norm: Normalisation,
    chi: float = DEFAULT_CHI,
    t_grid: tuple[FloatArray, FloatArray] | None = None,
) -> HrnnModel:
    """The untrained network: the section-3.2 grid with uniform weights, Σ w² = 1."""
    t_forward, t_reverse = t_grid if t_grid is not None else neuron_grid()
    n = t_forward.shape[0]
    return HrnnModel(t_forward, t_reverse, np.full(n, 1.0 / n), norm, chi)


def activation_step(model: HrnnModel, f_prev: FloatArray, temp_norm: float) -> FloatArray:
    """Eq (16): new activations for normalised temperature temp_norm."""
    chi = model.chi
    rise = expit((temp_norm - model.t_forward) * chi)
    hold = expit((temp_norm - model.t_reverse) * chi)
    return (1.0 - f_prev) * rise + f_prev * hold


def output(model: HrnnModel, f: FloatArray) -> float:
    """Eq (17): normalised angle θ̂ = Σ w² f."""
    return float(model.weights_sq @ f)


def step(model: HrnnModel, f_prev: FloatArray, temp_c: float) -> tuple[FloatArray, float]:
    """One HRNN step in physical units: (new activations, angle in degrees)."""
    f = activation_step(model, f_prev, float(model.norm.temp_to_norm(temp_c)))
    return f, float(model.norm.norm_to_angle(output(model, f)))


def activations(
    model: HrnnModel, temp_norm: FloatArray, f0: FloatArray | None = None
) -> FloatArray:
    """Run eq (16) over a whole sequence: the (Q, N) activation matrix used for training."""
    q = temp_norm.shape[0]
    out = np.empty((q, model.n_neurons))
    f = model.initial_state() if f0 is None else f0
    for k in range(q):
        f = activation_step(model, f, float(temp_norm[k]))
        out[k] = f
    return out


def predict_deg(model: HrnnModel, temp_c: FloatArray, f0: FloatArray | None = None) -> FloatArray:
    """Angle sequence in degrees for a temperature sequence (open-loop model run)."""
    f_mat = activations(model, np.asarray(model.norm.temp_to_norm(temp_c), dtype=float), f0)
    return np.asarray(model.norm.norm_to_angle(f_mat @ model.weights_sq), dtype=float)


# ----------------------------------------------------------------------------------------------
# File format
# ----------------------------------------------------------------------------------------------


def to_dict(model: HrnnModel) -> dict[str, Any]:
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "n_neurons": model.n_neurons,
        "chi": model.chi,
        "normalisation": {
            "temp_min_c": model.norm.temp_min_c,
            "temp_max_c": model.norm.temp_max_c,
            "angle_min_deg": model.norm.angle_min_deg,
            "angle_max_deg": model.norm.angle_max_deg,
        },
        "t_forward": model.t_forward.tolist(),
        "t_reverse": model.t_reverse.tolist(),
        "weights_sq": model.weights_sq.tolist(),
        "training": model.training,
    }


# Loading checks beyond the model's own (``HrnnModel.__post_init__``), project decisions:
# eq (18) asks Σ w² = 1; training keeps it within 1e-6. A file whose Σ w² lies outside
# [SUM_W2_MIN, SUM_W2_MAX] cannot reach (or overshoots) half its angle range: it is a broken or
# hand-edited model, not a trained one. χ beyond MAX_CHI makes every neuron a step (the inverse
# then jumps between grid points).
SUM_W2_MIN, SUM_W2_MAX = 0.5, 2.0
MAX_CHI = 1e6


def from_dict(data: Any, source: str = "<model>") -> HrnnModel:
    """Validate a decoded model file; HrnnModelError ``"<source>: <field>: <why>"``.

    Every number must be a JSON number (``"300"`` or ``true`` is not one), every array a list
    of numbers, and the weights must satisfy eq (18) to within [SUM_W2_MIN, SUM_W2_MAX].
    """

    def bad(key: str, why: str) -> HrnnModelError:
        return HrnnModelError(f"{source}: {key}: {why}")

    def need(key: str, mapping: Any = None, where: str = "") -> Any:
        m = data if mapping is None else mapping
        if key not in m:
            raise HrnnModelError(f"{source}: missing key '{where}{key}'")
        return m[key]

    def number(value: Any, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad(key, f"expected a number, got {_describe(value)}")
        try:
            return float(value)
        except OverflowError:
            raise bad(key, "number too large") from None

    def number_array(value: Any, key: str) -> FloatArray:
        if not isinstance(value, list):
            raise bad(key, f"expected a list of numbers, got {_describe(value)}")
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise bad(f"{key}[{i}]", f"expected a number, got {_describe(v)}")
        try:
            return np.asarray(value, dtype=float)
        except OverflowError:
            raise bad(key, "number too large") from None

    if not isinstance(data, dict) or data.get("format") != FORMAT_NAME:
        raise HrnnModelError(f"{source}: not an smactl HRNN model file (format != '{FORMAT_NAME}')")
    version = need("version")
    if isinstance(version, bool) or version != FORMAT_VERSION:
        raise HrnnModelError(
            f"{source}: version: unsupported model version {version!r}"
            f" (this smactl reads {FORMAT_VERSION})"
        )
    n_norm = need("normalisation")
    if not isinstance(n_norm, dict):
        raise bad("normalisation", f"expected an object, got {_describe(n_norm)}")
    norm_values = [
        number(need(k, n_norm, "normalisation."), f"normalisation.{k}")
        for k in ("temp_min_c", "temp_max_c", "angle_min_deg", "angle_max_deg")
    ]
    arrays = {k: number_array(need(k), k) for k in ("t_forward", "t_reverse", "weights_sq")}
    chi = number(need("chi"), "chi")
    if chi > MAX_CHI:
        raise bad("chi", f"must be <= {MAX_CHI:g}, got {chi:g}")
    training = data.get("training", {})
    if not isinstance(training, dict):
        raise bad("training", f"expected an object, got {_describe(training)}")
    try:
        norm = Normalisation(*norm_values)
        model = HrnnModel(arrays["t_forward"], arrays["t_reverse"], arrays["weights_sq"], norm,
                          chi, dict(training))
    except HrnnModelError as exc:
        raise HrnnModelError(f"{source}: {exc}") from None
    if "n_neurons" in data and (isinstance(data["n_neurons"], bool)
                                or data["n_neurons"] != model.n_neurons):
        raise HrnnModelError(
            f"{source}: n_neurons: says {data['n_neurons']!r} but the arrays hold "
            f"{model.n_neurons}"
        )
    total = model.constraint_sum
    if total == 0.0:
        raise bad("weights_sq", "all weights are zero (the model's angle is the same at every "
                                "temperature)")
    if not SUM_W2_MIN <= total <= SUM_W2_MAX:
        raise bad("weights_sq", f"sum of w² is {total:.4g}; eq (18) asks 1 (a model file must "
                                f"lie within [{SUM_W2_MIN:g}, {SUM_W2_MAX:g}])")
    return model


def _describe(value: Any) -> str:
    text = repr(value)
    text = text if len(text) <= 40 else text[:40] + "..."
    return "null" if value is None else f"{type(value).__name__} {text}"


def save(model: HrnnModel, path: str | pathlib.Path) -> None:
    p = pathlib.Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(to_dict(model), indent=1))
    tmp.replace(p)


def load(path: str | pathlib.Path) -> HrnnModel:
    """Read and validate a model file (:func:`from_dict`); HrnnModelError naming the file.

    The file must be UTF-8 JSON with no key twice in one object (``json`` keeps the last one
    silently, so a hand edit could be overridden unseen).
    """
    p = pathlib.Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise HrnnModelError(f"{p}: HRNN model file not found") from None
    except (OSError, ValueError) as exc:
        raise HrnnModelError(f"{p}: cannot read the HRNN model file: {exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise HrnnModelError(f"{p}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                             f"{exc.start}, line {line})") from None
    try:
        data = json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise HrnnModelError(f"{p}: not valid JSON ({exc})") from None
    except _DuplicateKeyError as exc:
        raise HrnnModelError(f"{p}: {exc.args[0]}: duplicate key in one JSON object") from None
    except RecursionError:
        raise HrnnModelError(f"{p}: not valid JSON (nested too deeply)") from None
    return from_dict(data, str(p))


class _DuplicateKeyError(Exception):
    pass


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKeyError(k)
        out[k] = v
    return out
