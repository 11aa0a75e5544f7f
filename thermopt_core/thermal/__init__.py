"""Thermal side of thermopt (report §2): the linear steady-state model, the simulated plant
that plays the real robot's temperatures, and identification with confidence intervals."""

from .experiments import ExcitationTrajectory, ExperimentResult, ExperimentSettings, run_experiments
from .identification import (
    IdentificationError,
    IdentificationReport,
    ParameterEstimate,
    ThermalDataset,
    identify,
)
from .model import RX90_CASINGS, ThermalModel, ThermalModelError, casing_mask, cycle_integrals
from .plant import CycleLoad, LinearTruth, PlantError, PlantParameters, PlantTransient, ThermalPlant

_LAZY = ("T_MAX_C", "default_plant", "default_thermal_model")


def __getattr__(name: str) -> object:
    # Imported on first use so that `python -m thermopt_core.thermal.defaults` runs a fresh module.
    if name in _LAZY:
        from . import defaults

        return getattr(defaults, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "RX90_CASINGS",
    "T_MAX_C",
    "CycleLoad",
    "ExcitationTrajectory",
    "ExperimentResult",
    "ExperimentSettings",
    "IdentificationError",
    "IdentificationReport",
    "LinearTruth",
    "ParameterEstimate",
    "PlantError",
    "PlantParameters",
    "PlantTransient",
    "ThermalDataset",
    "ThermalModel",
    "ThermalModelError",
    "ThermalPlant",
    "casing_mask",
    "cycle_integrals",
    "default_plant",
    "default_thermal_model",
    "identify",
    "run_experiments",
]
