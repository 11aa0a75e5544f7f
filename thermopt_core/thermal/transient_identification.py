"""Identification of the transient model (:mod:`.transient`) from the identification runs' temperature traces.

Each run r repeats one cycle from cold at constant ambient; its rise at point i is modelled as
θ_ri(t) = Σ_k b_rik·(1 − e^{−t/τ_ik}), linear in the per-run amplitudes b for fixed τ. The τ_i (K,) shared by
every run are found by variable projection (the b eliminated by least squares,
``scipy.optimize.least_squares`` on log τ), their covariance is the Gauss–Newton one of the full problem,
σ²·(J_τᵀ P⊥ J_τ)⁻¹ with P⊥ projecting
out the b columns run by run. The weights a_ik are the rise-weighted mean share of each mode.
Shapes: S samples, R runs, m points, K modes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from .experiments import ExperimentResult
from .plant import ThermalPlant
from .transient import TransientError, TransientModel

__all__ = [
    "TemperatureTraces",
    "TransientFit",
    "fit_point_transient",
    "fit_share_coef",
    "run_sources",
    "identify_transient",
    "select_modes",
    "simulate_traces",
]

Z95 = 1.959964


@dataclass(frozen=True)
class TemperatureTraces:
    """Rise above ambient of R runs on one time grid: ``t_s`` (S,) s, ``rise_k`` (R, S, m) K (noisy as read),
    ``true_rise_k`` (R, S, m) noiseless (simulation only, else None)."""

    t_s: np.ndarray
    rise_k: np.ndarray
    true_rise_k: np.ndarray | None
    point_names: tuple[str, ...]
    noise_k: float

    def subset(self, runs: Sequence[int] | np.ndarray) -> TemperatureTraces:
        idx = np.asarray(runs, dtype=int)
        true = None if self.true_rise_k is None else self.true_rise_k[idx]
        return TemperatureTraces(self.t_s, self.rise_k[idx], true, self.point_names, self.noise_k)


def simulate_traces(
    result: ExperimentResult,
    plant: ThermalPlant,
    sample_s: float = 60.0,
    duration_s: float | None = None,
    noise_k: float | None = None,
    seed: int = 0,
) -> TemperatureTraces:
    """The campaign's runs on ``plant``, one sensor reading every ``sample_s`` (the losses refreshed every
    sample, as in :meth:`ThermalPlant.simulate_batch`); σ defaults to the campaign's sensor noise."""
    if not (np.isfinite(sample_s) and sample_s > 0):
        raise TransientError(f"sample_s: must be > 0 s, got {sample_s}")
    duration = result.settings.duration_s if duration_s is None else float(duration_s)
    n = int(round(duration / sample_s))
    if n < 4:
        raise TransientError(f"duration_s: need at least 4 samples of {sample_s} s, got {duration}")
    t_amb = np.array([tr.t_amb_c for tr in result.trajectories])
    state = plant.initial_state(t_amb)
    out = np.empty((len(result.loads), n + 1, plant.n))
    out[:, 0] = 0.0
    for s in range(1, n + 1):
        powers = plant.node_powers(result.loads, state, t_amb)
        state = plant.advance(state, powers, sample_s, t_amb)
        out[:, s] = plant.representative(state) - t_amb[:, None]
    sigma = result.settings.noise_k if noise_k is None else float(noise_k)
    rng = np.random.default_rng(seed)
    noisy = out + rng.normal(0.0, sigma, out.shape) if sigma > 0 else out.copy()
    names = result.dataset.point_names
    return TemperatureTraces(np.arange(n + 1) * sample_s, noisy, out, tuple(names), sigma)


@dataclass(frozen=True)
class TransientFit:
    """One point's fit: ``tau_s`` (K,), 95 % intervals (K, 2), amplitudes ``b`` (R, K) K, RMS, BIC."""

    tau_s: np.ndarray
    tau_ci95_s: np.ndarray
    b: np.ndarray
    rms_k: float
    bic: float

    @property
    def weights(self) -> np.ndarray:
        """Rise-weighted mean share of each mode, (K,): a_k = Σ_r d_r·b_rk / Σ_r d_r², d_r = Σ_k b_rk."""
        d = self.b.sum(axis=1)
        return (d @ self.b) / float(d @ d)

    @property
    def weight_std(self) -> np.ndarray:
        """Spread of the per-run shares b_rk/d_r (runs of a rise > 1 K), (K,)."""
        d = self.b.sum(axis=1)
        keep = np.abs(d) > 1.0
        if keep.sum() < 2:
            return np.zeros(self.b.shape[1])
        return (self.b[keep] / d[keep, None]).std(axis=0, ddof=1)


def _basis(t: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """φ_k(t) = 1 − e^{−t/τ_k}, (S, K)."""
    return 1.0 - np.exp(-t[:, None] / tau[None, :])


def fit_point_transient(
    t_s: np.ndarray, rise_k: np.ndarray, n_modes: int = 2, tau0_s: Sequence[float] | None = None
) -> TransientFit:
    """Variable-projection fit of one point: ``rise_k`` (R, S) on the grid ``t_s`` (S,) (module docstring)."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(rise_k, dtype=float).T  # (S, R)
    s, r = y.shape
    if s != t.size:
        raise TransientError(f"rise_k: expected {t.size} samples per run, got {s}")
    if not (isinstance(n_modes, int) and 1 <= n_modes <= 4):
        raise TransientError(f"n_modes: must be an integer in 1..4, got {n_modes!r}")
    span = float(t[-1])
    if tau0_s is None:
        tau0_s = np.geomspace(span / 5, span / 200, n_modes) if n_modes > 1 else [span / 5]
    u0 = np.log(np.asarray(tau0_s, dtype=float))
    lo, hi = np.log(max(float(np.diff(t).min()) / 4, 1e-3)), np.log(20 * span)

    def residual(u: np.ndarray) -> np.ndarray:
        phi = _basis(t, np.exp(u))
        b, *_ = np.linalg.lstsq(phi, y, rcond=None)
        return (y - phi @ b).ravel()

    sol = scipy.optimize.least_squares(
        residual, np.clip(u0, lo + 1e-6, hi - 1e-6), bounds=(lo, hi), x_scale=1.0
    )
    order = np.argsort(sol.x)[::-1]
    tau = np.exp(sol.x[order])
    phi = _basis(t, tau)
    b, *_ = np.linalg.lstsq(phi, y, rcond=None)  # (K, R)
    res = y - phi @ b
    rss = float((res**2).sum())
    n_obs, n_par = s * r, n_modes * (r + 1)
    sigma2 = rss / max(n_obs - n_par, 1)
    # Gauss–Newton covariance of τ with the amplitudes profiled out (module docstring).
    q, _ = np.linalg.qr(phi)
    e = np.exp(-t[:, None] / tau[None, :])
    info = np.zeros((n_modes, n_modes))
    for run in range(r):
        j_tau = -(b[:, run][None, :] * t[:, None] / tau[None, :] ** 2 * e)  # ∂θ/∂τ_k, (S, K)
        j_perp = j_tau - q @ (q.T @ j_tau)
        info += j_perp.T @ j_perp
    cov = sigma2 * np.linalg.pinv(info)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    ci = np.stack([tau - Z95 * std, tau + Z95 * std], axis=1)
    bic = n_obs * np.log(rss / n_obs) + n_par * np.log(n_obs)
    return TransientFit(tau, ci, b.T, float(np.sqrt(rss / n_obs)), float(bic))


def select_modes(
    t_s: np.ndarray, rise_k: np.ndarray, candidates: Sequence[int] = (1, 2, 3)
) -> dict[int, TransientFit]:
    """Fits of one point with each candidate number of modes (compare their ``rms_k`` with the sensor σ,
    and their ``bic``: docs/thermal-transient.md)."""
    return {k: fit_point_transient(t_s, rise_k, k) for k in candidates}


def fit_share_coef(
    fits: Sequence[TransientFit], gamma_share: np.ndarray, joule_share: np.ndarray
) -> np.ndarray:
    """Load-dependent shares (m, K, 3): per point and mode, least squares of the runs' shares b_rk/d_r on
    [1, g_r, j_r] (``gamma_share``, ``joule_share`` (R, m)), runs of a rise above 3 K."""
    out = []
    for i, f in enumerate(fits):
        d = f.b.sum(axis=1)
        keep = np.abs(d) > 3.0
        x = np.column_stack([np.ones(keep.sum()), gamma_share[keep, i], joule_share[keep, i]])
        coef, *_ = np.linalg.lstsq(x, f.b[keep] / d[keep, None], rcond=None)  # (3, K)
        out.append(coef.T)
    return np.array(out)


def identify_transient(
    traces: TemperatureTraces,
    n_modes: int | Sequence[int] = 2,
    provenance: dict | None = None,
    sources: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[TransientModel, list[TransientFit]]:
    """The :class:`TransientModel` of every point (``n_modes`` per point, one int for all) and the fits;
    ``sources`` (g, j), each (R, m): the runs' constant and Joule shares of the steady-state rise, for
    load-dependent mode shares (:func:`fit_share_coef`)."""
    m = traces.rise_k.shape[2]
    modes = [n_modes] * m if isinstance(n_modes, int) else list(n_modes)
    if len(modes) != m:
        raise TransientError(f"n_modes: expected {m} values (one per point), got {len(modes)}")
    if len(set(modes)) != 1:
        raise TransientError("n_modes: a TransientModel holds the same number of modes at every point")
    fits = [fit_point_transient(traces.t_s, traces.rise_k[:, :, i], modes[i]) for i in range(m)]
    model = TransientModel(
        tau_s=np.array([f.tau_s for f in fits]),
        weights=np.array([f.weights for f in fits]),
        tau_ci95_s=np.array([f.tau_ci95_s for f in fits]),
        weight_std=np.array([f.weight_std for f in fits]),
        rms_k=np.array([f.rms_k for f in fits]),
        point_names=traces.point_names,
        provenance=dict(provenance or {})
        | {"runs": int(traces.rise_k.shape[0]), "sample_s": float(traces.t_s[1] - traces.t_s[0])},
        share_coef=None if sources is None else fit_share_coef(fits, *sources),
    )
    return model, fits


def run_sources(model, result: ExperimentResult) -> tuple[np.ndarray, np.ndarray]:
    """The campaign runs' (g, j), each (R, m): constant and Joule shares of ``model``'s steady-state rise."""
    i = np.array([ld.mean_sq_torque for ld in result.loads])
    v = np.array([ld.mean_sq_velocity for ld in result.loads])
    rise = model.rise(i, v)
    safe = np.where(np.abs(rise) > 1e-9, rise, 1.0)
    return model.gamma[None, :] / safe, (i @ model.A.T) / safe
