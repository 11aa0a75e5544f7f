"""The transient thermal model: how a point's temperature approaches its stabilised value (eq. 1) over hours.

Per representative point i, with K modes (time constants τ_ik, weights a_ik summing to 1), the rise above
ambient of a cycle repeated from cold is

    θ_i(t) = ΔT_i·(1 − Σ_k a_ik·e^{−t/τ_ik}),      ΔT_i the stabilised rise of eq. (1),

and from a mode state x_i (K,) (the rise carried by each mode, θ_i = Σ_k x_ik)

    x_ik(t) = a_ik·ΔT_i + (x_ik(0) − a_ik·ΔT_i)·e^{−t/τ_ik}.

The ambient enters through the same modes: with ambient T_a(t),
dx_ik/dt = (a_ik·ΔT_i − x_ik)/τ_ik − a_ik·dT_a/dt (the plant's body lags a warming workshop). Shapes: τ, a
(m, K) s and 1; times (N,) s; temperatures (N, m) °C.
Identified by :mod:`.transient_identification`; the design note is docs/thermal-transient.md.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .model import ThermalModel

__all__ = [
    "SCHEMA",
    "TransientError",
    "TransientModel",
    "attach_transient",
    "transient_of",
]

SCHEMA = "thermopt.transient_model/1"


class TransientError(ValueError):
    """Invalid transient-model data or arguments; the message names the field."""


def _array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise TransientError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise TransientError(f"{name}: values must be finite")
    return arr


@dataclass(frozen=True)
class TransientModel:
    """Time constants ``tau_s`` (m, K) s (slowest first) and mode weights ``weights`` (m, K), each row
    summing to 1, with 95 % intervals ``tau_ci95_s`` (m, K, 2), the weights' spread over the identification
    runs ``weight_std`` (m, K) and the fit's residual RMS ``rms_k`` (m,)."""

    tau_s: np.ndarray
    weights: np.ndarray
    tau_ci95_s: np.ndarray
    weight_std: np.ndarray
    rms_k: np.ndarray
    point_names: tuple[str, ...] = ()
    provenance: dict[str, Any] = field(default_factory=dict)
    # Load-dependent shares (m, K, 3): a_k = c_k0 + c_k1·g + c_k2·j, with g = γ/ΔT and j = (A·I)/ΔT the
    # constant and Joule parts of the cycle's steady-state rise (the brake heats the motor body directly,
    # the Joule loss through the winding: the heat's source shapes the warm-up). None: ``weights`` always.
    share_coef: np.ndarray | None = None

    def __post_init__(self) -> None:
        tau = np.atleast_2d(np.asarray(self.tau_s, dtype=float))
        if tau.ndim != 2 or tau.shape[1] < 1:
            raise TransientError(f"tau_s: expected an (m, K) array, got shape {tau.shape}")
        if not np.all(np.isfinite(tau)) or np.any(tau <= 0):
            raise TransientError("tau_s: time constants must be finite and > 0 s")
        m, k = tau.shape
        w = _array("weights", self.weights, (m, k))
        if np.any(np.abs(w.sum(axis=1) - 1.0) > 1e-6):
            raise TransientError(f"weights: every row must sum to 1, got sums {w.sum(axis=1).tolist()}")
        object.__setattr__(self, "tau_s", tau)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "tau_ci95_s", _array("tau_ci95_s", self.tau_ci95_s, (m, k, 2)))
        object.__setattr__(self, "weight_std", _array("weight_std", self.weight_std, (m, k)))
        object.__setattr__(self, "rms_k", _array("rms_k", self.rms_k, (m,)))
        names = tuple(self.point_names) or tuple(f"point_{i + 1}" for i in range(m))
        if len(names) != m:
            raise TransientError(f"point_names: expected {m} names, got {len(names)}")
        object.__setattr__(self, "point_names", names)
        if self.share_coef is not None:
            object.__setattr__(self, "share_coef", _array("share_coef", self.share_coef, (m, k, 3)))

    def shares(self, gamma_share: Any, joule_share: Any) -> np.ndarray:
        """Mode weights (m, K) of a cycle whose steady-state rise is a share ``gamma_share`` (m,) constant and
        ``joule_share`` (m,) Joule (see ``share_coef``); clipped at 0 and normalised to sum 1."""
        if self.share_coef is None:
            return self.weights.copy()
        g = np.clip(_array("gamma_share", gamma_share, (self.n_points,)), 0.0, 1.5)
        j = np.clip(_array("joule_share", joule_share, (self.n_points,)), 0.0, 1.5)
        c = self.share_coef
        a = np.clip(c[..., 0] + c[..., 1] * g[:, None] + c[..., 2] * j[:, None], 0.0, None)
        total = a.sum(axis=1, keepdims=True)
        return np.where(total > 0, a / np.where(total > 0, total, 1.0), self.weights)

    def shares_for(self, model: ThermalModel, mean_sq_torque: Any, mean_sq_velocity: Any) -> np.ndarray:
        """:meth:`shares` of a cycle with means I, V (n,) under the steady-state ``model``, (m, K)."""
        rise = model.rise(mean_sq_torque, mean_sq_velocity)
        safe = np.where(np.abs(rise) > 1e-9, rise, 1.0)
        return self.shares(model.gamma / safe, (model.A @ np.asarray(mean_sq_torque, dtype=float)) / safe)

    @property
    def n_points(self) -> int:
        return self.tau_s.shape[0]

    @property
    def n_modes(self) -> int:
        return self.tau_s.shape[1]

    @property
    def tau_std_s(self) -> np.ndarray:
        """Standard errors of the time constants (s), (m, K), from the 95 % intervals."""
        return (self.tau_ci95_s[..., 1] - self.tau_ci95_s[..., 0]) / (2 * 1.959964)

    # ----- responses -------------------------------------------------------------------------------
    def _times(self, t_s: Any) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(t < 0):
            raise TransientError("t_s: times must be a 1-D array of finite values >= 0 s")
        return t

    def unit_response(self, t_s: Any) -> np.ndarray:
        """r(t) = 1 − Σ_k a_k·e^{−t/τ_k}: the share of the stabilised rise reached from cold, (N, m)."""
        t = self._times(t_s)
        return 1.0 - np.einsum("ik,nik->ni", self.weights, np.exp(-t[:, None, None] / self.tau_s[None]))

    def unit_response_std(self, t_s: Any) -> np.ndarray:
        """First-order standard deviation of r(t) from the weights' spread and the τ errors, (N, m)."""
        t = self._times(t_s)[:, None, None]
        e = np.exp(-t / self.tau_s[None])
        d_tau = self.weights[None] * t / self.tau_s[None] ** 2 * e * self.tau_std_s[None]
        # The shares sum to 1: a share moves against the last mode's, so r(0) = 0 whatever the spread.
        d_w = (e - e[..., -1:]) * self.weight_std[None]
        return np.sqrt((d_tau**2).sum(axis=2) + (d_w**2).sum(axis=2))

    def modes_settled(self, rise_k: Any) -> np.ndarray:
        """Mode state (m, K) of a point that has stabilised at ``rise_k`` (m,) K: x_k = a_k·θ."""
        return self.weights * _array("rise_k", rise_k, (self.n_points,))[:, None]

    def modes_warming(self, rise_now_k: Any, rise_stab_k: Any) -> np.ndarray:
        """Mode state (m, K) of a warm-up from cold at the time its rise reached ``rise_now_k`` (m,) K under
        a cycle of stabilised rise ``rise_stab_k`` (m,); a point at or beyond its stabilised rise (or
        below 0) is taken as settled at its current rise."""
        now = _array("rise_now_k", rise_now_k, (self.n_points,))
        stab = _array("rise_stab_k", rise_stab_k, (self.n_points,))
        out = self.modes_settled(now)
        for i in range(self.n_points):
            if stab[i] > 0 and 0 <= now[i] < stab[i]:
                t_eq = self._time_to_share(i, now[i] / stab[i])
                out[i] = self.weights[i] * stab[i] * (1 - np.exp(-t_eq / self.tau_s[i]))
        return out

    def _time_to_share(self, i: int, share: float) -> float:
        """The t with r_i(t) = share ∈ [0, 1) (bisection: r is increasing)."""
        lo, hi = 0.0, 50.0 * float(self.tau_s[i].max())
        r = lambda t: 1.0 - float(self.weights[i] @ np.exp(-t / self.tau_s[i]))  # noqa: E731
        if r(hi) <= share:
            return hi
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if r(mid) < share else (lo, mid)
        return 0.5 * (lo + hi)

    def predict_rise(self, rise_stab_k: Any, t_s: Any, modes0: Any = None, weights: Any = None) -> np.ndarray:
        """θ(t) (N, m) K of a cycle with stabilised rise ``rise_stab_k`` (m,), from cold or from the mode
        state ``modes0`` (m, K) (see :meth:`modes_warming`, :meth:`modes_settled`), constant ambient;
        ``weights`` (m, K) the cycle's mode shares (:meth:`shares`; default the mean ``weights``)."""
        t = self._times(t_s)
        stab = _array("rise_stab_k", rise_stab_k, (self.n_points,))
        a = self.weights if weights is None else _array("weights", weights, self.weights.shape)
        target = a * stab[:, None]
        x0 = np.zeros_like(target) if modes0 is None else _array("modes0", modes0, target.shape)
        e = np.exp(-t[:, None, None] / self.tau_s[None])
        return (target[None] + (x0 - target)[None] * e).sum(axis=2)

    def predict(
        self, model: ThermalModel, mean_sq_torque: Any, mean_sq_velocity: Any, t_s: Any, modes0: Any = None
    ) -> np.ndarray:
        """T(t) (N, m) °C of a cycle with means I, V (n,) under the steady-state ``model`` (its T_amb)."""
        stab = model.rise(mean_sq_torque, mean_sq_velocity)
        a = self.shares_for(model, mean_sq_torque, mean_sq_velocity)
        return model.t_amb_c + self.predict_rise(stab, t_s, modes0, a)

    def time_to_within(self, rise_stab_k: Any, tolerance_k: float = 1.0) -> np.ndarray:
        """Time (s) from cold until each point is within ``tolerance_k`` of its stabilised rise, (m,)."""
        if not (np.isfinite(tolerance_k) and tolerance_k > 0):
            raise TransientError(f"tolerance_k: must be > 0 K, got {tolerance_k}")
        stab = np.abs(_array("rise_stab_k", rise_stab_k, (self.n_points,)))
        return np.array(
            [
                0.0 if stab[i] <= tolerance_k else self._time_to_share(i, 1.0 - tolerance_k / stab[i])
                for i in range(self.n_points)
            ]
        )

    def step(self, modes: np.ndarray, target: np.ndarray, h_s: float, d_ambient_k: float = 0.0) -> np.ndarray:
        """Mode state (m, K) after ``h_s`` s towards ``target`` (m, K) = a·ΔT, exact for a constant target,
        with the ambient rising by ``d_ambient_k`` K spread evenly over the step (it lowers the rise)."""
        e = np.exp(-h_s / self.tau_s)
        # Ambient ramp rate ρ: dx/dt = (target − x)/τ − a·ρ → the target shifts by −a·ρ·τ.
        shifted = target - self.weights * (d_ambient_k / h_s) * self.tau_s if h_s > 0 else target
        return shifted + (modes - shifted) * e

    # ----- serialisation ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "point_names": list(self.point_names),
            "tau": {"unit": "s", "value": self.tau_s.tolist(), "ci95": self.tau_ci95_s.tolist()},
            "weights": {"value": self.weights.tolist(), "std": self.weight_std.tolist()},
            "rms": {"unit": "K", "value": self.rms_k.tolist()},
            "share_coef": None if self.share_coef is None else self.share_coef.tolist(),
            "provenance": self.provenance,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False)

    @classmethod
    def from_dict(cls, d: Any) -> TransientModel:
        if not isinstance(d, dict):
            raise TransientError("transient model: expected a JSON object")
        if d.get("schema") != SCHEMA:
            raise TransientError(f"schema: expected {SCHEMA!r}, got {d.get('schema')!r}")
        try:
            return cls(
                tau_s=d["tau"]["value"],
                weights=d["weights"]["value"],
                tau_ci95_s=d["tau"]["ci95"],
                weight_std=d["weights"]["std"],
                rms_k=d["rms"]["value"],
                point_names=tuple(d.get("point_names", ())),
                provenance=dict(d.get("provenance", {})),
                share_coef=d.get("share_coef"),
            )
        except (KeyError, TypeError) as exc:
            raise TransientError(f"transient model: missing field {exc}") from None


def attach_transient(model: ThermalModel, transient: TransientModel) -> ThermalModel:
    """The steady-state model with ``transient`` stored in its provenance (one model version, both parts)."""
    if transient.n_points != model.n_points:
        raise TransientError(
            f"transient: {transient.n_points} points for a steady-state model of {model.n_points}"
        )
    return replace(model, provenance=model.provenance | {"transient": transient.to_dict()})


def transient_of(model: ThermalModel) -> TransientModel | None:
    """The transient part stored with ``model`` (:func:`attach_transient`), or None."""
    d = model.provenance.get("transient")
    return None if d is None else TransientModel.from_dict(d)
