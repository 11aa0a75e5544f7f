"""The simulated thermal plant: the "true" temperatures of the simulated Rx90, never seen by the optimisers.

A lumped network per actuator j — winding w_j → motor body h_j → casting + gearbox g_j → ambient — with
the g nodes of the two actuators of a casing coupled (report §2.1: actuators enclosed by pairs).
State vectors are node temperatures in °C, shape (3n,) or (K, 3n), ordered
``[w_1..w_n, h_1..h_n, g_1..g_n]``; the representative (sensor) point of actuator j is h_j.

Losses, cycle-averaged, from a :class:`CycleLoad` (per-joint means of one cycle):

* Joule, into w_j: P = 1.5·R_pp(T_w)·mean(I_m²), I_m = Γ/(N·K_t·η), R(T) = R20·(1 + α(T − 20));
* gear friction, into g_j: P = (F_v·mean(q̇²) + F_c·mean|q̇|)·φ(T_g), φ = exp(−β(T_g − 20));
* brake coil, into h_j: constant while the arm is powered;
* iron (hysteresis) loss, into h_j: P = P_fe·N·mean|q̇|/ω_ref (sheet §4.2 "iron loss ≈ k·ω_m").

Convection from g_j to ambient is G0·(1 + κ·|T_g − T_amb|). Each non-linearity (R(T), Coulomb loss,
iron loss, φ(T_g), κ) has a flag in :class:`PlantParameters`; with all off the stabilised temperatures are
exactly T_amb + A·I + B·V + γ (eq. 1) with the :meth:`ThermalPlant.linear_truth` A, B, γ.
The values and their sources are in ``docs/thermal.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
import scipy.linalg

from ..errors import ThermoptError
from ..robot.parameters import Rx90Parameters
from .model import RX90_CASINGS, cycle_integrals

__all__ = [
    "CycleLoad",
    "LinearTruth",
    "PlantError",
    "PlantParameters",
    "PlantTransient",
    "ThermalPlant",
]


class PlantError(ThermoptError, ValueError):
    """Invalid plant parameters or loads; the message names the field."""


def _rx90(attr: str) -> tuple[float, ...]:
    return tuple(float(getattr(j, attr)) for j in Rx90Parameters().joints)


def _per_actuator(big: float, small: float) -> tuple[float, ...]:
    """J1–J3 get ``big``, the wrist J4–J6 ``small`` (the sheet's two columns of §4.2)."""
    return (big,) * 3 + (small,) * 3


@dataclass(frozen=True)
class PlantParameters:
    """Network, loss and non-linearity parameters of the plant; every per-actuator tuple has n entries.

    Units: resistances K/W, capacities J/K, K_t N·m/A (rms), R_pp Ω (phase to phase, at ``t_ref_c``),
    F_v N·m·s/rad, F_c N·m, brake W, coefficients 1/K, temperatures °C. Defaults: docs/thermal.md.
    """

    # Values, sources and the calibration that chose the [A] ones: docs/thermal.md.
    r_wh: tuple[float, ...] = _per_actuator(0.6, 1.5)
    r_hg: tuple[float, ...] = _per_actuator(0.8, 2.0)
    r_ga: tuple[float, ...] = _per_actuator(0.3, 1.0)
    c_w: tuple[float, ...] = _per_actuator(250.0, 80.0)
    c_h: tuple[float, ...] = _per_actuator(2000.0, 600.0)
    c_g: tuple[float, ...] = _per_actuator(10000.0, 3000.0)
    casings: tuple[tuple[int, ...], ...] = RX90_CASINGS
    r_casing: tuple[float, ...] = (0.5, 1.0, 1.0)
    gear_ratio: tuple[float, ...] = field(default_factory=lambda: _rx90("gear_ratio"))
    kt: tuple[float, ...] = (0.5, 0.8, 0.8, 0.4, 0.4, 0.4)
    r_pp20: tuple[float, ...] = (3.0, 1.2, 5.0, 10.0, 12.0, 12.0)
    efficiency: tuple[float, ...] = (0.8,) * 6
    viscous: tuple[float, ...] = field(default_factory=lambda: _rx90("viscous"))
    coulomb: tuple[float, ...] = field(default_factory=lambda: _rx90("coulomb"))
    brake_w: tuple[float, ...] = _per_actuator(12.0, 7.0)
    iron_loss_w: tuple[float, ...] = _per_actuator(20.0, 8.0)
    iron_ref_speed: float = 366.5
    alpha_cu: float = 0.00393
    t_ref_c: float = 20.0
    friction_temp_coeff: float = 0.004
    convection_coeff: float = 0.004
    copper_temperature: bool = True
    coulomb_loss: bool = True
    iron_loss: bool = True
    friction_temperature: bool = True
    convection_temperature: bool = True

    _VECTORS = (
        "r_wh",
        "r_hg",
        "r_ga",
        "c_w",
        "c_h",
        "c_g",
        "gear_ratio",
        "kt",
        "r_pp20",
        "efficiency",
        "viscous",
        "coulomb",
        "brake_w",
        "iron_loss_w",
    )
    _FLAGS = (
        "copper_temperature",
        "coulomb_loss",
        "iron_loss",
        "friction_temperature",
        "convection_temperature",
    )

    def __post_init__(self) -> None:
        n = len(self.gear_ratio)  # the robot's joint count is the reference
        for name in self._VECTORS:
            value = tuple(float(x) for x in np.atleast_1d(np.asarray(getattr(self, name), dtype=float)))
            if len(value) != n:
                raise PlantError(f"{name}: expected {n} values (one per actuator), got {len(value)}")
            if not all(np.isfinite(value)):
                raise PlantError(f"{name}: values must be finite")
            strictly = name not in ("viscous", "coulomb", "brake_w", "iron_loss_w")
            if any(x <= 0 for x in value) if strictly else any(x < 0 for x in value):
                raise PlantError(f"{name}: values must be {'> 0' if strictly else '>= 0'}, got {value}")
            object.__setattr__(self, name, value)
        casings = tuple(tuple(int(i) for i in c) for c in self.casings)
        members = sorted(i for c in casings for i in c)
        if members != list(range(n)):
            raise PlantError(
                f"casings: every actuator 0..{n - 1} must be in exactly one casing, got {casings}"
            )
        object.__setattr__(self, "casings", casings)
        r_casing = tuple(float(x) for x in self.r_casing)
        if len(r_casing) != len(casings) or not all(np.isfinite(x) and x > 0 for x in r_casing):
            raise PlantError(f"r_casing: expected {len(casings)} finite values > 0 (one per casing)")
        object.__setattr__(self, "r_casing", r_casing)
        for name in ("alpha_cu", "friction_temp_coeff", "convection_coeff"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise PlantError(f"{name}: must be a finite number >= 0")
        if not (np.isfinite(self.iron_ref_speed) and self.iron_ref_speed > 0):
            raise PlantError(f"iron_ref_speed: must be > 0 rad/s, got {self.iron_ref_speed}")

    @property
    def n(self) -> int:
        """Number of actuators."""
        return len(self.gear_ratio)

    @property
    def is_linear(self) -> bool:
        """True when every non-linearity is off: the stabilised temperatures are then exactly eq. (1)."""
        return not any(getattr(self, f) for f in self._FLAGS)

    def linear(self) -> PlantParameters:
        """The same plant with every non-linearity switched off."""
        return replace(self, **{f: False for f in self._FLAGS})

    @classmethod
    def for_robot(cls, robot: Any, **overrides: Any) -> PlantParameters:
        """Parameters with gear ratios and the TRUE friction taken from a :class:`RobotModel`."""
        base = {
            "gear_ratio": tuple(robot.gear_ratio),
            "viscous": tuple(robot.viscous),
            "coulomb": tuple(robot.coulomb),
        }
        return cls(**(base | overrides))

    def copper_coefficient(self) -> np.ndarray:
        """Joule loss per mean squared joint torque at t_ref, 1.5·R20/(N·K_t·η)² (W/(N·m)²), (n,)."""
        ratio = np.array(self.gear_ratio) * np.array(self.kt) * np.array(self.efficiency)
        return 1.5 * np.array(self.r_pp20) / ratio**2

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict of every field."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = (
                [list(c) for c in v] if f.name == "casings" else (list(v) if isinstance(v, tuple) else v)
            )
        return out


@dataclass(frozen=True)
class CycleLoad:
    """The cycle means the losses depend on, per joint (n,): I = mean Γ² ((N·m)²), V = mean q̇² ((rad/s)²),
    W = mean |q̇| (rad/s); ``duration`` s; ``powered`` False means arm power off (brakes on, no loss)."""

    mean_sq_torque: np.ndarray
    mean_sq_velocity: np.ndarray
    mean_abs_velocity: np.ndarray
    duration: float
    powered: bool = True

    def __post_init__(self) -> None:
        arrays = [np.asarray(getattr(self, k), dtype=float) for k in ("mean_sq_torque", "mean_sq_velocity")]
        arrays.append(np.asarray(self.mean_abs_velocity, dtype=float))
        if not (arrays[0].shape == arrays[1].shape == arrays[2].shape) or arrays[0].ndim != 1:
            raise PlantError(f"cycle load: I, V, W must be equal 1-D arrays, got {[a.shape for a in arrays]}")
        for name, a in zip(("mean_sq_torque", "mean_sq_velocity", "mean_abs_velocity"), arrays, strict=True):
            if not np.all(np.isfinite(a)) or np.any(a < 0):
                raise PlantError(f"cycle load: {name} must be finite and >= 0")
            object.__setattr__(self, name, a)
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise PlantError(f"cycle load: duration must be > 0 s, got {self.duration}")

    @classmethod
    def from_traces(
        cls, t: np.ndarray, torque: np.ndarray, velocity: np.ndarray, powered: bool = True
    ) -> CycleLoad:
        """Means of one sampled cycle: ``t`` (N,) s, ``torque`` (N, n) N·m, ``velocity`` (N, n) rad/s."""
        i2, v2, tc = cycle_integrals(t, torque, velocity)  # also validates the traces
        absv = np.abs(np.asarray(velocity, dtype=float))
        w = 0.5 * ((absv[1:] + absv[:-1]) * np.diff(np.asarray(t, dtype=float))[:, None]).sum(axis=0)
        return cls(i2 / tc, v2 / tc, w / tc, tc, powered)

    @classmethod
    def rest(cls, holding_torque: np.ndarray, duration: float, powered: bool = True) -> CycleLoad:
        """The arm standing still, powered, holding ``holding_torque`` (n,) N·m (e.g. gravity)."""
        tau = np.asarray(holding_torque, dtype=float).ravel()
        z = np.zeros_like(tau)
        return cls(tau**2 if powered else z, z, z, duration, powered)


@dataclass(frozen=True)
class LinearTruth:
    """Exact eq. (1) coefficients of a linear plant: A, B (n, n), γ (n,), for the rise after ``horizon_s``
    of a cycle repeated from ambient (``None``: the stabilised rise)."""

    A: np.ndarray
    B: np.ndarray
    gamma: np.ndarray
    horizon_s: float | None


@dataclass(frozen=True)
class PlantTransient:
    """Sampled transient: times ``t`` (K,) s, representative temperatures ``representative`` (K, n) °C,
    and the final node state ``state`` (3n,) °C."""

    t: np.ndarray
    representative: np.ndarray
    state: np.ndarray


# ----- pure loss functions -------------------------------------------------------------------------------
def friction_loss(
    viscous: np.ndarray,
    coulomb: np.ndarray,
    mean_sq_velocity: np.ndarray,
    mean_abs_velocity: np.ndarray,
    scale: np.ndarray | float = 1.0,
) -> np.ndarray:
    """Gear friction power mean(H(q̇)·q̇) = F_v·mean q̇² + F_c·mean|q̇| (W), times ``scale``."""
    return (viscous * mean_sq_velocity + coulomb * mean_abs_velocity) * scale


class ThermalPlant:
    """The lumped network of :class:`PlantParameters`; the state layout is in the module docstring."""

    def __init__(self, params: PlantParameters | None = None) -> None:
        self.params = params or PlantParameters()
        p = self.params
        n = p.n
        self.n = n
        self._conductance = self._build_conductance(p)
        self._capacity = np.concatenate([p.c_w, p.c_h, p.c_g])
        # M = −C⁻¹L; the network is symmetric positive definite so M is stable.
        self._m = -self._conductance / self._capacity[:, None]
        self._l_inv = np.linalg.inv(self._conductance)
        self._k_cu = p.copper_coefficient()
        self._fv = np.array(p.viscous)
        self._fc = np.array(p.coulomb)
        self._brake = np.array(p.brake_w)
        self._k_fe = np.array(p.iron_loss_w) * np.array(p.gear_ratio) / p.iron_ref_speed
        self._g_conv = p.convection_coeff / np.array(p.r_ga)
        self._step_cache: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    @staticmethod
    def _build_conductance(p: PlantParameters) -> np.ndarray:
        n = p.n
        L = np.zeros((3 * n, 3 * n))

        def link(a: int, b: int, g: float) -> None:
            L[a, a] += g
            L[b, b] += g
            L[a, b] -= g
            L[b, a] -= g

        for j in range(n):
            link(j, n + j, 1.0 / p.r_wh[j])
            link(n + j, 2 * n + j, 1.0 / p.r_hg[j])
            L[2 * n + j, 2 * n + j] += 1.0 / p.r_ga[j]
        for casing, r in zip(p.casings, p.r_casing, strict=True):
            for a_i, a in enumerate(casing):
                for b in casing[a_i + 1 :]:
                    link(2 * n + a, 2 * n + b, 1.0 / r)
        return L

    # ----- layout -------------------------------------------------------------------------------------
    @property
    def node_names(self) -> tuple[str, ...]:
        return tuple(f"{kind}{j + 1}" for kind in ("w", "h", "g") for j in range(self.n))

    def initial_state(self, t_amb_c: float | np.ndarray) -> np.ndarray:
        """Every node at ambient (°C): (3n,) for a scalar, (K, 3n) for (K,) ambients."""
        t = np.asarray(t_amb_c, dtype=float)
        return np.repeat(t[..., None], 3 * self.n, axis=-1)

    def representative(self, state: np.ndarray) -> np.ndarray:
        """The representative (motor-body) temperatures h_j (°C), (n,) or (K, n)."""
        return np.asarray(state)[..., self.n : 2 * self.n]

    def winding(self, state: np.ndarray) -> np.ndarray:
        """Winding temperatures (°C), (n,) or (K, n)."""
        return np.asarray(state)[..., : self.n]

    def time_constants(self) -> np.ndarray:
        """Time constants of the network's modes (s), slowest first, (3n,)."""
        eig = np.linalg.eigvals(self._m).real
        return np.sort(-1.0 / eig)[::-1]

    # ----- losses -------------------------------------------------------------------------------------
    def load(self, t: np.ndarray, torque: np.ndarray, velocity: np.ndarray) -> CycleLoad:
        """The :class:`CycleLoad` of one sampled cycle (t (N,), torque, velocity (N, n))."""
        return CycleLoad.from_traces(t, torque, velocity)

    def node_powers(
        self,
        load: CycleLoad | Sequence[CycleLoad],
        state: np.ndarray,
        t_amb_c: float | np.ndarray,
    ) -> np.ndarray:
        """Mean heat input of every node (W) at node temperatures ``state`` (°C): (3n,) or (K, 3n).

        The convective non-linearity appears as a (negative) correction at the g nodes, so the linear
        network stays the same. ``load`` is one :class:`CycleLoad` or K of them (with K states).
        """
        return self._powers(
            self._terms(load), np.asarray(state, dtype=float), np.asarray(t_amb_c, dtype=float)
        )

    def _terms(self, load: CycleLoad | Sequence[CycleLoad]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The temperature-independent parts of the losses (W), each (n,) or (K, n): Joule at T_ref into w,
        brake + iron into h, friction at T_ref into g."""
        p = self.params
        a = _stack_loads(load)
        powered = a["powered"][..., None]
        cu = self._k_cu * a["I"] * powered
        h = (self._brake + (self._k_fe * a["W"] if p.iron_loss else 0.0)) * powered
        fc = self._fc if p.coulomb_loss else 0.0
        g = friction_loss(self._fv, fc, a["V"], a["W"]) * powered
        return cu, h + np.zeros_like(cu), g

    def _powers(
        self, terms: tuple[np.ndarray, np.ndarray, np.ndarray], state: np.ndarray, t_amb: np.ndarray
    ) -> np.ndarray:
        """Node powers (W) from :meth:`_terms` at ``state``: the temperature dependences applied."""
        # Called once per integration step: kept to a few array operations.
        p = self.params
        n = self.n
        cu, h, g = terms
        if p.copper_temperature:
            cu = cu * (1.0 + p.alpha_cu * (state[..., :n] - p.t_ref_c))
        t_g = state[..., 2 * n :]
        if p.friction_temperature:
            g = g * np.exp(-p.friction_temp_coeff * (t_g - p.t_ref_c))
        if p.convection_temperature:
            # Convection G0(1 + κ|ΔT|)ΔT: the part beyond the linear G0·ΔT acts as a heat sink at g.
            dt = t_g - t_amb[..., None]
            g = g - self._g_conv * np.abs(dt) * dt
        return np.concatenate([cu, h, g], axis=-1)

    def losses(
        self,
        t: np.ndarray,
        torque: np.ndarray,
        velocity: np.ndarray,
        state: np.ndarray | None = None,
        t_amb_c: float = 25.0,
    ) -> np.ndarray:
        """Per-node mean loss powers (W), (3n,), of a sampled cycle at ``state`` (default: all at t_amb)."""
        s = self.initial_state(t_amb_c) if state is None else state
        return self.node_powers(self.load(t, torque, velocity), s, t_amb_c)

    # ----- integration --------------------------------------------------------------------------------
    def _step_matrices(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Eᵀ, Fᵀ and (1 − E)·1 for a step of h seconds, E = exp(−C⁻¹L h), F = (1 − E)L⁻¹ (cached)."""
        key = round(float(h), 9)
        hit = self._step_cache.get(key)
        if hit is None:
            if len(self._step_cache) > 256:
                self._step_cache.clear()
            e = scipy.linalg.expm(self._m * key)
            f = (np.eye(3 * self.n) - e) @ self._l_inv
            hit = self._step_cache[key] = (
                np.ascontiguousarray(e.T),
                np.ascontiguousarray(f.T),
                1.0 - e.sum(1),
            )
        return hit

    def advance(
        self,
        state: np.ndarray,
        load: CycleLoad | np.ndarray,
        duration: float | None = None,
        t_amb_c: float | np.ndarray = 25.0,
        max_step_s: float = 60.0,
    ) -> np.ndarray:
        """Node temperatures (°C) after ``duration`` s (default: the load's cycle) of ``load``.

        Exact matrix exponential of the linear network with the mean powers held over the step; the
        temperature-dependent losses are evaluated at the start of the step (one cycle is seconds, the
        network's time constants minutes to hours), and again every ``max_step_s`` of a longer
        duration. ``load`` may also be fixed node powers (3n,) in W, held for the whole duration.
        """
        if duration is None:
            if not isinstance(load, CycleLoad):
                raise PlantError("duration: required when advancing with fixed node powers")
            duration = load.duration
        if not (np.isfinite(duration) and duration > 0):
            raise PlantError(f"duration: must be > 0 s, got {duration}")
        state = np.asarray(state, dtype=float)
        t_amb = np.asarray(t_amb_c, dtype=float)
        if not isinstance(load, CycleLoad):
            powers = np.asarray(load, dtype=float)
            if powers.shape[-1] != 3 * self.n:
                raise PlantError(f"node powers: expected {3 * self.n} values (W), got shape {powers.shape}")
            return self._step(state, powers, duration, t_amb)
        terms = self._terms(load)
        n_sub = max(1, int(np.ceil(duration / max_step_s - 1e-9)))
        for _ in range(n_sub):
            state = self._step(state, self._powers(terms, state, t_amb), duration / n_sub, t_amb)
        return state

    def _step(self, state: np.ndarray, powers: np.ndarray, h: float, t_amb: np.ndarray) -> np.ndarray:
        """T(h) = T_amb + E(T0 − T_amb) + F·P = E·T0 + (1 − E)1·T_amb + F·P, exact for constant P."""
        e_t, f_t, leak = self._step_matrices(h)
        return state @ e_t + powers @ f_t + t_amb[..., None] * leak

    def simulate(
        self,
        cycles: CycleLoad | Sequence[CycleLoad],
        t_amb_c: float = 25.0,
        total_s: float | None = None,
        state0: np.ndarray | None = None,
        max_step_s: float | None = None,
    ) -> PlantTransient:
        """Transient over a sequence of cycles (run in order; repeated cyclically up to ``total_s`` if given).

        One exact step per cycle (or per group of whole cycles of at most ``max_step_s``); the last cycle
        is cut at ``total_s``. Returns the representative temperatures after every step.
        """
        seq = [cycles] if isinstance(cycles, CycleLoad) else list(cycles)
        if not seq:
            raise PlantError("cycles: need at least one cycle")
        if total_s is not None and not (np.isfinite(total_s) and total_s > 0):
            raise PlantError(f"total_s: must be > 0 s, got {total_s}")
        state = self.initial_state(t_amb_c) if state0 is None else np.asarray(state0, dtype=float)
        period = sum(c.duration for c in seq)
        end = period if total_s is None else float(total_s)
        terms = [self._terms(c) for c in seq]
        t_amb = np.asarray(t_amb_c, dtype=float)
        group = 1
        if max_step_s is not None and len(seq) == 1:
            group = max(1, int(max_step_s // seq[0].duration))
        times, states = [0.0], [state]
        t, k = 0.0, 0
        while t < end - 1e-9:
            i = k % len(seq)
            h = min(seq[i].duration * group, end - t)
            state = self._step(state, self._powers(terms[i], state, t_amb), h, t_amb)
            t += h
            k += 1
            times.append(t)
            states.append(state)
        return PlantTransient(np.array(times), self.representative(np.array(states)), state)

    def simulate_batch(
        self,
        loads: Sequence[CycleLoad],
        t_amb_c: np.ndarray,
        duration_s: float,
        step_s: float = 20.0,
    ) -> np.ndarray:
        """Final node states (K, 3n) of K runs, each repeating its own cycle from ambient for ``duration_s``.

        Steps of ``step_s`` with cycle-averaged powers — the same approximation as :meth:`simulate`,
        with the temperature-dependent losses refreshed every step instead of every cycle.
        """
        if not (np.isfinite(duration_s) and duration_s > 0):
            raise PlantError(f"duration_s: must be > 0 s, got {duration_s}")
        if not (np.isfinite(step_s) and step_s > 0):
            raise PlantError(f"step_s: must be > 0 s, got {step_s}")
        terms = self._terms(loads)
        t_amb = np.asarray(t_amb_c, dtype=float)
        if t_amb.shape != (len(loads),):
            raise PlantError(f"t_amb_c: expected {len(loads)} ambients, got shape {t_amb.shape}")
        state = self.initial_state(t_amb)
        n_full, rest = divmod(duration_s, step_s)
        for h in [step_s] * int(n_full) + ([rest] if rest > 1e-9 else []):
            state = self._step(state, self._powers(terms, state, t_amb), h, t_amb)
        return state

    def steady_state(
        self,
        load: CycleLoad | np.ndarray,
        t_amb_c: float = 25.0,
        tol: float = 1e-11,
        max_iter: int = 1000,
    ) -> np.ndarray:
        """Stabilised node temperatures (°C), (3n,): the fixed point T = T_amb + L⁻¹P(T) of the cycle."""
        if not isinstance(load, CycleLoad):
            return t_amb_c + self._l_inv @ np.asarray(load, dtype=float)
        terms = self._terms(load)
        t_amb = np.asarray(t_amb_c, dtype=float)
        state = self.initial_state(t_amb_c)
        with np.errstate(over="ignore", invalid="ignore"):
            for _ in range(max_iter):
                new = t_amb_c + self._l_inv @ self._powers(terms, state, t_amb)
                if not np.all(np.isfinite(new)):
                    break
                if np.max(np.abs(new - state)) < tol:
                    return new
                state = new
        # (the diverging iterates swing to either sign: the node farthest from ambient is the one)
        far = np.abs(np.where(np.isfinite(state), state, np.inf) - np.max(t_amb))[: 2 * self.n]
        hottest = int(np.argmax(far) % self.n)
        raise PlantError(
            f"steady state: no fixed point — actuator {hottest + 1}'s losses grow with its temperature "
            "faster than it sheds heat (thermal runaway: a torque no motor sustains)"
        )

    # ----- the exact linear model ---------------------------------------------------------------------
    def linear_truth(self, horizon_s: float | None = None) -> LinearTruth:
        """A, B, γ of eq. (1) for the plant's linear part (exact when ``params.is_linear``).

        ``horizon_s``: the rise after that long from ambient, (1 − e^{Mt})·L⁻¹P, which is what a run of
        that duration measures; ``None``: the stabilised rise L⁻¹P. Copper resistance at t_ref, no Coulomb.
        """
        n = self.n
        gain = self._l_inv
        if horizon_s is not None:
            gain = self._step_matrices(horizon_s)[1].T
        rows = gain[n : 2 * n]  # the h nodes
        A = rows[:, :n] * self._k_cu[None, :]
        B = rows[:, 2 * n :] * self._fv[None, :]
        gamma = rows[:, n : 2 * n] @ self._brake
        return LinearTruth(A, B, gamma, horizon_s)


def _stack_loads(load: CycleLoad | Sequence[CycleLoad]) -> dict[str, np.ndarray]:
    """I, V, W (…, n) and powered (…,) arrays from one load or K loads."""
    if isinstance(load, CycleLoad):
        return {
            "I": load.mean_sq_torque,
            "V": load.mean_sq_velocity,
            "W": load.mean_abs_velocity,
            "powered": np.asarray(float(load.powered)),
        }
    loads = list(load)
    return {
        "I": np.array([c.mean_sq_torque for c in loads]),
        "V": np.array([c.mean_sq_velocity for c in loads]),
        "W": np.array([c.mean_abs_velocity for c in loads]),
        "powered": np.array([float(c.powered) for c in loads]),
    }
