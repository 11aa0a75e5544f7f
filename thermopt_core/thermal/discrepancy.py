"""The regime-dependent error of eq. 1: a Gaussian-process model of its identification residuals over the
cycle's load, mean |q̇| included (docs/thermal.md §4, "model discrepancy").

Eq. 1 sees a cycle through I = mean Γ², V = mean q̇² only. The plant also dissipates losses ∝ mean |q̇|
(Coulomb friction, iron) and has temperature-dependent R(T), φ(T_g), κ; their misfit is systematic: a
task whose mean |q̇| is high for its V (long, slow moves, few pauses) is under-predicted by 2–3 K on J1
while a fast, paused one is over-predicted. A band that treats this misfit as random noise (the constant
or relative model error of ``uncertainty.py``) is too narrow in one regime and too wide in the other.

Here point i's residual r = ΔT_meas − ΔT̂ (eq. 1's in-sample fit) of each identification run is regressed
on the features of point i's casing joints c,

    z = [sqrt(I_c), sqrt(V_c), W_c] / scale,     W = mean |q̇| (rad/s),  scale the runs' spread (f,)

with a zero-mean Gaussian process, kernel σ_f²·exp(−Σ_d (z_d − z'_d)²/(2ℓ_d²)) (one length per feature:
a feature the residual does not follow gets a long one) and noise σ_n² (σ_n ≥ the sensor σ), hyperparameters
by maximum marginal likelihood. A new cycle's true rise is then ΔT̂ + μ(z) with variance
v(z) = σ_f² − k(z)ᵀ(K + σ_n²)⁻¹k(z) + (σ_n² − σ_sensor²): near runs of the same regime the bias is
corrected and the spread is the local one; far from every run (extrapolation) μ → 0 and v → σ_f² + σ_n² −
σ_sensor², the whole residual variance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.optimize

__all__ = ["PointDiscrepancy", "discrepancy_features"]


def discrepancy_features(
    mean_sq_torque: np.ndarray,
    mean_sq_velocity: np.ndarray,
    mean_abs_velocity: np.ndarray,
    joints: np.ndarray,
) -> np.ndarray:
    """Raw features [sqrt(I_c), sqrt(V_c), W_c] of the joints ``joints`` (c,): (..., 3c) from (..., n)."""
    i = np.sqrt(np.maximum(np.asarray(mean_sq_torque, dtype=float)[..., joints], 0.0))
    v = np.sqrt(np.maximum(np.asarray(mean_sq_velocity, dtype=float)[..., joints], 0.0))
    w = np.asarray(mean_abs_velocity, dtype=float)[..., joints]
    return np.concatenate([i, v, w], axis=-1)


def _kernel(a: np.ndarray, b: np.ndarray, length: np.ndarray, signal_var: float) -> np.ndarray:
    """Squared-exponential kernel (Q, K) of rows a (Q, f), b (K, f) with lengths (f,)."""
    a, b = a / length, b / length
    d2 = np.sum(a**2, axis=1)[:, None] + np.sum(b**2, axis=1)[None, :] - 2.0 * a @ b.T
    return signal_var * np.exp(-0.5 * np.maximum(d2, 0.0))


def _neg_log_likelihood(log_params: np.ndarray, z: np.ndarray, r: np.ndarray, noise_floor: float) -> float:
    length = np.exp(log_params[:-2])
    sf, sn = np.exp(log_params[-2:])
    noise = noise_floor**2 + sn**2
    k = _kernel(z, z, length, sf**2) + noise * np.eye(z.shape[0])
    try:
        c = scipy.linalg.cho_factor(k, lower=True)
    except np.linalg.LinAlgError:
        return 1e12
    alpha = scipy.linalg.cho_solve(c, r)
    return float(0.5 * r @ alpha + np.sum(np.log(np.diag(c[0]))))


@dataclass(frozen=True)
class PointDiscrepancy:
    """One point's residual GP: casing ``joints`` (c,), training features ``z`` (K, 3c) already divided by
    ``scale`` (3c,), residuals ``r`` (K,) K, lengths ℓ (3c,) (scaled units), signal variance σ_f² and noise
    variance σ_n² (K²), the sensor σ (K) the runs were read with."""

    joints: np.ndarray
    scale: np.ndarray
    z: np.ndarray
    r: np.ndarray
    length: np.ndarray
    signal_var: float
    noise_var: float
    sigma_sensor_k: float = 0.0
    _chol: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("joints", "scale", "z", "r", "length"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        object.__setattr__(self, "joints", self.joints.astype(int))
        k = self.z.shape[0]
        if self.z.ndim != 2 or self.z.shape[1] != 3 * self.joints.size or self.r.shape != (k,):
            raise ValueError(
                f"discrepancy: z {self.z.shape} must be (K, 3c) with c = {self.joints.size} and r (K,)"
            )
        if self.scale.shape != (3 * self.joints.size,) or np.any(self.scale <= 0):
            raise ValueError(f"discrepancy.scale: expected {3 * self.joints.size} values > 0")
        if self.length.shape != self.scale.shape or not np.all(np.isfinite(self.length) & (self.length > 0)):
            raise ValueError(f"discrepancy.length: expected {self.scale.size} finite values > 0")
        if not (math.isfinite(self.noise_var) and self.noise_var > 0) or not self.signal_var >= 0:
            raise ValueError("discrepancy: noise_var must be > 0 and signal_var >= 0")
        gram = _kernel(self.z, self.z, self.length, self.signal_var) + self.noise_var * np.eye(k)
        chol = scipy.linalg.cho_factor(gram, lower=True)
        # (K + σ_n²)⁻¹ once (from its Cholesky factor): a query is then two matrix products.
        inverse = scipy.linalg.cho_solve(chol, np.eye(k))
        object.__setattr__(self, "_chol", (inverse, scipy.linalg.cho_solve(chol, self.r)))

    @classmethod
    def fit(cls, features: np.ndarray, residuals: np.ndarray, joints: np.ndarray, sigma_sensor_k: float):
        """Maximum-likelihood GP of ``residuals`` (K,) over raw ``features`` (K, 3c) (module docstring)."""
        x = np.asarray(features, dtype=float)
        r = np.asarray(residuals, dtype=float)
        scale = np.std(x, axis=0)
        scale = np.where(scale > 1e-12, scale, 1.0)
        z = x / scale
        var = float(np.var(r)) + 1e-12
        dim = z.shape[1]
        best = None
        top = math.log(20.0 * math.sqrt(dim))
        for l0 in (0.5, 1.0, 2.0):
            x0 = np.concatenate(
                [np.full(dim, math.log(l0 * math.sqrt(dim))), np.log([math.sqrt(0.5 * var)] * 2)]
            )
            res = scipy.optimize.minimize(
                _neg_log_likelihood,
                x0,
                args=(z, r, sigma_sensor_k),
                method="L-BFGS-B",
                bounds=[(math.log(0.05), top)] * dim + [(-12.0, 5.0), (-12.0, 5.0)],
            )
            if best is None or res.fun < best.fun:
                best = res
        assert best is not None
        length = np.exp(best.x[:-2])
        sf, sn = np.exp(best.x[-2:])
        noise = float(sigma_sensor_k**2 + sn**2)
        return cls(joints, scale, z, r, length, float(sf**2), noise, sigma_sensor_k)

    def predict(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean correction μ (K) and its variance v (K²) of a new cycle's true rise over eq. 1's, for raw
        ``features`` (..., 3c); shapes (...,)."""
        x = np.asarray(features, dtype=float)
        flat = (x / self.scale).reshape(-1, self.z.shape[1])
        inverse, alpha = self._chol
        ks = _kernel(flat, self.z, self.length, self.signal_var)  # (Q, K)
        mean = ks @ alpha
        var = self.signal_var - np.einsum("qk,qk->q", ks @ inverse, ks)
        var = np.maximum(var, 0.0) + max(self.noise_var - self.sigma_sensor_k**2, 0.0)
        return mean.reshape(x.shape[:-1]), var.reshape(x.shape[:-1])

    def to_dict(self) -> dict[str, Any]:
        return {
            "joints": self.joints.tolist(),
            "scale": self.scale.tolist(),
            "z": self.z.tolist(),
            "r": self.r.tolist(),
            "length": self.length.tolist(),
            "signal_var": self.signal_var,
            "noise_var": self.noise_var,
            "sigma_sensor_k": self.sigma_sensor_k,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PointDiscrepancy:
        return cls(
            np.asarray(d["joints"]),
            np.asarray(d["scale"], dtype=float),
            np.asarray(d["z"], dtype=float),
            np.asarray(d["r"], dtype=float),
            np.asarray(d["length"], dtype=float),
            float(d["signal_var"]),
            float(d["noise_var"]),
            float(d.get("sigma_sensor_k", 0.0)),
        )
