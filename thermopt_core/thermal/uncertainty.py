"""The prediction band of the steady-state thermal model (eq. 1): how far a predicted stabilised rise can be
trusted, from the identification's least-squares fit (docs/thermal.md §4, "prediction band").

Point i's prediction for a cycle with mean squares I, V (n,) is ΔT̂_i = xᵀθ̂_i with x = [I, V, 1] (2n + 1,)
and θ_i = [A_i1..A_in, B_i1..B_in, γ_i]. Its error against the plant's TRUE stabilised rise of a new cycle
has two parts,

    var_i(x) = xᵀ Σ_i x  +  s_i(x)²,

Σ_i (2n + 1, 2n + 1) the parameter covariance σ̂_i²(XᵀX)⁻¹ of the fit (entries outside point i's casing 0)
and s_i the model error: what the residuals of the identification runs hold beyond the sensor noise (a
new cycle's true temperature carries no sensor noise, but the model's own misfit — the plant's
non-linearities — is as present in a new cycle as in the runs). Two forms:

* ``relative`` (``rel_model_error`` ρ_i set): s_i(x)² = b_i² + ρ_i²·ΔT̂_i(x)², fitted to the squared residuals
  E[r_k²] = σ_sensor² + b_i² + ρ_i²ΔT̂_k² of the runs: the misfit grows with the rise (docs/thermal.md);
* ``constant``: s_i² = max(σ̂_i² − σ_sensor², 0), the textbook prediction interval when σ_sensor = 0.

The one-sided multiplier is Student's t with the fit's K − p degrees of freedom.

Both forms treat the misfit as random; it is not: it follows the cycle's mean |q̇| (Coulomb and iron losses),
which eq. 1 cannot see. With the runs' mean |q̇| known, ``discrepancy`` holds one Gaussian process per point
over the residuals (``discrepancy.py``) and the bound given a cycle's mean |q̇| W is, by
``discrepancy_combine``,

    "gp" (default):  upper = ΔT̂ + μ(z) + k·sqrt(xᵀΣ_i x + v(z))
    "max":           upper = ΔT̂ + max(k·σ(x),  μ(z) + k·sqrt(xᵀΣ_i x + v(z)))

"gp": the bias the runs show in the cycle's regime is corrected (up where eq. 1 under-predicts, down where
it over-predicts) and the spread is the local one; far from every run μ → 0 and v → the whole residual
variance. Measured (benchmarks/band_regimes.py, BENCHMARKS.md): 95 % bounds held the truth in 97.7 % of 383
task cycles and 99.1 % of 340 excitation cycles over 8 identification seeds, at a quarter of the plain
band's width. "max" never lies below the plain band (wider, for a user who wants that). Without W, or
for a model whose runs had no mean |q̇|, the plain band.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.stats

from .discrepancy import PointDiscrepancy, discrepancy_features

__all__ = ["PredictionUncertainty", "UncertaintyError", "check_confidence"]


class UncertaintyError(ValueError):
    """Invalid prediction-band data or confidence; the message names the field."""


def check_confidence(confidence: Any) -> float:
    """``confidence`` as a float in [0, 1); refuses anything else naming the field."""
    if isinstance(confidence, bool) or not isinstance(confidence, int | float | np.floating | np.integer):
        raise UncertaintyError(f"confidence: expected a number in [0, 1), got {confidence!r}")
    c = float(confidence)
    if not (math.isfinite(c) and 0.0 <= c < 1.0):
        raise UncertaintyError(f"confidence: must lie in [0, 1), got {confidence!r}")
    return c


@functools.lru_cache(maxsize=256)
def _t_quantile(q: float, dof: tuple[int, ...]) -> tuple[float, ...]:
    """Student-t quantiles at probability q for each dof (memoised: ppf costs ~50 µs, called per cycle)."""
    return tuple(float(x) for x in scipy.stats.t.ppf(q, np.asarray(dof)))


@dataclass(frozen=True)
class PredictionUncertainty:
    """Per point: parameter covariance ``cov`` (m, 2n + 1, 2n + 1) over [A_i·, B_i·, γ_i] (units of A, B, γ
    squared), the fit's residual σ ``sigma_residual_k`` (m,) K, degrees of freedom ``dof`` (m,), and the
    sensor noise σ ``sigma_sensor_k`` (K) the identification runs were read with (0 if unknown: the whole
    residual then counts as model error, the conservative choice). ``rel_model_error`` (m,): ρ of the
    relative model-error form and ``base_model_error_k`` (m,) its b (K) (module docstring); None for the
    constant form."""

    cov: np.ndarray
    sigma_residual_k: np.ndarray
    dof: np.ndarray
    sigma_sensor_k: float = 0.0
    rel_model_error: np.ndarray | None = None
    base_model_error_k: np.ndarray | None = None
    discrepancy: tuple[PointDiscrepancy, ...] | None = None
    discrepancy_combine: str = "gp"

    def __post_init__(self) -> None:
        cov = np.asarray(self.cov, dtype=float)
        if cov.ndim != 3 or cov.shape[1] != cov.shape[2] or cov.shape[1] % 2 != 1:
            raise UncertaintyError(f"uncertainty.cov: expected (m, 2n + 1, 2n + 1), got shape {cov.shape}")
        m = cov.shape[0]
        if not np.all(np.isfinite(cov)):
            raise UncertaintyError("uncertainty.cov: values must be finite")
        if not np.allclose(cov, np.swapaxes(cov, 1, 2), rtol=1e-9, atol=0.0):
            raise UncertaintyError("uncertainty.cov: each point's covariance must be symmetric")
        if np.any(np.diagonal(cov, axis1=1, axis2=2) < 0):
            raise UncertaintyError("uncertainty.cov: variances (the diagonal) must be >= 0")
        sig = np.asarray(self.sigma_residual_k, dtype=float).reshape(-1)
        if sig.shape != (m,) or not np.all(np.isfinite(sig)) or np.any(sig < 0):
            raise UncertaintyError(f"uncertainty.sigma_residual_k: expected {m} finite values >= 0")
        dof = np.asarray(self.dof, dtype=float).reshape(-1)
        if dof.shape != (m,) or np.any(dof < 1) or np.any(dof != np.round(dof)):
            raise UncertaintyError(f"uncertainty.dof: expected {m} integers >= 1, got {self.dof!r}")
        s = float(self.sigma_sensor_k)
        if not (math.isfinite(s) and s >= 0):
            raise UncertaintyError(f"uncertainty.sigma_sensor_k: must be a finite value >= 0 K, got {s}")
        if self.rel_model_error is not None:
            rel = np.asarray(self.rel_model_error, dtype=float).reshape(-1)
            if rel.shape != (m,) or not np.all(np.isfinite(rel)) or np.any(rel < 0):
                raise UncertaintyError(f"uncertainty.rel_model_error: expected {m} finite values >= 0")
            object.__setattr__(self, "rel_model_error", rel)
            base = np.zeros(m) if self.base_model_error_k is None else self.base_model_error_k
            base = np.asarray(base, dtype=float).reshape(-1)
            if base.shape != (m,) or not np.all(np.isfinite(base)) or np.any(base < 0):
                raise UncertaintyError(f"uncertainty.base_model_error_k: expected {m} finite values >= 0")
            object.__setattr__(self, "base_model_error_k", base)
        if self.discrepancy is not None:
            disc = tuple(self.discrepancy)
            if len(disc) != m or not all(isinstance(d, PointDiscrepancy) for d in disc):
                raise UncertaintyError(f"uncertainty.discrepancy: expected {m} per-point discrepancy models")
            object.__setattr__(self, "discrepancy", disc)
        if self.discrepancy_combine not in ("gp", "max"):
            raise UncertaintyError(
                f"uncertainty.discrepancy_combine: expected 'gp' or 'max', got {self.discrepancy_combine!r}"
            )
        object.__setattr__(self, "cov", cov)
        object.__setattr__(self, "sigma_residual_k", sig)
        object.__setattr__(self, "dof", dof.astype(int))
        object.__setattr__(self, "sigma_sensor_k", s)

    @property
    def n_points(self) -> int:
        return self.cov.shape[0]

    @property
    def n_joints(self) -> int:
        return (self.cov.shape[1] - 1) // 2

    @property
    def sigma_model_k(self) -> np.ndarray:
        """Constant-form model-error σ sqrt(max(σ̂_i² − σ_sensor², 0)) (K), (m,)."""
        return np.sqrt(np.maximum(self.sigma_residual_k**2 - self.sigma_sensor_k**2, 0.0))

    def model_error_k(self, rise: np.ndarray) -> np.ndarray:
        """s_i (K) for predicted rises ``rise`` (m,) or (K, m), same shape (module docstring)."""
        rise = np.asarray(rise, dtype=float)
        if self.rel_model_error is None:
            return np.broadcast_to(self.sigma_model_k, rise.shape)
        return np.sqrt(self.base_model_error_k**2 + (self.rel_model_error * rise) ** 2)

    def rise_std(
        self, mean_sq_torque: np.ndarray, mean_sq_velocity: np.ndarray, rise: np.ndarray
    ) -> np.ndarray:
        """σ (K) of the predicted stabilised ``rise`` (m,)/(K, m): sqrt(xᵀΣ_i x + s_i²), I, V (n,)/(K, n)."""
        i = np.asarray(mean_sq_torque, dtype=float)
        v = np.asarray(mean_sq_velocity, dtype=float)
        x = np.concatenate([i, v, np.ones(i.shape[:-1] + (1,))], axis=-1)  # (..., 2n + 1)
        param_var = np.einsum("...p,mpq,...q->...m", x, self.cov, x)
        return np.sqrt(np.maximum(param_var, 0.0) + self.model_error_k(rise) ** 2)

    def upper_offset(
        self,
        mean_sq_torque: np.ndarray,
        mean_sq_velocity: np.ndarray,
        mean_abs_velocity: np.ndarray | None,
        rise: np.ndarray,
        k: np.ndarray,
    ) -> np.ndarray:
        """Bound minus prediction (K), (m,)/(K, m), at one-sided multipliers ``k`` (m,): k·σ, or with the
        discrepancy (the model has one and ``mean_abs_velocity`` W (n,)/(K, n) is given) its
        μ + k·sqrt(xᵀΣx + v), alone or at least k·σ by ``discrepancy_combine`` (module docstring)."""
        if self.discrepancy is None or mean_abs_velocity is None:
            return k * self.rise_std(mean_sq_torque, mean_sq_velocity, rise)
        gp = self.discrepancy_offset(mean_sq_torque, mean_sq_velocity, mean_abs_velocity, k)
        if self.discrepancy_combine == "gp":
            return gp
        return np.maximum(k * self.rise_std(mean_sq_torque, mean_sq_velocity, rise), gp)

    def discrepancy_offset(
        self,
        mean_sq_torque: np.ndarray,
        mean_sq_velocity: np.ndarray,
        mean_abs_velocity: np.ndarray,
        k: np.ndarray,
    ) -> np.ndarray:
        """The discrepancy GP's own bound over the prediction, μ + k·sqrt(xᵀΣx + v) (K), (m,)/(K, m)."""
        if self.discrepancy is None:
            raise UncertaintyError("uncertainty.discrepancy: this model has none (its runs had no mean |q̇|)")
        i = np.asarray(mean_sq_torque, dtype=float)
        v = np.asarray(mean_sq_velocity, dtype=float)
        w = np.asarray(mean_abs_velocity, dtype=float)
        if w.shape != i.shape:
            raise UncertaintyError(f"mean_abs_velocity: shape {w.shape}, expected {i.shape} like I")
        x = np.concatenate([i, v, np.ones(i.shape[:-1] + (1,))], axis=-1)
        param_var = np.maximum(np.einsum("...p,mpq,...q->...m", x, self.cov, x), 0.0)
        mu = np.empty_like(param_var)
        var = np.empty_like(param_var)
        for p, d in enumerate(self.discrepancy):
            mu[..., p], var[..., p] = d.predict(discrepancy_features(i, v, w, d.joints))
        return mu + k * np.sqrt(param_var + var)

    def one_sided(self, confidence: float) -> np.ndarray:
        """Multiplier k_i with P(true rise ≤ prediction + k_i·σ_i) = ``confidence`` (Student t, dof), (m,).

        The point estimate is the median, so a confidence ≤ 0.5 gives 0 (no band: the report's estimate).
        """
        c = check_confidence(confidence)
        if c <= 0.5:
            return np.zeros(self.n_points)
        return np.array(_t_quantile(c, tuple(self.dof.tolist())))

    def two_sided(self, confidence: float) -> np.ndarray:
        """Multiplier k_i of the central interval prediction ± k_i·σ_i holding ``confidence``, (m,)."""
        c = check_confidence(confidence)
        if c == 0.0:
            return np.zeros(self.n_points)
        return np.array(_t_quantile(0.5 + c / 2, tuple(self.dof.tolist())))

    def to_dict(self) -> dict[str, Any]:
        return {
            "layout": "per point: [A_i1..A_in, B_i1..B_in, gamma_i]",
            "cov": self.cov.tolist(),
            "sigma_residual_k": self.sigma_residual_k.tolist(),
            "sigma_sensor_k": self.sigma_sensor_k,
            "dof": self.dof.tolist(),
            "model_error": "constant" if self.rel_model_error is None else "relative",
            "rel_model_error": None if self.rel_model_error is None else self.rel_model_error.tolist(),
            "base_model_error_k": None
            if self.base_model_error_k is None
            else self.base_model_error_k.tolist(),
            "discrepancy": None if self.discrepancy is None else [d.to_dict() for d in self.discrepancy],
            "discrepancy_combine": self.discrepancy_combine,
        }

    @classmethod
    def from_dict(cls, d: Any) -> PredictionUncertainty:
        if not isinstance(d, dict):
            raise UncertaintyError("uncertainty: expected a JSON object")
        for key in ("cov", "sigma_residual_k", "dof"):
            if key not in d:
                raise UncertaintyError(f"uncertainty.{key}: missing")
        try:
            return cls(
                cov=np.asarray(d["cov"], dtype=float),
                sigma_residual_k=np.asarray(d["sigma_residual_k"], dtype=float),
                dof=np.asarray(d["dof"], dtype=float),
                sigma_sensor_k=float(d.get("sigma_sensor_k", 0.0)),
                rel_model_error=None
                if d.get("rel_model_error") is None
                else np.asarray(d["rel_model_error"], dtype=float),
                base_model_error_k=None
                if d.get("base_model_error_k") is None
                else np.asarray(d["base_model_error_k"], dtype=float),
                discrepancy=None
                if d.get("discrepancy") is None
                else tuple(PointDiscrepancy.from_dict(x) for x in d["discrepancy"]),
                discrepancy_combine=str(d.get("discrepancy_combine", "gp")),
            )
        except (TypeError, ValueError, KeyError) as exc:
            if isinstance(exc, UncertaintyError):
                raise
            raise UncertaintyError(f"uncertainty: not numeric arrays of the right shape ({exc})") from None
