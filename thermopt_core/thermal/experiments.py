"""Identification experiments on the simulated Rx90 (report §2.2): K diverse cyclic trajectories, each
repeated for 6 h on the simulated robot and thermal plant, read by a noisy temperature sensor.

Each excitation cycle moves every joint j with velocity q̇_j = v_j·f_s(2πk_jτ), τ = t/t_m ∈ [0, 1], k_j
whole back-and-forth strokes, then holds the start pose c for a pause. f_s is an odd, 2π-periodic shape
of peak 1: sin φ for s = 0, peakier sin φ·|sin φ|^(2|s|) for s < 0, flatter tanh(4s·sin φ)/tanh(4s) for
s > 0 — the same V_j then comes with different mean |q̇_j| (the Coulomb and iron losses the linear model
cannot see). The design is a seeded Latin hypercube over payload, pause fraction, motion time, ambient
and, per joint, peak speed, harmonic k_j (acceleration for a given speed, hence I_j against V_j), shape
and pose (gravity torques). Torques come from the robot's inverse dynamics (its true friction included),
sampled every 4 ms. By default the campaign is *targeted* (``design.py``): a cool pilot, then batches whose
pauses the model of the earlier runs chooses so that every point is driven near T_max in some runs.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidInput
from ..executor import Executor, LocalExecutor
from ..robot import CONTROLLER_PERIOD_S, Payload, RobotModel, simulated_hardware_rx90
from .design import CampaignPlan, choose_pause_fraction, paused_load, plan_campaign
from .identification import ThermalDataset, identify
from .plant import CycleLoad, ThermalPlant

__all__ = [
    "ExcitationTrajectory",
    "ExperimentResult",
    "ExperimentSettings",
    "design_excitations",
    "latin_hypercube",
    "run_experiments",
]

POINT_NAMES = tuple(f"J{j} motor" for j in range(1, 7))


@dataclass(frozen=True)
class ExperimentSettings:
    """How the identification campaign is run; every random number derives from ``seed``.

    Ranges are (low, high). ``speed_fraction`` is the peak joint speed over its limit; ``pause_fraction``
    the share of the cycle spent still; ``noise_k`` the sensor's Gaussian σ (K); ``step_s`` the plant's
    integration step over the 6 h (whole-cycle averages, losses refreshed each step).

    ``design`` "targeted" (default; ``thermopt_core/thermal/design.py``): a cool pilot of ``pilot_fraction``
    of the runs, then ``target_batches`` batches each designed with the model of the runs before it, every
    point the focus of some runs, targets from ``min_target_fraction`` of the way from ambient to
    ``t_max_c`` + ``target_overshoot_k`` up to that, no point predicted above ``t_max_c`` +
    ``cap_overshoot_k``; the first batch's targets and cap lowered by ``climb_k`` (its model extrapolates
    from the cool pilot), the later ones less, the last not at all.
    "random": every run drawn from the ranges alone (also used when K is too small to target).
    """

    n_runs: int = 100
    seed: int = 2006
    duration_s: float = 6 * 3600.0
    dt: float = CONTROLLER_PERIOD_S
    noise_k: float = 0.3
    payloads_kg: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    payload_offset_m: tuple[float, float] = (0.0, 0.08)
    t_amb_c: tuple[float, float] = (20.0, 25.0)
    speed_fraction: tuple[float, float] = (0.03, 0.9)
    pause_fraction: tuple[float, float] = (0.0, 0.8)
    motion_s: tuple[float, float] = (2.0, 8.0)
    max_harmonic: int = 8
    torque_margin: float = 0.95
    joint_margin_rad: float = 0.05
    step_s: float = 20.0
    design: str = "targeted"
    t_max_c: float = 80.0
    pilot_fraction: float = 0.3
    target_batches: int = 2
    min_target_fraction: float = 0.4
    target_overshoot_k: float = 3.0
    cap_overshoot_k: float = 6.0
    max_pause_fraction: float = 0.95
    climb_k: float = 8.0

    def __post_init__(self) -> None:
        if not (isinstance(self.n_runs, int | np.integer) and self.n_runs >= 1):
            raise InvalidInput(f"runs: must be an integer >= 1, got {self.n_runs!r}")
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise InvalidInput(f"duration_s: must be > 0 s, got {self.duration_s}")
        if not (np.isfinite(self.noise_k) and self.noise_k >= 0):
            raise InvalidInput(f"noise_k: must be >= 0 K, got {self.noise_k}")
        if not (0 < self.dt <= 0.05):
            raise InvalidInput(f"dt: must be in (0, 0.05] s, got {self.dt}")
        for name in ("t_amb_c", "speed_fraction", "pause_fraction", "motion_s", "payload_offset_m"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise InvalidInput(f"{name}: expected (low, high) with low <= high, got {(lo, hi)}")
        if not (0 < self.speed_fraction[0] and self.speed_fraction[1] < 1):
            raise InvalidInput(f"speed_fraction: must lie in (0, 1), got {self.speed_fraction}")
        if not (0 <= self.pause_fraction[0] and self.pause_fraction[1] < 1):
            raise InvalidInput(f"pause_fraction: must lie in [0, 1), got {self.pause_fraction}")
        if not self.payloads_kg or min(self.payloads_kg) < 0:
            raise InvalidInput(f"payloads_kg: need at least one payload >= 0 kg, got {self.payloads_kg}")
        if not (self.motion_s[0] > 0):
            raise InvalidInput(f"motion_s: must be > 0 s, got {self.motion_s}")
        if not (isinstance(self.max_harmonic, int | np.integer) and self.max_harmonic >= 1):
            raise InvalidInput(f"max_harmonic: must be an integer >= 1, got {self.max_harmonic!r}")
        if not (0 < self.torque_margin <= 1):
            raise InvalidInput(f"torque_margin: must lie in (0, 1], got {self.torque_margin}")
        if not (np.isfinite(self.step_s) and self.step_s > 0):
            raise InvalidInput(f"step_s: must be > 0 s, got {self.step_s}")
        if self.design not in ("targeted", "random"):
            raise InvalidInput(f"design: expected 'targeted' or 'random', got {self.design!r}")
        if not (np.isfinite(self.t_max_c) and self.t_max_c > self.t_amb_c[1]):
            raise InvalidInput(f"t_max_c: must be above the ambient range {self.t_amb_c}, got {self.t_max_c}")
        if not (0 < self.pilot_fraction < 1):
            raise InvalidInput(f"pilot_fraction: must lie in (0, 1), got {self.pilot_fraction}")
        if not (isinstance(self.target_batches, int | np.integer) and self.target_batches >= 1):
            raise InvalidInput(f"target_batches: must be an integer >= 1, got {self.target_batches!r}")
        if not (0 < self.min_target_fraction <= 1):
            raise InvalidInput(f"min_target_fraction: must lie in (0, 1], got {self.min_target_fraction}")
        if not (0 <= self.target_overshoot_k <= self.cap_overshoot_k < 50):
            raise InvalidInput(
                "target_overshoot_k, cap_overshoot_k: need 0 <= target <= cap < 50 K, got "
                f"{self.target_overshoot_k}, {self.cap_overshoot_k}"
            )
        if not (np.isfinite(self.climb_k) and 0 <= self.climb_k < 50):
            raise InvalidInput(f"climb_k: must lie in [0, 50) K, got {self.climb_k}")
        if not (0 <= self.max_pause_fraction < 1):
            raise InvalidInput(f"max_pause_fraction: must lie in [0, 1), got {self.max_pause_fraction}")


def velocity_shape(phi: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f_s(φ) and df_s/dφ of the stroke shape (module docstring), broadcast over φ and s ∈ [−1, 1]."""
    phi, s = np.broadcast_arrays(np.asarray(phi, dtype=float), np.asarray(s, dtype=float))
    sin, cos = np.sin(phi), np.cos(phi)
    f, df = np.empty_like(phi), np.empty_like(phi)
    flat = s > 1e-6
    peaky = ~flat
    # Each branch only where it applies: the fractional powers are the expensive part.
    r = 1 + 2 * np.abs(s[peaky])
    a = np.abs(sin[peaky]) ** (r - 1)
    f[peaky], df[peaky] = sin[peaky] * a, r * a * cos[peaky]
    beta = 4 * s[flat]
    th = np.tanh(beta * sin[flat])
    norm = np.tanh(beta)
    f[flat], df[flat] = th / norm, beta * cos[flat] * (1 - th**2) / norm
    return f, df


_PHI = np.linspace(0.0, 2 * np.pi, 4097)


@functools.lru_cache(maxsize=4096)
def _stroke_integral(s: float) -> tuple[np.ndarray, float]:
    """∫₀^φ f_s on the grid _PHI (2π-periodic, zero at 0 and 2π) and its peak ∫₀^π f_s."""
    f, _ = velocity_shape(_PHI, s)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(_PHI))])
    return cum, float(cum[_PHI.size // 2])


@dataclass(frozen=True)
class ExcitationTrajectory:
    """One excitation cycle: q̇_j = v_j·f_s(2πk_jτ) over ``motion_s``, then ``pause_s`` still at c.

    ``center`` c (the start and pause pose) and ``peak_speed`` v (n,) in rad and rad/s, ``harmonics`` k
    (n,) integers, ``shape`` s (n,) in [−1, 1], the flange ``payload`` and the run's ambient (°C).
    """

    center: np.ndarray
    peak_speed: np.ndarray
    harmonics: np.ndarray
    shape: np.ndarray
    motion_s: float
    pause_s: float
    payload: Payload
    t_amb_c: float

    @property
    def payload_kg(self) -> float:
        return self.payload.mass

    @property
    def cycle_s(self) -> float:
        return self.motion_s + self.pause_s

    @property
    def excursion(self) -> np.ndarray:
        """Largest displacement from c of each joint (rad), (n,): v·t_m/(2πk)·∫₀^π f_s."""
        peak = np.array([_stroke_integral(float(s))[1] for s in self.shape])
        return self.peak_speed * self.motion_s / (2 * np.pi * self.harmonics) * peak

    def sample(
        self, dt: float = CONTROLLER_PERIOD_S
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """t (N,) s over one cycle (step ≤ dt, both ends included) and q, q̇, q̈ (N, n)."""
        n_steps = max(2, int(np.ceil(self.cycle_s / dt - 1e-9)))
        t = np.linspace(0.0, self.cycle_s, n_steps + 1)
        tau = np.clip(t / self.motion_s, 0.0, 1.0)[:, None]
        moving = (t < self.motion_s)[:, None]
        rate = 2 * np.pi * self.harmonics / self.motion_s  # dφ/dt (rad/s), (n,)
        phi = rate * tau * self.motion_s
        f, df = velocity_shape(phi, self.shape[None, :])
        qd = np.where(moving, self.peak_speed * f, 0.0)
        qdd = np.where(moving, self.peak_speed * df * rate, 0.0)
        q = np.empty_like(qd)
        for j, s in enumerate(self.shape):
            cum, _ = _stroke_integral(float(s))
            q[:, j] = self.center[j] + self.peak_speed[j] / rate[j] * np.interp(
                np.mod(phi[:, j], 2 * np.pi), _PHI, cum
            )
        return t, q, qd, qdd


@dataclass(frozen=True)
class ExperimentResult:
    """The campaign: trajectories, their cycle loads, the plant's noiseless temperatures at the end of
    each run ``t_true_c`` (K, n) °C, and the ``dataset`` the sensor reported (noise added)."""

    settings: ExperimentSettings
    trajectories: tuple[ExcitationTrajectory, ...]
    loads: tuple[CycleLoad, ...]
    t_true_c: np.ndarray
    dataset: ThermalDataset = field(repr=False)

    def noiseless_dataset(self) -> ThermalDataset:
        """The same runs read by a perfect sensor."""
        ds = self.dataset
        return ThermalDataset(
            ds.mean_sq_torque,
            ds.mean_sq_velocity,
            ds.t_amb_c,
            self.t_true_c,
            ds.duration_s,
            ds.run,
            ds.point_names,
            ds.metadata | {"sensor_noise_k": 0.0},
            ds.mean_abs_velocity,
        )


def latin_hypercube(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """Stratified design in [0, 1)^d, (n, d): each column has exactly one point in each of n strata."""
    strata = np.argsort(rng.random((d, n)), axis=1).T
    return (strata + rng.random((n, d))) / n


def design_excitations(
    robot: RobotModel, settings: ExperimentSettings, rng: np.random.Generator
) -> list[ExcitationTrajectory]:
    """K trajectories within joint ranges, speeds ≤ 90 % of the limits and ``torque_margin``·peak torques."""
    robots: dict[Payload, RobotModel] = {}
    return [
        _within_torque_limits(_carrying(robot, tr.payload, robots), tr, settings)
        for tr in _draw_excitations(robot, settings, rng)
    ]


def _draw_excitations(
    robot: RobotModel,
    settings: ExperimentSettings,
    rng: np.random.Generator,
    plan: CampaignPlan | None = None,
) -> list[ExcitationTrajectory]:
    """The random part of :func:`design_excitations` (every draw of ``rng``): trajectories within the joint
    ranges, before their speeds are lowered under the torque limits (deterministic, per trajectory).
    ``plan`` gives per-run speed and pause ranges (default: the settings' for every run)."""
    n = robot.n_joints
    k = settings.n_runs
    u = latin_hypercube(k, 5 + 4 * n, rng)
    lo_q = robot.lower + settings.joint_margin_rad
    hi_q = robot.upper - settings.joint_margin_rad
    span = hi_q - lo_q
    vmax = robot.velocity_limit
    payloads = np.asarray(settings.payloads_kg, dtype=float)
    out = []
    for r in range(k):
        mass = float(payloads[min(int(u[r, 0] * payloads.size), payloads.size - 1)])
        offset = settings.payload_offset_m[0] + u[r, 4 + 4 * n] * np.diff(settings.payload_offset_m)[0]
        # Off the J6 axis, so that joint 6 carries gravity torque: otherwise its torque is inertia plus
        # viscous friction, both ∝ speed, and I_6 ∝ V_6 cannot tell A from B.
        payload = Payload(mass, com=(offset, 0.0, 0.05)) if mass > 0 else Payload()
        p_lo, p_hi = settings.pause_fraction if plan is None else plan.pause_range[r]
        pause_frac = p_lo + u[r, 1] * (p_hi - p_lo)
        t_m = settings.motion_s[0] + u[r, 2] * np.diff(settings.motion_s)[0]
        t_amb = settings.t_amb_c[0] + u[r, 3] * np.diff(settings.t_amb_c)[0]
        lo_s, hi_s = settings.speed_fraction if plan is None else plan.speed_range[r].T
        speed = (lo_s + u[r, 4 : 4 + n] * (hi_s - lo_s)) * vmax
        harm = 1 + np.minimum(
            (u[r, 4 + n : 4 + 2 * n] * settings.max_harmonic).astype(int), settings.max_harmonic - 1
        )
        shape = 2 * u[r, 4 + 3 * n : 4 + 4 * n] - 1
        pause_s = pause_frac / (1 - pause_frac) * t_m
        traj = ExcitationTrajectory(np.zeros(n), speed, harm, shape, t_m, pause_s, payload, t_amb)
        # Raise k until the stroke fits in the joint's range (the excursion falls as 1/k).
        harm = np.maximum(harm, np.ceil(harm * traj.excursion / span - 1e-12)).astype(int)
        traj = replace(traj, harmonics=harm)
        center = lo_q + u[r, 4 + 2 * n : 4 + 3 * n] * (span - traj.excursion)
        traj = replace(traj, center=center)
        out.append(traj)
    return out


def _within_torque_limits(
    robot: RobotModel, traj: ExcitationTrajectory, settings: ExperimentSettings
) -> ExcitationTrajectory:
    """Slow down the joints until every torque stays under ``torque_margin``·peak torque."""
    limit = settings.torque_margin * robot.peak_torque
    for _ in range(40):
        t, q, qd, qdd = traj.sample(settings.dt)
        peak = np.abs(robot.inverse_dynamics(q, qd, qdd)).max(axis=0)
        over = peak > limit
        if not over.any():
            return traj
        # Slower strokes of the same shape and count: the excursion shrinks with the speed, so c stays
        # valid. The other joints slow a little too: an excess may come from their inertial coupling.
        factor = np.where(over, np.clip(0.97 * limit / peak, 0.5, 0.9), 0.95)
        traj = replace(traj, peak_speed=traj.peak_speed * factor)
    raise InvalidInput(
        "excitation: could not bring the torques under the peak limits (gravity alone too high?)"
    )


def _carrying(robot: RobotModel, payload: Payload, cache: dict[Payload, RobotModel]) -> RobotModel:
    """``robot`` with ``payload``, memoised in ``cache`` (replays of a campaign reuse them)."""
    if payload not in cache:
        cache[payload] = robot.with_payload(payload)
    return cache[payload]


def cycle_load(robot: RobotModel, traj: ExcitationTrajectory, dt: float = CONTROLLER_PERIOD_S) -> CycleLoad:
    """The cycle's loss-relevant means: torques by inverse dynamics with the payload, sampled every ``dt``."""
    r = robot if robot.payload == traj.payload else robot.with_payload(traj.payload)
    t, q, qd, qdd = traj.sample(dt)
    return CycleLoad.from_traces(t, r.inverse_dynamics(q, qd, qdd), qd)


def run_experiments(
    settings: ExperimentSettings | None = None,
    plant: ThermalPlant | None = None,
    robot: RobotModel | None = None,
    trajectories: Sequence[ExcitationTrajectory] | None = None,
    loads: Sequence[CycleLoad] | None = None,
    executor: Executor | None = None,
    chunk_size: int = 10,
) -> ExperimentResult:
    """Design (unless given) and run the campaign: each cycle repeated ``duration_s`` from ambient on the
    plant, the temperature then read with Gaussian noise of σ = ``noise_k``.

    ``robot`` is the robot that runs the trajectories (default: the simulated cell's hardware, whose
    friction the planner's catalogue model does not know); ``plant`` defaults to :func:`default_plant` of
    that robot (its gear losses are that robot's friction).
    ``trajectories`` and their ``loads`` from an earlier result replay the same campaign on another plant.

    Every random number (the design's draws, the sensor noise) is drawn here. The per-trajectory work —
    lowering its speeds under the torque limits, its inverse dynamics on the 4 ms grid (≈ 30 ms a run, 96 %
    of a campaign) — runs in chunks of ``chunk_size`` trajectories mapped on ``executor`` (default: serially
    in this process); the plant then simulates every run here in one batch per stage of the design
    (≈ 0.1 s per 100 runs: per
    chunk it would cost the per-step overhead once per chunk, and its last bits would depend on the
    chunking). Each chunk's work is deterministic and row by row, so the result for a seed is the same
    to the bit whatever the executor and ``chunk_size``, given the same numpy, Pinocchio and CPU kind on
    the workers.
    """
    settings = settings or ExperimentSettings()
    if not (isinstance(chunk_size, int | np.integer) and chunk_size >= 1):
        raise InvalidInput(f"chunk_size: must be an integer >= 1, got {chunk_size!r}")
    robot = robot or simulated_hardware_rx90()
    if plant is None:
        from .defaults import default_plant

        plant = default_plant(robot)
    design_seq, noise_seq = np.random.SeedSequence(settings.seed).spawn(2)
    noise_rng = np.random.default_rng(noise_seq)
    limit_torques = trajectories is None
    plan = None
    if trajectories is None:
        rng = np.random.default_rng(design_seq)
        if settings.design == "targeted":
            plan = _plan(settings, robot.n_joints, rng)
        trajectories = _draw_excitations(robot, settings, rng, plan)
    trajectories = tuple(trajectories)
    if not trajectories:
        raise InvalidInput("trajectories: need at least one trajectory")
    if loads is not None and len(loads) != len(trajectories):
        raise InvalidInput(f"loads: {len(loads)} loads for {len(trajectories)} trajectories")

    def per_trajectory(motion_only: bool) -> tuple[tuple, list, list]:
        spec = _RobotSpec.of(robot)
        chunks = [
            _TrajectoryChunk(
                spec, settings, trajectories[i : i + chunk_size], limit_torques, True, motion_only
            )
            for i in range(0, len(trajectories), chunk_size)
        ]
        if executor is None:
            with LocalExecutor() as serial:
                outs = serial.map(_run_chunk, chunks)
        else:
            outs = executor.map(_run_chunk, chunks)
        trajs = tuple(tr for out in outs for tr in out[0])
        return trajs, [ld for out in outs for ld in out[1]], [g for out in outs for g in (out[2] or ())]

    if plan is not None:
        trajectories, motions, holds = per_trajectory(motion_only=True)
        trajectories, loads, t_true, t_meas = _run_targeted(
            settings, plant, plan, trajectories, motions, holds, noise_rng
        )
    else:
        if limit_torques or loads is None:
            trajs, new_loads, _ = per_trajectory(motion_only=False)
            trajectories = trajs if limit_torques else trajectories
            loads = new_loads if loads is None else loads
        assert loads is not None
        t_amb = np.array([tr.t_amb_c for tr in trajectories])
        t_true = plant.representative(
            plant.simulate_batch(loads, t_amb, settings.duration_s, settings.step_s)
        )
        t_meas = _read_sensor(t_true, settings.noise_k, noise_rng)
    k = len(trajectories)
    dataset = ThermalDataset(
        mean_sq_torque=np.array([ld.mean_sq_torque for ld in loads]),
        mean_sq_velocity=np.array([ld.mean_sq_velocity for ld in loads]),
        t_amb_c=np.array([tr.t_amb_c for tr in trajectories]),
        t_meas_c=t_meas,
        duration_s=np.full(k, settings.duration_s),
        point_names=POINT_NAMES[: plant.n],
        metadata={
            "source": f"simulated, seed {settings.seed}",
            "runs": k,
            "duration_h": settings.duration_s / 3600,
            "payloads_kg": list(settings.payloads_kg),
            "plant_linear": plant.params.is_linear,
            "design": "targeted" if plan is not None else "random",
            "sensor_noise_k": settings.noise_k,
        },
        mean_abs_velocity=np.array([ld.mean_abs_velocity for ld in loads]),
    )
    return ExperimentResult(settings, tuple(trajectories), tuple(loads), t_true, dataset)


def _read_sensor(t_true: np.ndarray, sigma_k: float, rng: np.random.Generator) -> np.ndarray:
    """The sensor's reading of the plant's temperatures (K', m): Gaussian noise of σ = ``sigma_k``."""
    return t_true + rng.normal(0.0, sigma_k, t_true.shape) if sigma_k > 0 else t_true.copy()


def _plan(settings: ExperimentSettings, n: int, rng: np.random.Generator) -> CampaignPlan | None:
    return plan_campaign(
        settings.n_runs,
        n,
        settings.speed_fraction,
        settings.pause_fraction,
        settings.pilot_fraction,
        settings.target_batches,
        settings.min_target_fraction,
        rng,
    )


def _run_targeted(
    settings: ExperimentSettings,
    plant: ThermalPlant,
    plan: CampaignPlan,
    trajectories: tuple[ExcitationTrajectory, ...],
    motions: list[CycleLoad],
    holds: list[np.ndarray],
    noise_rng: np.random.Generator,
) -> tuple[tuple[ExcitationTrajectory, ...], list[CycleLoad], np.ndarray, np.ndarray]:
    """Run the plan's stages in order (design.py): the pilot with its drawn pauses, then each batch with the
    pauses the model of every earlier run chooses. Returns the final trajectories, loads, true and measured
    temperatures (K, m)."""
    k = len(trajectories)
    trajs = list(trajectories)
    loads: list[CycleLoad | None] = [None] * k
    t_true = np.zeros((k, plant.n))
    t_meas = np.zeros((k, plant.n))
    t_amb = np.array([tr.t_amb_c for tr in trajs])
    model = None
    for stage in range(plan.n_stages):
        idx = np.flatnonzero(plan.stage == stage)
        n_batches = plan.n_stages - 1
        climb = settings.climb_k * (n_batches - stage) / max(n_batches - 1, 1) if stage else 0.0
        for r in idx:
            pause_s = trajs[r].pause_s
            if model is not None:
                f = int(plan.focus[r])
                top = settings.t_max_c + settings.target_overshoot_k - climb - t_amb[r]
                p = choose_pause_fraction(
                    model,
                    motions[r],
                    holds[r],
                    f,
                    float(plan.target_fraction[r] * top),
                    settings.t_max_c + settings.cap_overshoot_k - climb - t_amb[r],
                    settings.max_pause_fraction,
                )
                pause_s = p / (1 - p) * trajs[r].motion_s
                trajs[r] = replace(trajs[r], pause_s=pause_s)
            loads[r] = paused_load(motions[r], holds[r], pause_s)
        batch = [loads[r] for r in idx]
        final = plant.simulate_batch(batch, t_amb[idx], settings.duration_s, settings.step_s)
        t_true[idx] = plant.representative(final)
        t_meas[idx] = _read_sensor(t_true[idx], settings.noise_k, noise_rng)
        done = np.flatnonzero(plan.stage <= stage)
        seen = ThermalDataset(
            np.array([loads[r].mean_sq_torque for r in done]),
            np.array([loads[r].mean_sq_velocity for r in done]),
            t_amb[done],
            t_meas[done],
            np.full(done.size, settings.duration_s),
        )
        model = identify(seen, folds=0, t_max_c=1e6, t_amb_c=0.0).model
    return tuple(trajs), [ld for ld in loads if ld is not None], t_true, t_meas


# ----- the chunks of a campaign, as shipped to an executor's workers ----------------------------------------
@dataclass(frozen=True)
class _RobotSpec:
    """What rebuilds a :class:`RobotModel` in another process: the robot holds Pinocchio data and a thread
    pool, which do not pickle; its Pinocchio model (serialised exactly), actuators and payload do."""

    model: Any
    urdf_path: Path
    gear_ratio: np.ndarray
    rated_torque: np.ndarray
    payload: Payload
    bare_flange_inertia: Any

    @classmethod
    def of(cls, robot: RobotModel) -> _RobotSpec:
        return cls(
            robot.model,
            robot.urdf_path,
            robot.gear_ratio,
            robot.rated_torque,
            robot.payload,
            robot._bare_flange_inertia,
        )

    def build(self) -> RobotModel:
        return RobotModel(
            self.model.copy(),
            self.urdf_path,
            self.gear_ratio,
            self.rated_torque,
            self.payload,
            self.bare_flange_inertia,
        )


@dataclass(frozen=True)
class _TrajectoryChunk:
    """Consecutive trajectories of a campaign, to bring under the torque limits (``limit_torques``) and/or
    to turn into cycle loads by inverse dynamics on ``robot`` (``loads``)."""

    robot: _RobotSpec
    settings: ExperimentSettings
    trajectories: tuple[ExcitationTrajectory, ...]
    limit_torques: bool
    loads: bool
    motion_only: bool = False


def _run_chunk(
    chunk: _TrajectoryChunk,
) -> tuple[tuple[ExcitationTrajectory, ...], tuple[CycleLoad, ...] | None, tuple[np.ndarray, ...] | None]:
    """The per-trajectory part of :func:`run_experiments` for one chunk (module-level: executors pickle it):
    the trajectories (as given unless ``limit_torques``), their loads (None unless ``loads``; of the motion
    alone if ``motion_only``) and, if ``motion_only``, the torques (n,) holding the pause pose."""
    s = chunk.settings
    robot = chunk.robot.build()
    robots: dict[Payload, RobotModel] = {}
    trajs = chunk.trajectories
    if chunk.limit_torques:
        trajs = tuple(_within_torque_limits(_carrying(robot, tr.payload, robots), tr, s) for tr in trajs)
    if not chunk.loads:
        return trajs, None, None
    if not chunk.motion_only:
        return trajs, tuple(cycle_load(_carrying(robot, tr.payload, robots), tr, s.dt) for tr in trajs), None
    motions = tuple(
        cycle_load(_carrying(robot, tr.payload, robots), replace(tr, pause_s=0.0), s.dt) for tr in trajs
    )
    holds = tuple(_hold_torque(_carrying(robot, tr.payload, robots), tr) for tr in trajs)
    return trajs, motions, holds


def _hold_torque(robot: RobotModel, traj: ExcitationTrajectory) -> np.ndarray:
    """The joint torques (n,) N·m standing still at the pause pose c (the robot carries the payload)."""
    z = np.zeros((1, traj.center.size))
    return robot.inverse_dynamics(traj.center[None, :], z, z)[0]
