"""Seeded random valid tasks: cells nobody tuned for (issue 14).

:func:`generate_case` draws a cyclic task in the documented format (``docs/tasks.md``) from one
seed: 2–12 motions between joint-space poses sampled inside the ranges (away from the limits,
the stretched elbow, the wrist and shoulder singularities and the floor), straight and via-point
paths, 0–3 parts gripped with a declared, under-declared or over-declared mass, PLC waits of
both distributions, pauses. It then runs the **nominal cycle** on a noise-free
:class:`SimulatedCell` and keeps only a task whose nominal cycle runs within the robot's limits:
no torque event, joint velocities and true torques under their limits with room for sensor
noise (its descriptors are lowered, then the task redrawn, from the same seed).

A task has no T_max of its own (the CLI's ``--t-max``): the case chooses one. A one-factor
derating of every descriptor, run on the same noise-free cell, finds the fastest uniform cycle
the torques allow and its stabilised temperature T_fast. A **thermally bound** case puts T_max
between the nominal's temperature and T_fast, so the thermal constraint binds before the torques
do; a **torque-bound** case keeps the motors' 80 °C when T_fast stays below it. The case states
which (``bound``) and its figures (``nominal``).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

import numpy as np

from ..errors import InvalidInput
from ..robot import RobotModel, default_rx90
from ..thermal import ThermalModel
from .protocol import CycleCommand
from .simulator import CellSettings, SimulatedCell
from .task import MIN_DESCRIPTOR_PCT, Descriptor, Task, TaskError, load_task

__all__ = [
    "GeneratorOptions",
    "NominalFigures",
    "GeneratedCase",
    "GenerationError",
    "generate_case",
    "generate_cases",
    "generate_task",
    "generate_tasks",
]

Bound = Literal["thermal", "torque", "hardware"]
_HW_MAX = {"accel": 300.0, "vel": 100.0, "decel": 300.0}


class GenerationError(RuntimeError):
    """No valid task was found within the draws allowed for a seed."""


@dataclass(frozen=True)
class GeneratorOptions:
    """What the generator may draw (fractions are probabilities per motion or per task)."""

    min_motions: int = 2
    max_motions: int = 12
    bound: Literal["thermal", "torque"] | None = None  # None: thermal with ``p_thermal``
    p_thermal: float = 0.4
    p_via: float = 0.3  # a motion through 1–2 via points
    p_pause: float = 0.25  # a pause after a motion
    p_wait: float = 0.3  # a PLC wait after a motion
    max_parts: int = 3
    mass_kg: tuple[float, float] = (0.5, 9.0)
    # Declared as the truth / under (0–60 % of it) / over (120–180 %).
    declaration_weights: tuple[float, float, float] = (0.4, 0.35, 0.25)
    t_max_c: float = 80.0  # the motors' limit; thermally bound cases go below
    # Room the nominal cycle keeps: true peak torque ≤ this fraction of each joint's peak (sensor
    # noise and the optimiser's allowance), T ≤ T_max − nominal_margin_k.
    nominal_torque_fraction: float = 0.9
    nominal_margin_k: float = 2.0
    # T_max of a thermal case: nominal + margin + u·(T_fast − nominal − 2·margin), u in this range.
    thermal_position: tuple[float, float] = (0.25, 0.75)
    # A thermal case's T_max below its nominal's temperature (a tight limit on a hot task: the
    # optimisers must slow it down): T_max = T_slow + margin + u·(T_nom − T_slow − 2·margin), T_slow
    # the cycle at half the nominal descriptors. Off by default: the seeded sets stay as they were.
    hot_nominal: bool = False
    hot_slow_factor: float = 0.5
    max_draws: int = 40

    def __post_init__(self) -> None:
        if not 2 <= self.min_motions <= self.max_motions:
            raise InvalidInput(
                f"min_motions, max_motions: need 2 <= min <= max, got {self.min_motions}, {self.max_motions}"
            )
        if self.bound not in (None, "thermal", "torque"):
            raise InvalidInput(f"bound: 'thermal', 'torque' or None, got {self.bound!r}")
        for name in ("p_thermal", "p_via", "p_pause", "p_wait"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InvalidInput(f"{name}: a probability in [0, 1], got {getattr(self, name)}")
        lo, hi = self.mass_kg
        if not 0 < lo <= hi <= 50:
            raise InvalidInput(f"mass_kg: need 0 < low <= high <= 50, got {self.mass_kg}")


@dataclass(frozen=True)
class NominalFigures:
    """The noise-free nominal cycle and the fastest uniform derating, as the generator checked them."""

    cycle_time_s: float  # PLC waits at their mean
    max_temperature_c: float  # max over points of max(true stabilised, identified model)
    torque_fraction: float  # max over the cycle of |Γ_true| / Γ_peak
    velocity_fraction: float  # max over the cycle of |q̇| / q̇_max
    fast_factor: float  # the largest common descriptor factor the true torques allow
    fast_cycle_time_s: float
    fast_temperature_c: float  # max over points at that factor (true stabilised, model)


@dataclass(frozen=True)
class GeneratedCase:
    """A generated task with the T_max it is meant for and what binds at its uniform optimum."""

    seed: int
    task: Task
    t_max_c: float
    bound: Bound
    nominal: NominalFigures
    draws: int  # tasks drawn before this one passed (1 = the first)
    variants: dict[str, Any] = field(default_factory=dict)  # what was drawn, for coverage checks

    def to_json(self) -> str:
        """The task document the CLI reads (``--task FILE``; run it with ``--t-max``)."""
        return task_json(self.task)

    def to_dict(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "t_max_c": self.t_max_c,
            "bound": self.bound,
            "nominal": asdict(self.nominal),
            "draws": self.draws,
            "variants": self.variants,
            "task": json.loads(self.to_json()),
        }


def task_json(task: Task) -> str:
    """A task as the JSON document :func:`~thermopt_core.cell.load_task` reads back unchanged."""
    return task.model_dump_json(exclude_none=True, indent=2)


# ----- poses --------------------------------------------------------------------------------
# Sampling box (rad), controller convention (q = 0: arm vertical; q3 = 0: elbow stretched).
_Q_BOX = np.array(
    [
        [-2.3, 2.3],
        [-1.7, 0.4],
        [-2.2, -0.35],
        [-1.6, 1.6],
        [-1.5, 1.5],
        [-2.0, 2.0],
    ]
)
_LIMIT_MARGIN = 0.08  # fraction of each joint's range kept free at poses and on paths
_MIN_WRIST = 0.3  # |q5| (rad): away from the wrist singularity
_MIN_RADIUS = 0.3  # flange distance from the J1 axis (m): away from the shoulder singularity
_Z_RANGE = (0.05, 1.25)  # flange height above the mounting face (m)


def _inside(robot: RobotModel, q: np.ndarray) -> bool:
    """q (K, 6) inside every range with the margin."""
    span = robot.upper - robot.lower
    lo, hi = robot.lower + _LIMIT_MARGIN * span, robot.upper - _LIMIT_MARGIN * span
    return bool(np.all(np.atleast_2d(q) >= lo) and np.all(np.atleast_2d(q) <= hi))


def _good_pose(robot: RobotModel, q: np.ndarray) -> bool:
    if not _inside(robot, q) or abs(q[4]) < _MIN_WRIST:
        return False
    p = robot.flange_position(q)
    return bool(np.hypot(p[0], p[1]) >= _MIN_RADIUS and _Z_RANGE[0] <= p[2] <= _Z_RANGE[1])


def _draw_pose(rng: np.random.Generator, robot: RobotModel, near: np.ndarray | None = None) -> np.ndarray:
    """A good pose: uniform in the box, or near ``near`` (an approach above a station)."""
    for _ in range(500):
        if near is None:
            q = rng.uniform(_Q_BOX[:, 0], _Q_BOX[:, 1])
        else:
            q = near + rng.normal(0.0, [0.05, 0.25, 0.25, 0.1, 0.2, 0.1])
        if _good_pose(robot, q) and (near is None or np.max(np.abs(q - near)) > 0.05):
            return np.round(q, 4)
    raise GenerationError("no pose inside the ranges away from the singularities in 500 draws")


def _via_points(
    rng: np.random.Generator, robot: RobotModel, a: np.ndarray, b: np.ndarray
) -> list[np.ndarray]:
    """1–2 via points between a and b, lifted (q2 towards the vertical) and jittered."""
    k = int(rng.integers(1, 3))
    out = []
    for i in range(k):
        s = (i + 1) / (k + 1)
        q = a + s * (b - a) + rng.normal(0.0, [0.15, 0.1, 0.1, 0.1, 0.1, 0.1])
        q[1] += rng.uniform(0.1, 0.35)  # lift: the upper arm towards the vertical
        q = np.clip(
            q,
            robot.lower + 0.1 * (robot.upper - robot.lower),
            robot.upper - 0.1 * (robot.upper - robot.lower),
        )
        out.append(np.round(q, 4))
    return out


# ----- the task ----------------------------------------------------------------------------
def _descriptor(rng: np.random.Generator) -> dict[str, float]:
    return {
        "accel": float(np.round(rng.uniform(15, 60), 1)),
        "vel": float(np.round(rng.uniform(20, 70), 1)),
        "decel": float(np.round(rng.uniform(15, 60), 1)),
    }


def _plc_wait(rng: np.random.Generator, name: str) -> dict[str, Any]:
    dist = "normal" if rng.random() < 0.5 else "uniform"
    mean = float(np.round(rng.uniform(0.3, 2.0), 2))
    std = float(np.round(mean * rng.uniform(0.05, 0.5), 3))
    wait: dict[str, Any] = {
        "kind": "plc_wait",
        "name": name,
        "mean_s": mean,
        "std_s": std,
        "distribution": dist,
    }
    if rng.random() < 0.6:
        wait["min_s"] = float(np.round(max(0.0, mean - rng.uniform(0.5, 2.0) * std), 3))
    return wait


def _parts(rng: np.random.Generator, n_motions: int, opts: GeneratorOptions) -> list[tuple[int, int]]:
    """(grip gap, release gap) per part, gaps 0..n (gap k: after motion k, 0: before the first)."""
    n_parts = int(rng.integers(0, min(opts.max_parts, (n_motions + 1) // 2) + 1))
    gaps = np.sort(rng.choice(n_motions + 1, size=2 * n_parts, replace=False))
    return [(int(gaps[2 * i]), int(gaps[2 * i + 1])) for i in range(n_parts)]


def _gripper(rng: np.random.Generator, opts: GeneratorOptions, name: str) -> tuple[dict[str, Any], str]:
    mass = float(np.round(rng.uniform(*opts.mass_kg), 2))
    kind = str(
        rng.choice(
            ["declared", "under", "over"],
            p=np.asarray(opts.declaration_weights) / sum(opts.declaration_weights),
        )
    )
    grip: dict[str, Any] = {
        "kind": "gripper",
        "name": name,
        "action": "grip",
        "mass_kg": mass,
        "com_offset_m": float(np.round(rng.uniform(0.02, 0.15), 3)),
        "duration_s": float(np.round(rng.uniform(0.1, 0.4), 2)),
    }
    if kind == "under":
        grip["declared_mass_kg"] = (
            0.0 if rng.random() < 0.4 else float(np.round(mass * rng.uniform(0.1, 0.6), 2))
        )
    elif kind == "over":
        grip["declared_mass_kg"] = float(min(50.0, np.round(mass * rng.uniform(1.2, 1.8), 2)))
    return grip, kind


def _draw_document(
    rng: np.random.Generator, robot: RobotModel, opts: GeneratorOptions, seed: int
) -> tuple[dict[str, Any], dict[str, Any]]:
    """A task document and what was drawn (motions, paths, declarations, waits, pauses)."""
    n = int(rng.integers(opts.min_motions, opts.max_motions + 1))
    # Stations: a tour home → p1 → … → p_{n−1} → home; some poses are approaches near the previous one.
    poses = {"home": _draw_pose(rng, robot)}
    tour = ["home"]
    for k in range(1, n):
        prev = poses[tour[-1]]
        near = prev if (k > 1 and rng.random() < 0.3) else None
        name = f"p{k}"
        poses[name] = _draw_pose(rng, robot, near)
        tour.append(name)
    tour.append("home")
    same_descriptor = rng.random() < 0.5
    shared = _descriptor(rng)
    parts = _parts(rng, n, opts)
    grips = {g: i for i, (g, _) in enumerate(parts)}
    releases = {r: i for i, (_, r) in enumerate(parts)}
    variants: dict[str, Any] = {"motions": n, "via": 0, "joint": 0, "declared": [], "waits": [], "pauses": 0}
    cycle: list[dict[str, Any]] = []

    def gap(k: int) -> None:
        if k in releases:
            cycle.append(
                {
                    "kind": "gripper",
                    "name": f"release_{releases[k] + 1}",
                    "action": "release",
                    "duration_s": float(np.round(rng.uniform(0.1, 0.3), 2)),
                }
            )
        if k in grips:
            grip, kind = _gripper(rng, opts, f"grip_{grips[k] + 1}")
            cycle.append(grip)
            variants["declared"].append(kind)
        if rng.random() < opts.p_wait:
            wait = _plc_wait(rng, f"wait_{k}")
            cycle.append(wait)
            variants["waits"].append(wait["distribution"])
        if rng.random() < opts.p_pause:
            cycle.append(
                {
                    "kind": "pause",
                    "name": f"pause_{k}",
                    "duration_s": float(np.round(rng.uniform(0.1, 1.0), 2)),
                }
            )
            variants["pauses"] += 1

    gap(0)
    for k in range(n):
        a, b = tour[k], tour[k + 1]
        motion: dict[str, Any] = {
            "kind": "motion",
            "name": f"m{k + 1}_{a}_{b}",
            "target": b,
            "descriptor": shared if same_descriptor else _descriptor(rng),
        }
        if rng.random() < opts.p_via:
            vias = _via_points(rng, robot, poses[a], poses[b])
            names = []
            for i, q in enumerate(vias):
                poses[f"v{k + 1}_{i + 1}"] = q
                names.append(f"v{k + 1}_{i + 1}")
            motion |= {"path": "via", "via": names}
            variants["via"] += 1
        else:
            variants["joint"] += 1
        cycle.append(motion)
        gap(k + 1)
    doc = {
        "name": f"generated_{seed}",
        "description": f"Random task drawn by thermopt_core.cell.generate from seed {seed}.",
        "poses": {k: [float(x) for x in v] for k, v in poses.items()},
        "start": "home",
        "cycle": cycle,
    }
    return doc, variants


# ----- the checks --------------------------------------------------------------------------
@dataclass(frozen=True)
class _Cycle:
    cycle_time_s: float
    temperature_c: np.ndarray  # per point, max(true stabilised, identified model)
    torque_fraction: float
    velocity_fraction: float
    events: tuple[str, ...]


def _scaled(d: Descriptor, f: float) -> Descriptor:
    """Every field × f, capped at the hardware maxima (and, slowed, floored at the controller's least)."""
    if f < 1.0:
        return Descriptor(
            **{k: max(getattr(d, k) * f, MIN_DESCRIPTOR_PCT) for k in ("accel", "vel", "decel")}
        )
    return Descriptor(**{k: min(getattr(d, k) * f, _HW_MAX[k]) for k in ("accel", "vel", "decel")})


def _run(cell: SimulatedCell, task: Task, thermal: ThermalModel, robot: RobotModel, factor: float) -> _Cycle:
    """One noise-free cycle with every descriptor × factor: its truth and the identified model's view."""
    command = CycleCommand.bang_zero_bang([_scaled(m.descriptor, factor) for _, m in task.motions])
    m = cell.execute(command)
    predicted = thermal.predict_cycle(m.t, m.torque, m.qd)
    temperature = np.maximum(m.truth.stabilised_c, predicted)
    torque = float(np.max(np.abs(m.torque) / robot.peak_torque))
    velocity = float(np.max(np.abs(m.qd) / robot.velocity_limit))
    return _Cycle(m.cycle_time_s, temperature, torque, velocity, m.events)


def _check_limits(c: _Cycle, opts: GeneratorOptions) -> bool:
    return not c.events and c.torque_fraction <= opts.nominal_torque_fraction and c.velocity_fraction <= 1.0


def _fastest_uniform(
    cell: SimulatedCell, task: Task, thermal: ThermalModel, robot: RobotModel, f_max: float
) -> tuple[float, _Cycle]:
    """The largest common factor in [1, f_max] whose true torques stay under the peaks (bisection, log f)."""
    top = _run(cell, task, thermal, robot, f_max)
    if not top.events and top.torque_fraction <= 1.0:
        return f_max, top
    lo, hi = 0.0, math.log(f_max)
    best = _run(cell, task, thermal, robot, 1.0)
    for _ in range(9):
        mid = 0.5 * (lo + hi)
        c = _run(cell, task, thermal, robot, math.exp(mid))
        if not c.events and c.torque_fraction <= 1.0:
            lo, best = mid, c
        else:
            hi = mid
    return math.exp(lo), best


def _max_factor(task: Task) -> float:
    """The factor past which every descriptor field sits at its hardware maximum."""
    return max(
        _HW_MAX[k] / getattr(m.descriptor, k) for _, m in task.motions for k in ("accel", "vel", "decel")
    )


def _lowered(doc: dict[str, Any], factor: float) -> dict[str, Any]:
    out = json.loads(json.dumps(doc))
    for seg in out["cycle"]:
        if seg["kind"] == "motion":
            seg["descriptor"] = {
                k: float(np.round(max(v * factor, 5.0), 1)) for k, v in seg["descriptor"].items()
            }
    return out


def _round_up(x: float, step: float = 0.5) -> float:
    return math.ceil(x / step) * step


def generate_case(seed: int, **options: Any) -> GeneratedCase:
    """A valid task from ``seed`` (bit-identical per seed and options), its T_max and what binds."""
    from ..thermal.defaults import default_thermal_model

    try:
        opts = GeneratorOptions(**options)
    except TypeError as exc:
        names = ", ".join(f.name for f in fields(GeneratorOptions))
        raise InvalidInput(f"options: {exc} (known: {names})") from None
    robot = default_rx90()
    thermal = default_thermal_model()
    rng = np.random.default_rng([seed, 14])
    settings = CellSettings(noise=False, plc_jitter=False)
    for draw in range(1, opts.max_draws + 1):
        try:
            doc, variants = _draw_document(rng, robot, opts, seed)
        except GenerationError:
            continue
        wanted = opts.bound or ("thermal" if rng.random() < opts.p_thermal else "torque")
        u = float(rng.uniform(*opts.thermal_position))
        case = _checked(doc, variants, wanted, u, robot, thermal, settings, opts, seed, draw)
        if case is not None:
            return case
    raise GenerationError(f"seed {seed}: no valid task in {opts.max_draws} draws")


def _checked(doc, variants, wanted, u, robot, thermal, settings, opts, seed, draw) -> GeneratedCase | None:
    """The case of a drawn document, or None when no T_max / descriptors make it valid."""
    for lowering in (1.0, 0.7, 0.5):
        try:
            task = load_task(_lowered(doc, lowering) if lowering != 1.0 else doc)
            motions = task.resolve(robot)
        except (TaskError, ValueError):
            return None
        if any(not _inside(robot, np.vstack(m.path.joint_extrema())) for m in motions):
            return None
        cell = SimulatedCell(task, settings=settings, seed=seed)
        nominal = _run(cell, task, thermal, robot, 1.0)
        if _check_limits(nominal, opts):
            break
    else:
        return None
    factor, fast = _fastest_uniform(cell, task, thermal, robot, _max_factor(task))
    t_nom, t_fast = float(np.max(nominal.temperature_c)), float(np.max(fast.temperature_c))
    margin = opts.nominal_margin_k
    if wanted == "thermal" and opts.hot_nominal:
        slow = _run(cell, task, thermal, robot, opts.hot_slow_factor)
        t_slow = float(np.max(slow.temperature_c))
        if slow.events or t_nom - t_slow < 2 * margin + 1.0:
            return None  # the slowed cycle is barely cooler: no T_max under the nominal is reachable
        t_max = round(t_slow + margin + u * (t_nom - t_slow - 2 * margin), 1)
        if not t_slow + margin <= t_max <= t_nom - margin:
            return None
        budget = t_max - thermal.t_amb_c - thermal.gamma
        if np.any(budget <= 0):
            return None
        bound: Bound = "thermal"
        variants = {**variants, "hot_nominal": True}
    elif wanted == "thermal":
        if t_fast - t_nom < 2 * margin + 1.0:
            return None  # the fastest uniform cycle is barely warmer: no T_max binds between
        t_max = round(t_nom + margin + u * (t_fast - t_nom - 2 * margin), 1)
        t_max = min(t_max, opts.t_max_c)
        if not t_nom + margin <= t_max <= t_fast - margin:
            return None
        bound = "thermal"
    else:
        t_max = opts.t_max_c
        if t_fast <= t_max - margin:
            bound = "hardware" if factor >= _max_factor(task) * (1 - 1e-9) else "torque"
        elif opts.bound is None and t_fast >= t_max + margin:
            bound = "thermal"  # the motors' own limit binds first: thermally bound at 80 °C
        else:
            return None  # torque-bound wanted, but the motors' limit binds first (or too close to tell)
    budget = t_max - thermal.t_amb_c - thermal.gamma
    if np.any(budget <= 0) or (t_nom > t_max - margin and not variants.get("hot_nominal")):
        return None
    task = load_task(
        {
            **json.loads(task_json(task)),
            "description": f"{doc['description']} Meant for T_max {t_max:g} °C "
            f"(thermopt optimize --t-max {t_max:g}); {bound}-bound at the uniform optimum.",
        }
    )
    figures = NominalFigures(
        cycle_time_s=nominal.cycle_time_s - _jitter_free_offset(task),
        max_temperature_c=t_nom,
        torque_fraction=nominal.torque_fraction,
        velocity_fraction=nominal.velocity_fraction,
        fast_factor=factor,
        fast_cycle_time_s=fast.cycle_time_s - _jitter_free_offset(task),
        fast_temperature_c=t_fast,
    )
    variants = {**variants, "lowered": lowering}
    return GeneratedCase(seed, task, float(t_max), bound, figures, draw, variants)


def _jitter_free_offset(task: Task) -> float:
    """(what a jitter-free cell waits) − (the expected wait), summed over the PLC waits (s)."""
    from .task import PlcWait

    return sum(max(w.mean_s, w.min_s) - w.expected_s for w in task.cycle if isinstance(w, PlcWait))


def generate_task(seed: int, **options: Any) -> Task:
    """The task of :func:`generate_case` (its T_max: ``generate_case(seed).t_max_c``)."""
    return generate_case(seed, **options).task


def generate_cases(n: int, first_seed: int = 0, **options: Any) -> list[GeneratedCase]:
    """``n`` cases from seeds first_seed, first_seed + 1, …"""
    return [generate_case(first_seed + i, **options) for i in range(n)]


def generate_tasks(n: int, first_seed: int = 0, **options: Any) -> list[Task]:
    return [c.task for c in generate_cases(n, first_seed, **options)]


def main(argv: list[str] | None = None) -> int:
    """``python -m thermopt_core.cell.generate --seed 3 [--out task.json]``: one case, T_max on stderr."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m thermopt_core.cell.generate", description=main.__doc__)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bound", choices=("thermal", "torque"), default=None)
    p.add_argument("--out", default=None, help="write the task JSON here (default: stdout)")
    args = p.parse_args(argv)
    case = generate_case(args.seed, bound=args.bound)
    if args.out:
        with open(args.out, "w") as f:
            f.write(case.to_json() + "\n")
    else:
        print(case.to_json())
    print(
        f"{case.task.name}: {len(case.task.motions)} motions, {case.bound}-bound, "
        f"run with --t-max {case.t_max_c:g}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
