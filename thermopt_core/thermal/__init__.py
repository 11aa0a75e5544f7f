"""Thermal side of thermopt (report §2): the linear steady-state model, the simulated plant
that plays the real robot's temperatures, and identification with confidence intervals."""

from .model import RX90_CASINGS, ThermalModel, ThermalModelError, casing_mask, cycle_integrals

__all__ = ["RX90_CASINGS", "ThermalModel", "ThermalModelError", "casing_mask", "cycle_integrals"]
