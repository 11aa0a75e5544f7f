"""Online estimate of each point's stabilised temperature from its measured transient (a Kalman filter).

Per point i with the K modes of :mod:`thermopt_core.thermal.transient` the state is z = [x_1..x_K, D]:
x_k the rise carried by mode k now, D the stabilised rise it tends to. Over a step of h s with ambient rate
ρ (K/s),
x_k ← a_k·(D − ρ·τ_k) + (x_k − a_k·(D − ρ·τ_k))·e^{−h/τ_k}; D is constant but for a slow random walk.
A reading y = T_meas − T_amb = Σ_k x_k + v, v ~ N(0, σ_s²). The mode states also get process noise
(``shape_noise``):
the plant's transient is not exactly K exponentials (its losses depend on temperature), and without it the
filter would extrapolate an hour of noise-free-looking data with too much confidence. The prior of D is the
steady-state model's rise with the identification's σ; the offset δ = D − ΔT_model is the modifier adaptation
on temperature. Shapes: m points, K modes, per point (K+1,) and (K+1, K+1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..thermal.transient import TransientModel

__all__ = ["StabilisedEstimate", "StabilisedEstimator"]


@dataclass(frozen=True)
class StabilisedEstimate:
    """Per point (m,): estimated stabilised temperature (°C) and its σ (K), the offset δ from the
    steady-state model (K), the model's stabilised temperature (°C), the filtered current temperature (°C)."""

    stabilised_c: np.ndarray
    stabilised_std_k: np.ndarray
    offset_k: np.ndarray
    model_c: np.ndarray
    current_c: np.ndarray

    def to_dict(self) -> dict[str, list[float]]:
        return {k: np.asarray(v).tolist() for k, v in self.__dict__.items()}


class StabilisedEstimator:
    """The filter of the module docstring for m points.

    ``offset_prior_k`` (m,) σ of the model's stabilised rise (the identification's residual σ),
    ``sensor_noise_k`` σ_s, ``shape_noise_k_per_sqrt_h`` the mode states' random walk, ``drift_k_per_sqrt_h``
    that of D (wear, a slow change), ``rise0_k`` (m,) the rise when the monitor starts (None: cold).
    """

    def __init__(
        self,
        transient: TransientModel,
        offset_prior_k: np.ndarray,
        sensor_noise_k: float = 0.3,
        shape_noise_k_per_sqrt_h: float = 1.0,
        drift_k_per_sqrt_h: float = 0.1,
        rise0_k: np.ndarray | None = None,
    ) -> None:
        self.tm = transient
        m, k = transient.n_points, transient.n_modes
        self.m, self.k = m, k
        self.sigma_s = float(sensor_noise_k)
        self.q_x = float(shape_noise_k_per_sqrt_h) ** 2 / 3600.0
        self.q_d = float(drift_k_per_sqrt_h) ** 2 / 3600.0
        self.prior = np.asarray(offset_prior_k, dtype=float) * np.ones(m)
        self.z = np.zeros((m, k + 1))
        self.p = np.zeros((m, k + 1, k + 1))
        self.model_rise = np.zeros(m)
        self.a = transient.weights.copy()  # the running cycle's mode shares (m, K)
        self._started = False
        if rise0_k is not None:
            # A warm start: the modes settled at the current rise, split uncertain by the weights' spread.
            x0 = transient.modes_settled(np.asarray(rise0_k, dtype=float))
            self.z[:, :k] = x0
            for i in range(m):
                spread = (transient.weight_std[i] * abs(float(np.sum(x0[i])))) ** 2
                self.p[i, :k, :k] = np.diag(spread) + 0.25 * self.sigma_s**2

    def set_model(self, model_rise_k: np.ndarray, weights: np.ndarray | None = None) -> None:
        """The steady-state model's stabilised rise (m,) of the cycle now running: the first call sets D's
        prior; a later one (a new setting) shifts D by the model's change, keeping the learnt offset."""
        new = np.asarray(model_rise_k, dtype=float)
        if weights is not None:
            self.a = np.asarray(weights, dtype=float)
        k = self.k
        if not self._started:
            self.z[:, k] = new
            self.p[:, k, k] = self.prior**2
            self._started = True
        else:
            self.z[:, k] += new - self.model_rise
        self.model_rise = new

    def predict(self, h_s: float, d_ambient_k: float = 0.0) -> None:
        """Advance every point by ``h_s`` s, the ambient rising by ``d_ambient_k`` K over the step."""
        if h_s <= 0:
            return
        k = self.k
        a = self.a
        e = np.exp(-h_s / self.tm.tau_s)  # (m, K)
        lag = (d_ambient_k / h_s) * self.tm.tau_s  # ρ·τ_k, (m, K)
        for i in range(self.m):
            f = np.eye(k + 1)
            f[:k, :k] = np.diag(e[i])
            f[:k, k] = a[i] * (1 - e[i])
            c = np.zeros(k + 1)
            c[:k] = -a[i] * lag[i] * (1 - e[i])
            self.z[i] = f @ self.z[i] + c
            qm = np.zeros((k + 1, k + 1))
            qm[:k, :k] = self.q_x * h_s * np.diag(a[i])
            qm[k, k] = self.q_d * h_s
            self.p[i] = f @ self.p[i] @ f.T + qm

    def update(self, rise_meas_k: np.ndarray) -> None:
        """Fuse one reading per point of the rise above ambient (m,) K (NaN: no reading at that point)."""
        y = np.asarray(rise_meas_k, dtype=float)
        k = self.k
        h = np.concatenate([np.ones(k), [0.0]])
        for i in range(self.m):
            if not np.isfinite(y[i]):
                continue
            ph = self.p[i] @ h
            s = float(h @ ph) + self.sigma_s**2
            gain = ph / s
            self.z[i] = self.z[i] + gain * (y[i] - float(h @ self.z[i]))
            self.p[i] = self.p[i] - np.outer(gain, ph)
            self.p[i] = 0.5 * (self.p[i] + self.p[i].T)

    def estimate(self, t_amb_c: float) -> StabilisedEstimate:
        """The current :class:`StabilisedEstimate` at ambient ``t_amb_c``."""
        k = self.k
        d = self.z[:, k]
        sd = np.sqrt(np.clip(self.p[:, k, k], 0.0, None))
        return StabilisedEstimate(
            stabilised_c=t_amb_c + d,
            stabilised_std_k=sd,
            offset_k=d - self.model_rise,
            model_c=t_amb_c + self.model_rise,
            current_c=t_amb_c + self.z[:, :k].sum(axis=1),
        )
