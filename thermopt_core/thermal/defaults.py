"""The default Rx90 thermal setup: the calibrated plant, the limit T_max, and the shipped identified model.

The model file ``data/rx90_default_model.json`` is the identification (100 runs, seed 2006, every plant
non-linearity on) of :func:`default_plant`. Regenerate it, and print the calibration figures of
``docs/thermal.md``, with

    .venv/bin/python -m thermopt_core.thermal.defaults --write
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq

from ..errors import InvalidInput
from ..robot import (
    CONTROLLER_PERIOD_S,
    FLAT_CONFIGURATION,
    Payload,
    RobotModel,
    default_rx90,
    simulated_hardware_rx90,
)
from .experiments import ExperimentSettings, run_experiments
from .identification import IdentificationReport, identify
from .model import ThermalModel, cycle_integrals, now_iso
from .plant import CycleLoad, PlantParameters, ThermalPlant

__all__ = [
    "DEFAULT_MODEL_PATH",
    "DEFAULT_REPORT_PATH",
    "DEFAULT_SEED",
    "T_AMB_C",
    "T_MAX_C",
    "calibration_figures",
    "default_plant",
    "default_plant_parameters",
    "default_identification_report",
    "default_thermal_model",
    "identify_default_model",
    "simple_task_cycle",
]

DEFAULT_MODEL_PATH = Path(__file__).with_name("data") / "rx90_default_model.json"
# The identification report of the shipped model (parameters with intervals, residuals per run).
DEFAULT_REPORT_PATH = Path(__file__).with_name("data") / "rx90_default_report.json"
DEFAULT_SEED = 2006
T_AMB_C = 25.0
# Motor-body (sensor) limit of every point, °C; calibrated in docs/thermal.md.
T_MAX_C = 80.0
SIMPLE_TASK = (-2.26, 2.26)  # rad, axis 1, report §6.1 (the cell's built-in task "simple")
HOLD_PAYLOAD_KG = 6.0  # target (a): the nominal part held in the flat configuration


def default_plant_parameters(robot: RobotModel | None = None) -> PlantParameters:
    """The calibrated Rx90 plant (docs/thermal.md); gear ratios and the TRUE friction from ``robot``
    (default: the simulated cell's hardware, :func:`~thermopt_core.robot.simulated_hardware_rx90`)."""
    return PlantParameters.for_robot(robot or simulated_hardware_rx90())


def default_plant(robot: RobotModel | None = None) -> ThermalPlant:
    """The simulated Rx90's thermal plant with every non-linearity on (friction of ``robot``, default the
    simulated hardware)."""
    return ThermalPlant(default_plant_parameters(robot))


def identify_default_model(
    n_runs: int = 100, seed: int = DEFAULT_SEED, plant: ThermalPlant | None = None
) -> tuple[ThermalModel, IdentificationReport]:
    """Run the default campaign (simulated hardware robot, default plant) and identify; returns the model
    and the report."""
    robot = simulated_hardware_rx90()
    plant = plant or default_plant(robot)
    settings = ExperimentSettings(n_runs=n_runs, seed=seed, t_max_c=T_MAX_C)
    result = run_experiments(settings, plant=plant, robot=robot)
    provenance = {
        "robot": "Stäubli Rx90B (simulated hardware: thermopt_core.robot.simulated_hardware_rx90)",
        "payload": "identification loads 0–6 kg, CoM 0.05 m beyond the flange, 0–0.08 m off the J6 axis",
        "dataset": f"simulated, seed {seed}: {n_runs} runs × {settings.duration_s / 3600:g} h, "
        f"sensor noise σ = {settings.noise_k:g} K, {result.dataset.metadata['design']} design "
        f"(docs/thermal.md §3) for T_max {settings.t_max_c:g} °C",
        "plant": "thermopt_core.thermal.defaults.default_plant (all non-linearities on)",
        "date": now_iso(),
        "t_max": f"{T_MAX_C:g} °C motor-body limit, calibrated in docs/thermal.md",
    }
    report = identify(result.dataset, t_max_c=T_MAX_C, t_amb_c=T_AMB_C, provenance=provenance, seed=seed)
    prov = report.model.provenance | {
        "identification": {
            "r2": report.r2.tolist(),
            "mean_rel_error": report.mean_rel_error,
            "max_rel_error": report.max_rel_error,
            "heldout": report.heldout_method,
        }
    }
    return replace(report.model, provenance=prov), report


@functools.lru_cache(maxsize=1)
def _shipped_model_json() -> str:
    return DEFAULT_MODEL_PATH.read_text()


def default_thermal_model() -> ThermalModel:
    """The shipped identified Rx90 model (``data/rx90_default_model.json``), T_max = :data:`T_MAX_C`."""
    return ThermalModel.from_json(_shipped_model_json())


def default_identification_report() -> dict[str, Any]:
    """The shipped model's identification report (``IdentificationReport.to_dict()``, JSON-ready)."""
    return json.loads(DEFAULT_REPORT_PATH.read_text())


# ----- the report's simple task (§6.1) and the calibration targets ---------------------------------------
def simple_task_cycle(
    t_m: float,
    pause_s: float = 0.5,
    robot: RobotModel | None = None,
    dt: float = CONTROLLER_PERIOD_S,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Axis 1 in the flat configuration, −2.26 → +2.26 rad, pause, back, pause; q̇ ∝ sin²(πt/t_m).

    The report's simple task (§6.1, the cell's built-in ``simple``: no payload). Returns t (N,) s, the
    joint torques (N, 6) N·m by ``robot``'s inverse dynamics (default :func:`default_rx90`) and q̇ (N, 6).
    """
    if not (np.isfinite(t_m) and t_m > 0):
        raise InvalidInput(f"t_m: motion time must be > 0 s, got {t_m}")
    robot = robot or default_rx90()
    q0, q1 = SIMPLE_TASK
    d = q1 - q0
    n = max(2, int(np.ceil(t_m / dt)))
    s = np.linspace(0.0, t_m, n + 1)
    pos = d * (s / t_m - np.sin(2 * np.pi * s / t_m) / (2 * np.pi))
    vel = 2 * d / t_m * np.sin(np.pi * s / t_m) ** 2
    acc = 2 * np.pi * d / t_m**2 * np.sin(2 * np.pi * s / t_m)
    npause = max(1, int(np.ceil(pause_s / dt)))
    p = np.linspace(0.0, pause_s, npause + 1)[1:]
    t = np.concatenate([s, t_m + p, t_m + pause_s + s[1:], 2 * t_m + pause_s + p])
    q_1 = np.concatenate([q0 + pos, np.full(p.size, q1), q1 - pos[1:], np.full(p.size, q0)])
    qd_1 = np.concatenate([vel, np.zeros(p.size), -vel[1:], np.zeros(p.size)])
    qdd_1 = np.concatenate([acc, np.zeros(p.size), -acc[1:], np.zeros(p.size)])
    q = np.tile(FLAT_CONFIGURATION, (t.size, 1))
    qd, qdd = np.zeros_like(q), np.zeros_like(q)
    q[:, 0], qd[:, 0], qdd[:, 0] = q_1, qd_1, qdd_1
    return t, robot.inverse_dynamics(q, qd, qdd), qd


def calibration_figures(
    plant: ThermalPlant | None = None,
    model: ThermalModel | None = None,
    t_max_c: float = T_MAX_C,
    t_amb_c: float = T_AMB_C,
) -> dict[str, Any]:
    """The calibration targets of docs/thermal.md, by the plant (truth) and by the identified model.

    (a) flat configuration holding 6 kg, at rest (powered) forever; (b) the sin² motion time t_m at which
    the simple task's stabilised temperature reaches T_max at point 1 or 2; (c) the simple task at
    t_m = 4 s; and the shares of A·I, B·V and γ in point 1's predicted rise at t_m = 2.3 s. The plant sees
    the simulated hardware's torques, the model the planner's (:func:`default_rx90`), as in the cell.
    """
    hardware = simulated_hardware_rx90()
    plant = plant or default_plant(hardware)
    planner = default_rx90()
    hold = hardware.with_payload(Payload.point_mass(HOLD_PAYLOAD_KG)).gravity(FLAT_CONFIGURATION)[0]
    rest = plant.representative(plant.steady_state(CycleLoad.rest(hold, 60.0), t_amb_c))

    def plant_temps(t_m: float) -> np.ndarray:
        t, tau, qd = simple_task_cycle(t_m, robot=hardware)
        return plant.representative(plant.steady_state(plant.load(t, tau, qd), t_amb_c))

    def model_temps(t_m: float) -> np.ndarray:
        assert model is not None
        t, tau, qd = simple_task_cycle(t_m, robot=planner)
        return model.with_limits(t_amb_c=t_amb_c).predict_cycle(t, tau, qd)

    def crossing(temps: Any) -> float | None:
        f = lambda tm: float(np.max(temps(tm)[:2]) - t_max_c)  # noqa: E731
        return float(brentq(f, 1.0, 8.0, xtol=1e-4)) if f(1.0) > 0 > f(8.0) else None

    out: dict[str, Any] = {
        "t_max_c": t_max_c,
        "t_amb_c": t_amb_c,
        "a_rest_plant_c": rest.tolist(),
        "a_margin_plant_k": float(t_max_c - rest.max()),
        "b_t_m_plant_s": crossing(plant_temps),
        "b_plant_at_2_3_s_c": plant_temps(2.3).tolist(),
        "c_plant_at_4_s_c": plant_temps(4.0).tolist(),
        "time_constants_h": (plant.time_constants()[:3] / 3600).tolist(),
    }
    if model is not None:
        t, tau, qd = simple_task_cycle(2.3, robot=planner)
        i2, v2, tc = cycle_integrals(t, tau, qd)
        ai, bv = model.A[0] * i2 / tc, model.B[0] * v2 / tc
        rise = ai.sum() + bv.sum() + model.gamma[0]
        hold_model = planner.with_payload(Payload.point_mass(HOLD_PAYLOAD_KG)).gravity(FLAT_CONFIGURATION)[0]
        rest_model = model.with_limits(t_amb_c=t_amb_c).predict(hold_model**2, np.zeros(6))
        out |= {
            "a_rest_model_c": rest_model.tolist(),
            "a_margin_model_k": float(t_max_c - rest_model.max()),
            "b_t_m_model_s": crossing(model_temps),
            "b_model_at_2_3_s_c": model_temps(2.3).tolist(),
            "c_model_at_4_s_c": model_temps(4.0).tolist(),
            "b_point1_shares_at_2_3_s": {
                "A11_I1": float(ai[0] / rise),
                "A12_I2": float(ai[1] / rise),
                "B11_V1": float(bv[0] / rise),
                "B12_V2": float(bv[1] / rise),
                "gamma1": float(model.gamma[0] / rise),
            },
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m thermopt_core.thermal.defaults", description=__doc__)
    parser.add_argument("--write", action="store_true", help=f"regenerate {DEFAULT_MODEL_PATH.name}")
    args = parser.parse_args(argv)
    model, report = identify_default_model()
    if args.write:
        DEFAULT_MODEL_PATH.parent.mkdir(parents=True, exist_ok=True)
        DEFAULT_MODEL_PATH.write_text(model.to_json() + "\n")
        report_dict = report.to_dict() | {"model": model.to_dict()}
        DEFAULT_REPORT_PATH.write_text(json.dumps(report_dict, allow_nan=False) + "\n")
        print(f"wrote {DEFAULT_MODEL_PATH} and {DEFAULT_REPORT_PATH.name}")
    print(json.dumps(calibration_figures(model=model), indent=2))
    errors = f"{report.mean_rel_error:.4f} / {report.max_rel_error:.4f}"
    print(f"held-out mean/max relative error of the rise: {errors}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
