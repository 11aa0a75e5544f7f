"""Issue 17's scenario, end to end (slow: an optimisation and 2 × 8 h of production)."""

import numpy as np
import pytest

from thermopt_core.cell import builtin_task
from thermopt_core.monitor import MonitorConfig, build_monitor
from thermopt_core.monitor.scenario import edge_scenario


@pytest.mark.slow
def test_edge_cycle_with_rising_ambient_alarms_early_and_reoptimises_within_the_limit():
    task = builtin_task("pick_and_place")
    probe = build_monitor(task, config=MonitorConfig(hours=0.01))
    probe.step()
    # T_max above the nominal cycle's model prediction, so that the optimum is thermally bound.
    t_max = float(np.max(probe.last_estimate.model_c)) + 11.0
    out = edge_scenario(task, t_max, optimise_cycles=60)
    mon = out["monitor"]
    assert mon["true_cross_t_h"] is not None
    assert mon["first_alarm_t_h"] is not None and mon["alarm_lead_h"] >= 0.5
    assert out["reoptimise"]["reoptimisations"]
    assert out["true_max_after_reoptimise_over_t_max_k"] <= 0.5
