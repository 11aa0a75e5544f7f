"""Identification of the steady-state thermal model from stabilised-temperature runs (report §2.2).

A :class:`ThermalDataset` holds K runs: per run the cycle's mean squared joint torques I (K, n) in
(N·m)², mean squared joint velocities V (K, n) in (rad/s)², the ambient t_amb (K,) °C, the measured
stabilised temperatures of the m representative points (K, m) °C and the run's duration (K,) s.
For point i, whose actuator sits in casing c(i), the fit is eq. (1) restricted to that casing,

    T_i − T_amb = Σ_{j∈c(i)} A_ij I_j + Σ_{j∈c(i)} B_ij V_j + γ_i,    A, B, γ ≥ 0,

a bounded least squares per point (five unknowns for a pair), with OLS standard errors and Student-t
95 % intervals. The prediction error is cross-validated: each run is predicted by a fit without it.
The CSV/JSON formats are documented in ``docs/thermal.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.optimize
import scipy.stats

from .dataset import DATASET_SCHEMA, IdentificationError, ThermalDataset
from .discrepancy import PointDiscrepancy, discrepancy_features
from .model import RX90_CASINGS, ThermalModel, casing_mask, now_iso
from .uncertainty import PredictionUncertainty

__all__ = [
    "DATASET_SCHEMA",
    "IdentificationError",
    "IdentificationReport",
    "ParameterEstimate",
    "PointFit",
    "ThermalDataset",
    "fit_point",
    "identify",
    "prediction_uncertainty",
]


# ----- least squares -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class PointFit:
    """Bounded least squares of one point: θ (p,), covariance (p, p), residuals (K,), RSS, dof, R²."""

    theta: np.ndarray
    cov: np.ndarray
    residuals: np.ndarray
    rss: float
    dof: int
    r2: float
    at_bound: np.ndarray


def fit_point(
    x: np.ndarray, y: np.ndarray, nonnegative: bool = True, names: Sequence[str] | None = None
) -> PointFit:
    """θ = argmin ‖Xθ − y‖², θ ≥ 0 if ``nonnegative``; covariance σ²(XᵀX)⁻¹, σ² = RSS/(K − p).

    ``x`` (K, p), ``y`` (K,); ``names`` label the columns in messages. Columns are scaled to unit norm
    first: I ~ 10⁴ (N·m)² and V ~ 1 (rad/s)² differ by orders of magnitude. At an active bound the OLS
    covariance is the usual approximation.
    """
    k, p = x.shape
    names = list(names) if names is not None else [f"regressor {c + 1}" for c in range(p)]
    norms = np.linalg.norm(x, axis=0)
    if np.any(norms == 0):
        raise IdentificationError(f"design: {names[int(np.argmin(norms))]} is zero in every run")
    z = x / norms
    if np.linalg.matrix_rank(z) < p:
        raise IdentificationError(
            f"design: the {p} regressors are linearly dependent (rank {np.linalg.matrix_rank(z)}); "
            "the runs must vary every I_j and V_j independently"
        )
    if nonnegative:
        w, _ = scipy.optimize.nnls(z, y)
    else:
        w = np.linalg.lstsq(z, y, rcond=None)[0]
    theta = w / norms
    resid = y - x @ theta
    rss = float(resid @ resid)
    dof = k - p
    zinv = np.linalg.inv(z.T @ z)
    sigma2 = rss / dof if dof > 0 else math.nan
    cov = sigma2 * zinv / np.outer(norms, norms)
    tss = float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - rss / tss if tss > 0 else math.nan
    return PointFit(theta, cov, resid, rss, dof, r2, (w == 0) if nonnegative else np.zeros(p, bool))


def _design(i2: np.ndarray, v2: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Regressors [I_j (j in casing), V_j (j in casing), 1] of eq. (1) for one point, (K, 2c + 1)."""
    return np.hstack([i2[:, joints], v2[:, joints], np.ones((i2.shape[0], 1))])


def _fit_all(
    ds: ThermalDataset, mask: np.ndarray, nonnegative: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[PointFit]]:
    """A, B (m, n), γ (m,) and the per-point fits."""
    m, n = mask.shape
    A, B, g = np.zeros((m, n)), np.zeros((m, n)), np.zeros(m)
    fits = []
    for i in range(m):
        joints = np.flatnonzero(mask[i])
        names = [f"I_{j + 1}" for j in joints] + [f"V_{j + 1}" for j in joints] + ["the constant"]
        x = _design(ds.mean_sq_torque, ds.mean_sq_velocity, joints)
        try:
            fit = fit_point(x, ds.rise[:, i], nonnegative, names)
        except IdentificationError as exc:
            raise IdentificationError(f"{ds.point_names[i]}: {exc}") from None
        c = joints.size
        A[i, joints], B[i, joints], g[i] = fit.theta[:c], fit.theta[c : 2 * c], fit.theta[-1]
        fits.append(fit)
    return A, B, g, fits


@dataclass(frozen=True)
class ParameterEstimate:
    """One coefficient array (A, B (m, n) or γ (m,)) with standard errors and 95 % intervals.

    Entries outside the casing structure are exactly 0 with ``estimated`` False; ``at_bound`` marks
    estimates held at 0 by the non-negativity constraint.
    """

    value: np.ndarray
    stderr: np.ndarray
    ci95_low: np.ndarray
    ci95_high: np.ndarray
    estimated: np.ndarray
    at_bound: np.ndarray
    unit: str

    def covers(self, truth: np.ndarray) -> np.ndarray:
        """Boolean array: the interval contains ``truth`` (masked-out entries: truth must be 0)."""
        return (self.ci95_low <= truth) & (truth <= self.ci95_high)

    def to_dict(self) -> dict[str, Any]:
        return {
            "unit": self.unit,
            "value": _jsonable(self.value),
            "stderr": _jsonable(self.stderr),
            "ci95": [_jsonable(self.ci95_low), _jsonable(self.ci95_high)],
            "estimated": self.estimated.tolist(),
            "at_bound": self.at_bound.tolist(),
        }


def _jsonable(a: np.ndarray) -> Any:
    """Nested lists with NaN as None (JSON has no NaN)."""
    return [_jsonable(x) for x in a] if np.ndim(a) else (None if not np.isfinite(a) else float(a))


@dataclass(frozen=True)
class IdentificationReport:
    """Everything report §2.2 asks of an identification (shapes: K runs, m points, n joints).

    ``heldout_error`` (K, m) K is the cross-validated prediction error of the rise ΔT of every run,
    ``heldout_rel_error`` the same relative to the measured rise; ``fit_residuals`` (K, m) K are
    in-sample. ``mean_rel_error``/``max_rel_error`` pool the held-out relative errors of every run and
    point. Together with I and V they are the data of the report's Figure 1.
    """

    model: ThermalModel
    A: ParameterEstimate
    B: ParameterEstimate
    gamma: ParameterEstimate
    r2: np.ndarray
    sigma_k: np.ndarray
    dof: int
    dataset: ThermalDataset
    fit_residuals: np.ndarray
    heldout_error: np.ndarray | None
    heldout_rel_error: np.ndarray | None
    heldout_method: str

    @property
    def n_runs(self) -> int:
        return self.dataset.n_runs

    @property
    def mean_rel_error(self) -> float | None:
        return None if self.heldout_rel_error is None else float(np.mean(np.abs(self.heldout_rel_error)))

    @property
    def max_rel_error(self) -> float | None:
        return None if self.heldout_rel_error is None else float(np.max(np.abs(self.heldout_rel_error)))

    def band_near_limit(self, confidence: float = 0.95) -> dict[str, Any] | None:
        """The prediction band per point at its typical near-limit load: the run whose predicted temperature
        at that point is nearest T_max (°C, the run's ambient). None without a band."""
        model, ds = self.model, self.dataset
        if not model.has_uncertainty:
            return None
        pred = ds.t_amb_c[:, None] + model.rise(ds.mean_sq_torque, ds.mean_sq_velocity)
        runs = np.argmin(np.abs(pred - model.t_max_c), axis=0)
        i2, v2 = ds.mean_sq_torque[runs], ds.mean_sq_velocity[runs]
        idx = np.arange(model.n_points)
        std = model.rise_std(i2, v2)[idx, idx]
        k = model.quantile_factor(confidence)
        u = model.uncertainty
        assert u is not None
        w = None if ds.mean_abs_velocity is None else ds.mean_abs_velocity[runs]
        # The bound's offset over the prediction does not depend on the ambient. The band of the
        # runs themselves: the extrapolation allowance above the hottest run is not the band's.
        band = model.predict_upper(i2, v2, confidence, w, band_only=True)
        upper = pred[runs] + band - model.predict(i2, v2)
        return {
            "confidence": confidence,
            "one_sided_factor": k.tolist(),
            "run": ds.run[runs].tolist(),
            "t_amb_c": ds.t_amb_c[runs].tolist(),
            "predicted_c": pred[runs, idx].tolist(),
            "sigma_k": std.tolist(),
            "upper_c": upper[idx, idx].tolist(),
            # The discrepancy term's bound against the plain predicted + k·σ (K; < 0 where the runs show
            # eq. 1 over-predicting that regime, > 0 where it under-predicts).
            "discrepancy_shift_k": (upper[idx, idx] - pred[runs, idx] - k * std).tolist(),
            "model_error_k": u.model_error_k(pred[runs, idx] - ds.t_amb_c[runs]).tolist(),
            "residual_sigma_k": u.sigma_residual_k.tolist(),
            "sensor_sigma_k": u.sigma_sensor_k,
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: parameters with ci95, r2, held-out errors, residuals per run, the band."""
        ds = self.dataset
        rel = self.heldout_rel_error
        return {
            "prediction_band_near_limit": self.band_near_limit(),
            "runs": ds.n_runs,
            "points": list(ds.point_names),
            "parameters": {"A": self.A.to_dict(), "B": self.B.to_dict(), "gamma": self.gamma.to_dict()},
            "r2": _jsonable(self.r2),
            "sigma_k": _jsonable(self.sigma_k),
            "dof": self.dof,
            "heldout": self.heldout_method,
            "target": "rise T_meas − T_amb (K)",
            "mean_rel_error": self.mean_rel_error,
            "max_rel_error": self.max_rel_error,
            "mean_rel_error_per_point": None if rel is None else np.mean(np.abs(rel), axis=0).tolist(),
            "residuals": {
                "run": ds.run.tolist(),
                "I": ds.mean_sq_torque.tolist(),
                "V": ds.mean_sq_velocity.tolist(),
                "measured_rise_k": ds.rise.tolist(),
                "fit_residual_k": self.fit_residuals.tolist(),
                "heldout_error_k": None if self.heldout_error is None else self.heldout_error.tolist(),
                "heldout_rel_error": None if rel is None else rel.tolist(),
            },
            "model": self.model.to_dict(),
        }


def relative_model_error(
    fitted: np.ndarray, resid: np.ndarray, sigma_sensor_k: float, dof: int
) -> tuple[float, float]:
    """(s₀, ρ) of s(x)² = s₀² + ρ²·ΔT̂(x)² (uncertainty.py): non-negative least squares of E[r_k²] =
    σ_s² + s₀² + ρ²ΔT̂_k² over the runs, × K/dof (the residuals' lost degrees of freedom)."""
    x = np.column_stack([np.ones_like(fitted), fitted**2])
    scale = np.linalg.norm(x, axis=0)
    w, _ = scipy.optimize.nnls(x / scale, resid**2 * resid.size / dof)
    s0_2, rho2 = w / scale
    return math.sqrt(max(s0_2 - sigma_sensor_k**2, 0.0)), math.sqrt(rho2)


def prediction_uncertainty(
    fits: list[PointFit],
    mask: np.ndarray,
    sigma_sensor_k: float = 0.0,
    rises: np.ndarray | None = None,
    dataset: ThermalDataset | None = None,
) -> PredictionUncertainty | None:
    """The band's data: each point's θ covariance placed in the full [A_i·, B_i·, γ_i] layout (zeros outside
    its casing), residual σ and dof; with the measured ``rises`` (K, m) also the relative model error; with a
    ``dataset`` that has the runs' mean |q̇|, the residuals' discrepancy GP per point (discrepancy.py).
    None when a fit has no residual degree of freedom."""
    m, n = mask.shape
    if any(f.dof < 1 for f in fits):
        return None
    cov = np.zeros((m, 2 * n + 1, 2 * n + 1))
    for i, fit in enumerate(fits):
        joints = np.flatnonzero(mask[i])
        idx = np.concatenate([joints, n + joints, [2 * n]])
        cov[i][np.ix_(idx, idx)] = fit.cov
    sigma = np.array([math.sqrt(f.rss / f.dof) for f in fits])
    disc = None
    if dataset is not None and dataset.mean_abs_velocity is not None:
        disc = tuple(
            PointDiscrepancy.fit(
                discrepancy_features(
                    dataset.mean_sq_torque, dataset.mean_sq_velocity, dataset.mean_abs_velocity, j
                ),
                fit.residuals,
                j,
                sigma_sensor_k,
            )
            for fit, j in ((f, np.flatnonzero(mask[i])) for i, f in enumerate(fits))
        )
    rel = base = None
    if rises is not None:
        pairs = np.array(
            [
                relative_model_error(rises[:, i] - f.residuals, f.residuals, sigma_sensor_k, f.dof)
                for i, f in enumerate(fits)
            ]
        )
        base, rel = pairs[:, 0], pairs[:, 1]
    return PredictionUncertainty(cov, sigma, np.array([f.dof for f in fits]), sigma_sensor_k, rel, base, disc)


def _folds(k: int, p: int, n_folds: int, rng: np.random.Generator) -> list[np.ndarray] | None:
    """Seeded k-fold split whose training sets keep at least p runs; leave-one-out when folds > K."""
    if k <= p or n_folds < 2:
        return None
    n_folds = min(n_folds, k)
    while n_folds < k and k - math.ceil(k / n_folds) < p:
        n_folds += 1
    return np.array_split(rng.permutation(k), n_folds)


def _estimates(
    A: np.ndarray, B: np.ndarray, g: np.ndarray, fits: list[PointFit], mask: np.ndarray
) -> dict[str, ParameterEstimate]:
    """Standard errors and Student-t 95 % intervals (K − p dof) of A, B, γ from the per-point fits."""
    m, n = mask.shape
    se = {"A": np.zeros((m, n)), "B": np.zeros((m, n)), "gamma": np.zeros(m)}
    bound = {"A": np.zeros((m, n), bool), "B": np.zeros((m, n), bool), "gamma": np.zeros(m, bool)}
    half = {"A": np.zeros((m, n)), "B": np.zeros((m, n)), "gamma": np.zeros(m)}
    for i, fit in enumerate(fits):
        joints = np.flatnonzero(mask[i])
        c = joints.size
        s = np.sqrt(np.diag(fit.cov)) if fit.dof > 0 else np.full(fit.theta.size, math.nan)
        tq = scipy.stats.t.ppf(0.975, fit.dof) if fit.dof > 0 else math.nan
        for name, sl in (("A", slice(0, c)), ("B", slice(c, 2 * c))):
            se[name][i, joints], half[name][i, joints] = s[sl], tq * s[sl]
            bound[name][i, joints] = fit.at_bound[sl]
        se["gamma"][i], half["gamma"][i], bound["gamma"][i] = s[-1], tq * s[-1], fit.at_bound[-1]
    units = {"A": "K/(N·m)^2", "B": "K/(rad/s)^2", "gamma": "K"}
    values = {"A": A, "B": B, "gamma": g}
    estimated = {"A": mask, "B": mask, "gamma": np.ones(m, bool)}
    return {
        k: ParameterEstimate(
            values[k], se[k], values[k] - half[k], values[k] + half[k], estimated[k], bound[k], units[k]
        )
        for k in values
    }


def check_identifiable(
    dataset: ThermalDataset, casings: tuple[tuple[int, ...], ...] = RX90_CASINGS
) -> np.ndarray:
    """The casing mask (m, n) if ``dataset`` can be fitted (enough runs, positive rises), else
    :class:`IdentificationError` naming the reason; checked at import as well as before a fit."""
    mask = casing_mask(dataset.n_points, dataset.n_joints, casings)
    p_max = int(mask.sum(axis=1).max()) * 2 + 1
    if dataset.n_runs < p_max:
        raise IdentificationError(
            f"need at least {p_max} runs to fit {p_max} parameters per point, got {dataset.n_runs}"
        )
    if np.any(dataset.rise <= 0):
        r, i = np.argwhere(dataset.rise <= 0)[0]
        raise IdentificationError(
            f"run {dataset.run[r]}: T_{i + 1} = {dataset.t_meas_c[r, i]:g} °C is not above the ambient "
            f"{dataset.t_amb_c[r]:g} °C; a stabilised rise must be positive"
        )
    return mask


def identify(
    dataset: ThermalDataset,
    casings: tuple[tuple[int, ...], ...] = RX90_CASINGS,
    folds: int = 5,
    seed: int = 0,
    t_max_c: float | np.ndarray | None = None,
    t_amb_c: float = 25.0,
    provenance: dict[str, Any] | None = None,
    nonnegative: bool = True,
    sensor_noise_k: float | None = None,
    model_error: str = "relative",
    discrepancy: bool = True,
) -> IdentificationReport:
    """Fit A, B, γ of eq. (1) per point with non-negativity, intervals and k-fold held-out errors.

    ``t_max_c``: the limit written into the model (default: the calibrated Rx90 limit of
    ``thermopt_core.thermal.defaults``); ``t_amb_c`` the model's nominal ambient. ``sensor_noise_k``: the
    σ (K) of the sensor that read the runs (default: the dataset's ``metadata["sensor_noise_k"]``, else 0),
    taken out of the residual σ in the model's prediction band (``thermopt_core/thermal/uncertainty.py``),
    whose model-error term is ``model_error`` "relative" (∝ the predicted rise) or "constant"; with
    ``discrepancy`` and the runs' mean |q̇| in the dataset, the band also carries the residuals' GP over the
    load (discrepancy.py: the bound follows a regime eq. 1 under-predicts).
    """
    if model_error not in ("relative", "constant"):
        raise IdentificationError(f"model_error: expected 'relative' or 'constant', got {model_error!r}")
    if sensor_noise_k is None:
        sensor_noise_k = float(dataset.metadata.get("sensor_noise_k", 0.0) or 0.0)
    if not (math.isfinite(sensor_noise_k) and sensor_noise_k >= 0):
        raise IdentificationError(f"sensor_noise_k: must be a finite σ >= 0 K, got {sensor_noise_k}")
    mask = check_identifiable(dataset, casings)
    p_max = int(mask.sum(axis=1).max()) * 2 + 1
    A, B, g, fits = _fit_all(dataset, mask, nonnegative)
    params = _estimates(A, B, g, fits, mask)
    m = mask.shape[0]

    rng = np.random.default_rng(seed)
    split = _folds(dataset.n_runs, p_max, folds, rng)
    heldout = rel = None
    method = "none (too few runs)"
    if split is not None:
        heldout = np.zeros((dataset.n_runs, m))
        for test in split:
            train = np.setdiff1d(np.arange(dataset.n_runs), test)
            a_f, b_f, g_f, _ = _fit_all(dataset.subset(train), mask, nonnegative)
            pred = dataset.mean_sq_torque[test] @ a_f.T + dataset.mean_sq_velocity[test] @ b_f.T + g_f
            heldout[test] = pred - dataset.rise[test]
        rel = heldout / dataset.rise
        method = f"{len(split)}-fold cross-validation (seed {seed}): each run predicted by a fit without it"

    if t_max_c is None:
        from .defaults import T_MAX_C

        t_max_c = T_MAX_C
    prov = {
        "dataset": dataset.metadata.get("source", "measured"),
        "runs": dataset.n_runs,
        "date": now_iso(),
        "method": "per-point non-negative least squares of eq. (1) on the casing's joints",
        # how far the runs went: a limit far above them would extrapolate the model
        "identified_max_c": np.round(t_amb_c + np.max(dataset.rise, axis=0), 2).tolist(),
        # the fit's R² per point, carried by the model file: a poor fit stays visible on its export
        "fit_r2": [round(float(f.r2), 6) if math.isfinite(f.r2) else None for f in fits],
    } | (provenance or {})
    model = ThermalModel(
        A,
        B,
        g,
        t_amb_c=t_amb_c,
        t_max_c=t_max_c,
        point_names=dataset.point_names,
        provenance=prov,
        uncertainty=prediction_uncertainty(
            fits,
            mask,
            sensor_noise_k,
            dataset.rise if model_error == "relative" else None,
            dataset if discrepancy else None,
        ),
    )
    resid = np.column_stack([f.residuals for f in fits])
    return IdentificationReport(
        model=model,
        A=params["A"],
        B=params["B"],
        gamma=params["gamma"],
        r2=np.array([f.r2 for f in fits]),
        sigma_k=np.array([math.sqrt(f.rss / f.dof) if f.dof > 0 else math.nan for f in fits]),
        dof=min(f.dof for f in fits),
        dataset=dataset,
        fit_residuals=resid,
        heldout_error=heldout,
        heldout_rel_error=rel,
        heldout_method=method,
    )
