"""HRNN training, paper eq 19-21, two ways.

- ``method="lm"``: Levenberg–Marquardt on the weights w (the paper's way: MATLAB lsqnonlin)
  with the analytic Jacobian (21), J_q,i = ∂e(q)/∂w_i = −2 w_i f_i(q), iterated on the Gram
  matrix FᵀF (see ``_solve_lm``); ``method="lm-scipy"`` is scipy's
  ``least_squares(method="lm")`` (MINPACK), kept to cross-check it on small networks. The
  constraint (18) is not imposed; it is reported.
- ``method="nnls"``: the activations do not depend on the weights, so θ̂ = F c is linear in
  c = w² ≥ 0. Minimising (19) over c ≥ 0 with Σ c = 1 is a convex problem with a global
  optimum, solved as a bounded linear least-squares problem with the equality (18) appended as
  a heavily weighted row.

Both report the cost (19) P = ½ Σ e² on normalised angle, as the paper does, the RMS error in
degrees and Σ w², on the training and the testing data.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import least_squares, lsq_linear

from smactl.controller.core import hrnn
from smactl.controller.core.hrnn import Dataset, FloatArray, HrnnModel, Normalisation

Method = Literal["lm", "lm-scipy", "nnls"]
CONSTRAINT_WEIGHT = 1e3  # weight of the Σc = 1 row in the NNLS problem


@dataclass(frozen=True)
class FitReport:
    method: str
    n_neurons: int
    epochs: int
    seconds: float
    train_cost_initial: float
    test_cost_initial: float
    train_cost: float
    test_cost: float
    train_rms_deg: float
    test_rms_deg: float
    constraint_sum: float

    def as_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def normalisation_for(train: Dataset, margin: float = 0.0) -> Normalisation:
    """Normalisation spanning the training data (temperature widened by ``margin`` K)."""
    return Normalisation(
        float(train.temp_c.min() - margin),
        float(train.temp_c.max() + margin),
        float(min(0.0, train.angle_deg.min())),
        float(train.angle_deg.max()),
    )


def cost(model: HrnnModel, f_mat: FloatArray, angle_norm: FloatArray) -> float:
    """Eq (19): P = ½ Σ e², e = θm − θ̂ (normalised)."""
    e = angle_norm - f_mat @ model.weights_sq
    return 0.5 * float(e @ e)


def _rms_deg(model: HrnnModel, f_mat: FloatArray, angle_deg: FloatArray) -> float:
    pred = model.norm.norm_to_angle(f_mat @ model.weights_sq)
    return float(np.sqrt(np.mean((pred - angle_deg) ** 2)))


def fit(
    model0: HrnnModel,
    train: Dataset,
    test: Dataset,
    method: Method = "nnls",
    max_epochs: int = 65,
) -> tuple[HrnnModel, FitReport]:
    """Train ``model0``'s weights on ``train``; evaluate on ``test``. Returns (model, report)."""
    t0 = time.perf_counter()
    f_train = hrnn.activations(model0, model0.norm.temp_to_norm(train.temp_c))
    f_test = hrnn.activations(model0, model0.norm.temp_to_norm(test.temp_c))
    y_train = np.asarray(model0.norm.angle_to_norm(train.angle_deg), dtype=float)
    y_test = np.asarray(model0.norm.angle_to_norm(test.angle_deg), dtype=float)
    c0_train, c0_test = cost(model0, f_train, y_train), cost(model0, f_test, y_test)

    if method == "lm":
        weights_sq, epochs = _solve_lm(model0, f_train, y_train, max_epochs)
    elif method == "lm-scipy":
        weights_sq, epochs = _solve_lm_scipy(model0, f_train, y_train, max_epochs)
    elif method == "nnls":
        weights_sq, epochs = _solve_nnls(f_train, y_train, max_epochs)
    else:
        raise ValueError(f"unknown training method {method!r} (choose 'lm', 'lm-scipy' or 'nnls')")

    seconds = time.perf_counter() - t0
    model = model0.with_weights(weights_sq)
    report = FitReport(
        method=method,
        n_neurons=model.n_neurons,
        epochs=epochs,
        seconds=seconds,
        train_cost_initial=c0_train,
        test_cost_initial=c0_test,
        train_cost=cost(model, f_train, y_train),
        test_cost=cost(model, f_test, y_test),
        train_rms_deg=_rms_deg(model, f_train, train.angle_deg),
        test_rms_deg=_rms_deg(model, f_test, test.angle_deg),
        constraint_sum=model.constraint_sum,
    )
    return model.with_weights(weights_sq, fit=report.as_dict()), report


def _solve_lm(
    model0: HrnnModel, f_mat: FloatArray, y: FloatArray, max_epochs: int, ftol: float = 1e-9
) -> tuple[FloatArray, int]:
    """Levenberg–Marquardt (Marquardt's diagonal scaling, Nielsen's damping update) on w.

    With the analytic Jacobian (21), J = −2 F diag(w), the normal-equation terms are
    JᵀJ = 4 (w wᵀ) ∘ FᵀF and Jᵀe = −2 w ∘ (Fᵀy − FᵀF w²). FᵀF and Fᵀy are formed once, so an
    epoch costs one N×N Cholesky solve instead of MINPACK's QR of the Q×N Jacobian (which took
    ~5 s an epoch for 1580 neurons here). The steps are the same as scipy's
    ``least_squares(method="lm")`` would take up to its trust-region details; ``method="lm-scipy"``
    runs that for cross-checking on small networks.
    """
    gram = f_mat.T @ f_mat
    fty = f_mat.T @ y
    yty = float(y @ y)
    w = np.sqrt(model0.weights_sq).copy()

    def cost_of(w_: FloatArray) -> float:  # eq (19) from the Gram form
        c = w_ * w_
        return 0.5 * (yty - 2.0 * float(fty @ c) + float(c @ gram @ c))

    p = cost_of(w)
    mu = 1e-3
    epochs = 0
    scale = np.full(w.shape, 1e-12)  # MINPACK-style scaling: the largest diag(JᵀJ) seen so far
    for epochs in range(1, max_epochs + 1):  # noqa: B007 (epochs is reported)
        c = w * w
        grad = -2.0 * w * (fty - gram @ c)  # Jᵀe, eq (21)
        jtj = 4.0 * np.outer(w, w) * gram
        scale = np.maximum(scale, np.diag(jtj))
        diag = scale
        improved = False
        for _ in range(30):
            try:
                damped = jtj.copy()
                damped[np.diag_indices_from(damped)] += mu * diag
                delta = -cho_solve(cho_factor(damped, overwrite_a=True), grad)
            except np.linalg.LinAlgError:
                mu *= 4.0
                continue
            w_new = w + delta
            p_new = cost_of(w_new)
            if p_new < p:
                improved = True
                rel = (p - p_new) / max(p, 1e-300)
                w, p = w_new, p_new
                mu = max(mu / 3.0, 1e-12)
                break
            mu *= 2.0
        if not improved or rel < ftol:
            break
    return w * w, epochs


def _solve_lm_scipy(
    model0: HrnnModel, f_mat: FloatArray, y: FloatArray, max_epochs: int
) -> tuple[FloatArray, int]:
    w0 = np.sqrt(model0.weights_sq)

    def residual(w: FloatArray) -> FloatArray:  # eq (20)
        return y - f_mat @ (w * w)

    def jacobian(w: FloatArray) -> FloatArray:  # eq (21)
        return f_mat * (-2.0 * w)[None, :]

    res = least_squares(
        residual, w0, jac=jacobian, method="lm", max_nfev=max_epochs, xtol=1e-10, ftol=1e-10
    )
    return res.x * res.x, int(res.njev if res.njev is not None else res.nfev)


def _solve_nnls(f_mat: FloatArray, y: FloatArray, max_iter: int) -> tuple[FloatArray, int]:
    """min ||F c − y||² over c ≥ 0 with Σc = 1 (as a weighted row).

    Reduced exactly first: with F = Q R (thin QR), ||F c − y||² = ||R c − Qᵀy||² + const, so
    the bounded solver works on N + 1 rows instead of Q + 1 (13 300 samples at 50 Hz).
    """
    n = f_mat.shape[1]
    if f_mat.shape[0] > n:
        q_mat, r_mat = np.linalg.qr(f_mat, mode="reduced")
        a_ls, b_ls = r_mat, q_mat.T @ y
    else:
        a_ls, b_ls = f_mat, y
    a = np.vstack([a_ls, np.full((1, n), CONSTRAINT_WEIGHT)])  # eq (18) as a weighted row
    b = np.concatenate([b_ls, [CONSTRAINT_WEIGHT]])
    res = lsq_linear(a, b, bounds=(0.0, np.inf), method="bvls", max_iter=max(max_iter, 10 * n))
    return np.clip(res.x, 0.0, None), int(res.nit)
