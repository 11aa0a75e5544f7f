"""The steady-state thermal model of report eqs. (1), (3), (4), (7).

For m representative points and n joints,

    T_stab = T_amb + A·I + B·V + γ,   I_j = mean(Γ_j²),  V_j = mean(q̇_j²)   (eq. 1)

over one cycle. Shapes: A, B (m, n) in K/(N·m)² and K/(rad/s)²; γ, T_amb, T_max (m,) in K
(or °C for the absolute temperatures). Sampled traces are (N, n) arrays on a time grid (N,)
in seconds; integrals use the trapezoid rule on that grid.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from typing import Any

import numpy as np
import scipy.stats

from ..errors import ThermoptError
from .uncertainty import PredictionUncertainty, UncertaintyError, check_confidence

__all__ = [
    "ThermalModel",
    "ThermalModelError",
    "cycle_integrals",
    "RX90_CASINGS",
    "EXTRAPOLATION_MARGIN_K",
    "COPPER_TEMPERATURE_COEFFICIENT",
    "TEMPERATURE_RANGE_C",
]

SCHEMA = "thermopt.thermal_model/1"
# Temperatures (°C) a factory's air, motors and limits can have, open interval: a job's T_max,
# an imported model's T_amb and T_max, a dataset's readings (outside: a sensor fault, a unit slip).
TEMPERATURE_RANGE_C = (-50.0, 250.0)
# The units of the model file's quantities (to_dict writes them; from_dict refuses others).
_UNITS = {"A": "K/(N·m)^2", "B": "K/(rad/s)^2", "gamma": "K", "t_amb": "°C", "t_max": "°C"}
_MODEL_KEYS = frozenset({"schema", "point_names", "n_joints", "provenance", "uncertainty", *_UNITS})
# How far (K) a limit may lie above the hottest temperature the identification's runs reached at
# any point before the model is refused for it: eq. 1 misses the copper resistance's rise with
# temperature, so far above its runs it under-predicts (docs/thermal.md §7).
EXTRAPOLATION_MARGIN_K = 10.0
# Copper's resistance rises by this share per kelvin (IEC 60028, annealed copper at 20 °C): above
# the hottest identification run the Joule part of a rise grows by it, and eq. 1 cannot know.
COPPER_TEMPERATURE_COEFFICIENT = 0.00393

# The Rx90's actuators sit in pairs in three casings (report §2.1).
RX90_CASINGS: tuple[tuple[int, ...], ...] = ((0, 1), (2, 3), (4, 5))


class ThermalModelError(ThermoptError, ValueError):
    """Invalid thermal-model data; the message names the field and says what is expected."""


def _trapezoid(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """∫ y dt over the grid t for y (N, n); returns (n,)."""
    dt = np.diff(t)
    return 0.5 * ((y[1:] + y[:-1]) * dt[:, None]).sum(axis=0)


def cycle_integrals(
    t: np.ndarray, torque: np.ndarray, velocity: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """∫Γ² dt, ∫q̇² dt (each (n,)) and the duration of sampled traces (eqs. 1, 4).

    ``t`` is (N,) strictly increasing seconds, ``torque`` and ``velocity`` are (N, n).
    """
    t = np.asarray(t, dtype=float)
    torque = np.asarray(torque, dtype=float)
    velocity = np.asarray(velocity, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ThermalModelError(f"t: need a 1-D time grid of at least 2 samples, got shape {t.shape}")
    if torque.shape != velocity.shape or torque.ndim != 2 or torque.shape[0] != t.size:
        raise ThermalModelError(
            f"torque {torque.shape} and velocity {velocity.shape} must both be (N, n) with N = {t.size}"
        )
    if np.any(np.diff(t) <= 0):
        raise ThermalModelError("t: time stamps must be strictly increasing")
    if not (np.all(np.isfinite(torque)) and np.all(np.isfinite(velocity))):
        raise ThermalModelError("torque/velocity: samples must be finite (NaN or inf found)")
    return _trapezoid(torque**2, t), _trapezoid(velocity**2, t), float(t[-1] - t[0])


def _numbers(key: str, value: Any) -> np.ndarray:
    """A model file's number, or nested lists of numbers, as a float array: an entry that is not a
    JSON number (a string, a boolean), one too large for a float, or ragged rows is named by its
    place (``A[0][1]``), not converted."""

    def walk(v: Any, at: str) -> Any:
        if isinstance(v, list | tuple):
            return [walk(x, f"{at}[{i}]") for i, x in enumerate(v)]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ThermalModelError(f"{at}: expected a number, got {str(v)[:40]!r}")
        try:
            return float(v)
        except OverflowError:
            raise ThermalModelError(f"{at}: a number too large for a float") from None

    nested = walk(value, key)
    try:
        return np.asarray(nested, dtype=float)
    except ValueError:  # ragged nested lists
        raise ThermalModelError(f"{key}: rows of different lengths") from None


def _vector(name: str, value: Any, m: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(m, float(arr))
    if arr.shape != (m,):
        raise ThermalModelError(f"{name}: expected {m} values (one per point), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ThermalModelError(f"{name}: values must be finite")
    return arr


@dataclass(frozen=True)
class ThermalModel:
    """Linear steady-state thermal model (eq. 1) with limits and provenance.

    ``A`` (m, n) K/(N·m)², ``B`` (m, n) K/(rad/s)², ``gamma`` (m,) K, ``t_amb_c`` and
    ``t_max_c`` (m,) °C. ``point_names`` label the m representative points. ``provenance``
    records robot, payload, dataset and date. ``uncertainty`` (from the identification) gives the
    prediction band; a model without it (``has_uncertainty`` False) has a band of width 0.
    """

    A: np.ndarray
    B: np.ndarray
    gamma: np.ndarray
    t_amb_c: np.ndarray
    t_max_c: np.ndarray
    point_names: tuple[str, ...] = ()
    provenance: dict[str, Any] = field(default_factory=dict)
    uncertainty: PredictionUncertainty | None = None

    def __post_init__(self) -> None:
        A = np.asarray(self.A, dtype=float)
        B = np.asarray(self.B, dtype=float)
        if A.ndim != 2:
            raise ThermalModelError(f"A: expected an (m, n) matrix, got shape {A.shape}")
        if B.shape != A.shape:
            raise ThermalModelError(f"B: expected shape {A.shape} like A, got {B.shape}")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise ThermalModelError("A, B: values must be finite")
        m = A.shape[0]
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "gamma", _vector("gamma", self.gamma, m))
        object.__setattr__(self, "t_amb_c", _vector("t_amb_c", self.t_amb_c, m))
        object.__setattr__(self, "t_max_c", _vector("t_max_c", self.t_max_c, m))
        names = tuple(self.point_names) or tuple(f"point_{i + 1}" for i in range(m))
        if len(names) != m:
            raise ThermalModelError(f"point_names: expected {m} names, got {len(names)}")
        object.__setattr__(self, "point_names", names)
        u = self.uncertainty
        if u is not None and (u.n_points, u.n_joints) != A.shape:
            raise ThermalModelError(
                f"uncertainty: covariances for {u.n_points} points × {u.n_joints} joints, model is {A.shape}"
            )
        if np.any(self.budget_rate <= 0):
            i = int(np.argmin(self.budget_rate))
            raise ThermalModelError(
                f"t_max_c: at {names[i]} the limit {self.t_max_c[i]:g} °C is not above "
                f"T_amb + γ = {self.t_amb_c[i] + self.gamma[i]:g} °C; no cycle can respect it"
            )

    # ----- shape --------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return self.A.shape[0]

    @property
    def n_joints(self) -> int:
        return self.A.shape[1]

    @property
    def budget_rate(self) -> np.ndarray:
        """T_max − γ − T_amb (K), the heat per second a cycle may average (eq. 4), (m,)."""
        return self.t_max_c - self.gamma - self.t_amb_c

    def with_limits(self, t_max_c: Any = None, t_amb_c: Any = None) -> ThermalModel:
        """The same model with other T_max and/or T_amb (scalars or (m,))."""
        return replace(
            self,
            t_max_c=self.t_max_c if t_max_c is None else t_max_c,
            t_amb_c=self.t_amb_c if t_amb_c is None else t_amb_c,
        )

    @property
    def identified_max_c(self) -> np.ndarray | None:
        """(m,) °C the hottest stabilised temperature the identification's runs reached at each
        point (at the model's T_amb), from ``provenance``; ``None`` for a model without it."""
        value = self.provenance.get("identified_max_c")
        if value is None:
            return None
        arr = np.asarray(value, dtype=float).ravel()
        return arr if arr.shape == (self.n_points,) and np.all(np.isfinite(arr)) else None

    def extrapolation(self) -> str | None:
        """Why this model must not be used at its T_max, or ``None``: every point's limit more than
        :data:`EXTRAPOLATION_MARGIN_K` above the hottest temperature any of its identification runs
        reached (the model would be extrapolated there; eq. 1 has no copper-resistance rise)."""
        hottest = self.identified_max_c
        if hottest is None:
            return None
        top = float(np.max(hottest))
        if float(np.min(self.t_max_c)) <= top + EXTRAPOLATION_MARGIN_K:
            return None
        i = int(np.argmax(hottest))
        return (
            f"{float(np.min(self.t_max_c)):g} °C is more than {EXTRAPOLATION_MARGIN_K:g} K above the "
            f"hottest temperature the thermal model was identified at ({top:.1f} °C, {self.point_names[i]}): "
            "it would be extrapolated (eq. 1 misses the windings' resistance rise); identify it with runs "
            "near that limit first (thermopt identify --t-max …)"
        )

    # ----- predictions --------------------------------------------------------------------
    def rise(self, mean_sq_torque: np.ndarray, mean_sq_velocity: np.ndarray) -> np.ndarray:
        """Stabilised rise ΔT = A·I + B·V + γ (eq. 1) for I, V of shape (n,) or (K, n) → (m,) or (K, m)."""
        i = np.asarray(mean_sq_torque, dtype=float)
        v = np.asarray(mean_sq_velocity, dtype=float)
        return i @ self.A.T + v @ self.B.T + self.gamma

    def predict(self, mean_sq_torque: np.ndarray, mean_sq_velocity: np.ndarray) -> np.ndarray:
        """Stabilised temperature T_amb + ΔT (°C) for mean squares I, V (eq. 1)."""
        return self.t_amb_c + self.rise(mean_sq_torque, mean_sq_velocity)

    # ----- prediction band (thermopt_core/thermal/uncertainty.py) -------------------------------------
    @property
    def has_uncertainty(self) -> bool:
        """True when the model carries its identification's prediction band (else every band is 0 wide)."""
        return self.uncertainty is not None

    def rise_std(self, mean_sq_torque: np.ndarray, mean_sq_velocity: np.ndarray) -> np.ndarray:
        """σ (K) of the predicted stabilised rise against the true one, (m,) or (K, m); 0 without a band."""
        if self.uncertainty is None:
            i = np.asarray(mean_sq_torque, dtype=float)
            return np.zeros(i.shape[:-1] + (self.n_points,))
        return self.uncertainty.rise_std(
            mean_sq_torque, mean_sq_velocity, self.rise(mean_sq_torque, mean_sq_velocity)
        )

    def quantile_factor(self, confidence: float) -> np.ndarray:
        """One-sided multiplier (Student t, the fit's dof; normal without a band) for ``confidence`` in
        [0, 1), (m,); ≤ 0.5 (the point estimate is the median) gives 0."""
        try:
            if self.uncertainty is not None:
                return self.uncertainty.one_sided(confidence)
            c = check_confidence(confidence)
        except UncertaintyError as exc:
            raise ThermalModelError(str(exc)) from None
        return np.full(self.n_points, max(0.0, float(scipy.stats.norm.ppf(c))) if c > 0.5 else 0.0)

    def extrapolation_allowance(self, mean_sq_torque: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """What a bound ``upper`` (m,)/(K, m) °C misses above the hottest identification runs H:
        each motor's Joule heat grows by α per kelvin of its winding above its point's hottest run,
        so point i gains e_i = Σ_j A_ij·I_j·α·max(0, U_j − H_j) / (1 − α·A_jj·I_j) (the division:
        the copper heated by its own extra heat); 0 without the record of H. One point per motor
        (m = n) is assumed; otherwise every source of point i is taken at point i's excess.
        (docs/thermal.md §7)"""
        hottest = self.identified_max_c
        upper = np.asarray(upper, dtype=float)
        if hottest is None:
            return np.zeros_like(upper)
        i2 = np.maximum(np.asarray(mean_sq_torque, dtype=float), 0.0)
        alpha = COPPER_TEMPERATURE_COEFFICIENT
        excess = alpha * np.maximum(upper - hottest, 0.0)
        if self.n_points != self.n_joints:
            joule = i2 @ self.A.T
            return excess * joule / (1.0 - np.minimum(alpha * joule, 0.5))
        own = i2 * np.diagonal(self.A)
        return (i2 * excess / (1.0 - np.minimum(alpha * own, 0.5))) @ self.A.T

    def predict_upper(
        self,
        mean_sq_torque: np.ndarray,
        mean_sq_velocity: np.ndarray,
        confidence: float,
        mean_abs_velocity: np.ndarray | None = None,
        band_only: bool = False,
    ) -> np.ndarray:
        """Bound (°C) on the true stabilised temperature at ``confidence``: predict + k·σ, (m,)/(K, m); with
        the cycle's mean |q̇| (n,)/(K, n) rad/s, the discrepancy term's bound: eq. 1's bias in the cycle's
        regime, as the identification runs show it, corrected, with the local spread (uncertainty.py);
        above the identification's hottest runs, plus :meth:`extrapolation_allowance` (``band_only``:
        without it). Confidence 0 is eq. 1's point estimate as the report has it; up to 0.5 (k = 0)
        the band's median, the bias-corrected centre with the allowance (review 18: at 0.5 the plain
        eq. 1 point had stood in, 2.4 K under that centre, and the truth ended 2.2 K over T_max)."""
        k = self.quantile_factor(confidence)
        if float(confidence) == 0.0:
            return self.predict(mean_sq_torque, mean_sq_velocity)
        upper = self._band_upper(mean_sq_torque, mean_sq_velocity, k, mean_abs_velocity)
        if band_only:
            return upper
        return upper + self.extrapolation_allowance(mean_sq_torque, upper)

    def _band_upper(self, mean_sq_torque, mean_sq_velocity, k: np.ndarray, mean_abs_velocity) -> np.ndarray:
        """The band's one-sided upper end for the multiplier ``k`` (m,) (:meth:`predict_upper`)."""
        pred = self.predict(mean_sq_torque, mean_sq_velocity)
        if self.uncertainty is None:
            return pred  # no band: σ = 0
        try:
            offset = self.uncertainty.upper_offset(
                mean_sq_torque,
                mean_sq_velocity,
                mean_abs_velocity,
                self.rise(mean_sq_torque, mean_sq_velocity),
                k,
            )
        except UncertaintyError as exc:
            raise ThermalModelError(str(exc)) from None
        return pred + offset

    def predict_lower(
        self,
        mean_sq_torque: np.ndarray,
        mean_sq_velocity: np.ndarray,
        confidence: float,
        mean_abs_velocity: np.ndarray | None = None,
    ) -> np.ndarray:
        """One-sided lower bound (°C) at ``confidence``, the mirror of :meth:`predict_upper` about
        the band's centre: the prediction, or with the cycle's mean |q̇| the discrepancy term's
        bias-corrected centre pred + μ (a band whose bias says eq. 1 over-predicts sits below
        the point estimate; mirrored about the point it would invert)."""
        upper = self.predict_upper(
            mean_sq_torque, mean_sq_velocity, confidence, mean_abs_velocity, band_only=True
        )
        pred = self.predict(mean_sq_torque, mean_sq_velocity)
        u = self.uncertainty
        k = self.quantile_factor(confidence)
        if u is None or u.discrepancy is None or mean_abs_velocity is None or float(confidence) == 0.0:
            return 2.0 * pred - upper
        lower = 2.0 * self.predict_centre(mean_sq_torque, mean_sq_velocity, mean_abs_velocity) - upper
        if u.discrepancy_combine == "max":
            lower = np.minimum(lower, pred - k * self.rise_std(mean_sq_torque, mean_sq_velocity))
        return lower

    def predict_centre(
        self, mean_sq_torque: np.ndarray, mean_sq_velocity: np.ndarray, mean_abs_velocity: np.ndarray | None
    ) -> np.ndarray:
        """The expected stabilised temperature (°C, (m,)): eq. 1 corrected by its discrepancy term's
        bias μ in the cycle's regime (mean |q̇| (n,)) — the centre of :meth:`predict_band`; eq. 1
        itself without a discrepancy term or mean |q̇|."""
        pred = self.predict(mean_sq_torque, mean_sq_velocity)
        u = self.uncertainty
        if u is None or u.discrepancy is None or mean_abs_velocity is None:
            return pred
        try:
            mu = u.discrepancy_offset(
                mean_sq_torque, mean_sq_velocity, mean_abs_velocity, np.zeros(self.n_points)
            )
        except UncertaintyError as exc:
            raise ThermalModelError(str(exc)) from None
        return pred + mu

    def predict_band(
        self,
        mean_sq_torque: np.ndarray,
        mean_sq_velocity: np.ndarray,
        confidence: float,
        mean_abs_velocity: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Central interval (lower, upper) (°C) holding the true stabilised temperature at ``confidence``
        (with the cycle's mean |q̇|, the discrepancy term's: bias-corrected centre, local spread)."""
        try:
            c = check_confidence(confidence)
            k = self.uncertainty.two_sided(c) if self.uncertainty is not None else None
        except UncertaintyError as exc:
            raise ThermalModelError(str(exc)) from None
        if k is None:
            k = np.full(self.n_points, float(scipy.stats.norm.ppf(0.5 + c / 2)))
        lower, upper = self._band_within_runs(mean_sq_torque, mean_sq_velocity, k, mean_abs_velocity)
        if not k.any():
            return lower, upper
        return lower, upper + self.extrapolation_allowance(mean_sq_torque, upper)

    def _band_within_runs(self, mean_sq_torque, mean_sq_velocity, k: np.ndarray, mean_abs_velocity):
        """:meth:`predict_band` with the multiplier ``k`` (m,), without the extrapolation allowance."""
        pred = self.predict(mean_sq_torque, mean_sq_velocity)
        half = k * self.rise_std(mean_sq_torque, mean_sq_velocity)
        u = self.uncertainty
        if u is None or u.discrepancy is None or mean_abs_velocity is None or not k.any():
            return pred - half, pred + half
        rise = self.rise(mean_sq_torque, mean_sq_velocity)
        up = u.upper_offset(mean_sq_torque, mean_sq_velocity, mean_abs_velocity, rise, k)
        # The GP's centre is pred + μ: its two-sided band is centre ± (up − μ) (up = μ + k·s for "gp").
        mu = u.discrepancy_offset(mean_sq_torque, mean_sq_velocity, mean_abs_velocity, 0.0 * k)
        lower = pred + 2.0 * mu - up
        if u.discrepancy_combine == "max":
            lower = np.minimum(lower, pred - half)
        return lower, pred + up

    def heat(self, t: np.ndarray, torque: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """T(M) = ∫(AΓ² + Bq̇²) dt (K·s) of a motion's sampled traces (eq. 4), (m,)."""
        i2, v2, _ = cycle_integrals(t, torque, velocity)
        return self.A @ i2 + self.B @ v2

    def predict_cycle(self, t: np.ndarray, torque: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Stabilised temperature (°C) of a cycle repeated forever, from its sampled traces (eq. 3)."""
        i2, v2, tc = cycle_integrals(t, torque, velocity)
        return self.predict(i2 / tc, v2 / tc)

    def constraint(self, t: np.ndarray, torque: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Residual of eq. (7), ∫(AΓ² + Bq̇²)dt − (T_max − γ − T_amb)·t_c (K·s); ≤ 0 is feasible."""
        i2, v2, tc = cycle_integrals(t, torque, velocity)
        return self.A @ i2 + self.B @ v2 - self.budget_rate * tc

    def margin(self, t: np.ndarray, torque: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """T_max − predicted stabilised temperature (K) of a cycle; ≥ 0 is feasible, (m,)."""
        return self.t_max_c - self.predict_cycle(t, torque, velocity)

    # ----- serialisation ------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict with units; :meth:`from_dict` reads it back exactly."""
        return {
            "schema": SCHEMA,
            "point_names": list(self.point_names),
            "n_joints": self.n_joints,
            "A": {"unit": _UNITS["A"], "value": self.A.tolist()},
            "B": {"unit": _UNITS["B"], "value": self.B.tolist()},
            "gamma": {"unit": _UNITS["gamma"], "value": self.gamma.tolist()},
            "t_amb": {"unit": _UNITS["t_amb"], "value": self.t_amb_c.tolist()},
            "t_max": {"unit": _UNITS["t_max"], "value": self.t_max_c.tolist()},
            "provenance": self.provenance,
        } | ({} if self.uncertainty is None else {"uncertainty": self.uncertainty.to_dict()})

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ThermalModel:
        """Read :meth:`to_dict` output; refuses other schemas or missing fields by name."""
        if not isinstance(d, dict):
            raise ThermalModelError("thermal model: expected a JSON object")
        if d.get("schema") != SCHEMA:
            raise ThermalModelError(f"schema: expected {SCHEMA!r}, got {d.get('schema')!r}")

        unknown = sorted(set(d) - _MODEL_KEYS)
        if unknown:
            raise ThermalModelError(
                f"{unknown[0]}: not a field of a thermal model (fields: {', '.join(sorted(_MODEL_KEYS))})"
            )

        def value(key: str) -> Any:
            if key not in d:
                raise ThermalModelError(f"{key}: missing")
            item = d[key]
            if not isinstance(item, dict):
                return item
            extra = sorted(set(item) - {"unit", "value"})
            if extra or "value" not in item:
                raise ThermalModelError(
                    f"{key}: expected {{'unit': …, 'value': …}}, got the keys {sorted(item)}"
                )
            if "unit" in item and item["unit"] != _UNITS[key]:
                # a value in other units is not converted: refused, naming the unit expected
                raise ThermalModelError(f"{key}.unit: expected {_UNITS[key]!r}, got {item['unit']!r}")
            return item["value"]

        n_joints = d.get("n_joints")
        if n_joints is not None and (isinstance(n_joints, bool) or not isinstance(n_joints, int)):
            raise ThermalModelError(f"n_joints: expected a whole number, got {n_joints!r}")

        names, provenance = d.get("point_names", ()), d.get("provenance", {})
        if not isinstance(names, list | tuple) or not all(isinstance(n, str) for n in names):
            raise ThermalModelError("point_names: expected a list of names")
        if not isinstance(provenance, dict):
            raise ThermalModelError("provenance: expected an object")
        try:
            unc = None if d.get("uncertainty") is None else PredictionUncertainty.from_dict(d["uncertainty"])
        except UncertaintyError as exc:
            raise ThermalModelError(str(exc)) from None
        try:
            model = cls(
                A=_numbers("A", value("A")),
                B=_numbers("B", value("B")),
                gamma=_numbers("gamma", value("gamma")),
                t_amb_c=_numbers("t_amb", value("t_amb")),
                t_max_c=_numbers("t_max", value("t_max")),
                point_names=tuple(names),
                provenance=dict(provenance),
                uncertainty=unc,
            )
        except ThermalModelError:
            raise
        except (TypeError, ValueError) as exc:  # numpy refusing a value that is not a number array
            raise ThermalModelError(f"model: a value is not a number array ({exc})") from None
        if n_joints is not None and n_joints != model.n_joints:
            raise ThermalModelError(f"n_joints: {n_joints}, but A and B have {model.n_joints} columns")
        return model

    @classmethod
    def from_json(cls, text: str) -> ThermalModel:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ThermalModelError(f"thermal model: not valid JSON ({exc})") from exc
        return cls.from_dict(data)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ThermalModel):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]


def now_iso() -> str:
    """UTC time stamp for provenance records."""
    return datetime.now(UTC).replace(microsecond=0).isoformat()


def casing_mask(n_points: int, n_joints: int, casings: tuple[tuple[int, ...], ...]) -> np.ndarray:
    """Boolean (m, n) mask: point i (the i-th actuator) depends on the joints of its casing."""
    mask = np.zeros((n_points, n_joints), dtype=bool)
    for group in casings:
        for i in group:
            if i < n_points:
                mask[i, list(group)] = True
    if not math.prod(mask.shape) or not mask.any(axis=1).all():
        raise ThermalModelError("casings: every point must belong to a casing")
    return mask


__all__ += ["casing_mask", "now_iso"]
