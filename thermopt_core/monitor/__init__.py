"""Thermal supervision in production: stabilised-temperature estimates from measured transients, alarms,
and re-optimisation with the corrected model (docs/thermal-transient.md)."""

from .estimator import StabilisedEstimate, StabilisedEstimator
from .production import ALARM_KINDS, Alarm, MonitorConfig, MonitorSample, ProductionMonitor
from .session import SettingsExport, build_monitor, load_settings_export, summarize
from .warmup import warmup_view

__all__ = [
    "ALARM_KINDS",
    "Alarm",
    "MonitorConfig",
    "MonitorSample",
    "ProductionMonitor",
    "SettingsExport",
    "StabilisedEstimate",
    "StabilisedEstimator",
    "build_monitor",
    "load_settings_export",
    "summarize",
    "warmup_view",
]
