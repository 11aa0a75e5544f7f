"""Per-joint limit factors: a limit is a max over joints, and the joint the model predicts binding
is not always the one that passes in truth (an undeclared tool on a lightly loaded wrist)."""

import numpy as np
import pytest

from thermopt_core.cell import CycleCommand, SimulatedCell
from thermopt_core.cell.generate import generate_case
from thermopt_core.optimize.limit_events import event_joint
from thermopt_core.optimize.modifier import ModifierAdaptation
from thermopt_core.optimize.problems import BangZeroBangTuning, Prediction
from thermopt_core.optimize.two_level import TwoLevelResources
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


def _modifier() -> ModifierAdaptation:
    """One thermal point, then one motion's torque and velocity limits (two joints)."""
    return ModifierAdaptation(3, np.array([False, True, True]))


def _pred(joint: np.ndarray) -> Prediction:
    c = np.concatenate([[-0.5], np.max(joint, axis=1) - 1.0])
    return Prediction(1.0, c, np.zeros(1), joint_ratios=joint)


def test_a_joint_the_model_does_not_bind_keeps_its_own_factor():
    """Model: J_a binds (0.9), J_b at 0.6; truth: J_b passed (1.2). At the next, faster point
    (0.95 / 0.8) the motion's one factor on the max says 1.27; J_b's own factor says 1.6."""
    mod = _modifier()
    here = _pred(np.array([[0.9, 0.6], [0.5, 0.5]]))
    measured = np.array([[0.85, 1.2], [0.5, 0.5]])
    mod.raise_to(1, float(here.constraints[1]), 0.2, here.joint_ratios, measured)
    nxt = _pred(np.array([[0.95, 0.8], [0.5, 0.5]]))
    motion_only = (nxt.constraints[1] + 1.0) * (1.2 / 0.9) - 1.0
    _, c = mod.correct(nxt)
    assert c[1] == pytest.approx(1.2 / 0.6 * 0.8 - 1.0)
    assert c[1] > motion_only + 0.3
    # The floor survives re-anchoring at a point that measured inside.
    mod.anchor(1.0, here.constraints, 1.0, np.array([-0.5, -0.1, -0.5]), here.joint_ratios, measured * 0.5)
    _, c = mod.correct(nxt)
    assert c[1] == pytest.approx(1.2 / 0.6 * 0.8 - 1.0)
    assert mod.effective_scale()[1] == pytest.approx(2.0)
    assert mod.effective_scale()[0] == 1.0


def test_a_joint_read_as_noise_learns_no_factor_of_its_own():
    """A joint far below the motion's measured max (its ratio mostly sensor noise) keeps the
    model's value: its factor would extrapolate the noise with the speed."""
    mod = _modifier()
    here = _pred(np.array([[0.8, 0.01], [0.5, 0.5]]))
    measured = np.array([[0.84, 0.05], [0.5, 0.5]])
    mod.update(
        1.0,
        here.constraints,
        1.0,
        np.concatenate([[-0.5], np.max(measured, 1) - 1]),
        False,
        here.joint_ratios,
        measured,
    )
    assert mod.joint_scale[0, 1] == pytest.approx(1.0)
    assert mod.joint_scale[0, 0] == pytest.approx(0.84 / 0.8)
    # Without per-joint data the correction is the motion's factor alone, as before.
    _, c = mod.correct(Prediction(1.0, here.constraints, np.zeros(1)))
    assert c[1] == pytest.approx(0.8 * 0.84 / 0.8 - 1.0)


def test_the_per_joint_state_round_trips():
    mod = _modifier()
    here = _pred(np.array([[0.9, 0.6], [0.5, 0.5]]))
    mod.raise_to(1, float(here.constraints[1]), 0.2, here.joint_ratios, np.array([[0.85, 1.2], [0.5, 0.5]]))
    other = _modifier()
    other.restore(mod.state())
    np.testing.assert_array_equal(other.joint_scale, mod.joint_scale)
    np.testing.assert_array_equal(other.joint_floor, mod.joint_floor)
    legacy = {k: v for k, v in mod.state().items() if not k.startswith("joint_")}
    other.restore(legacy)
    assert other.joint_scale is None


def test_event_joint_parses_the_controllers_event():
    assert event_joint("m7_p6_home: joint_5 torque above its peak (35.9 N·m)") == 4
    assert event_joint("m1: velocity above") is None


@pytest.fixture(scope="module")
def case():
    return generate_case(5, max_motions=4)


def test_predicted_and_measured_joint_ratios_are_the_limits_before_the_max(case):
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    problem = BangZeroBangTuning(case.task, default_rx90(), thermal)
    pred = problem.predict(problem.nominal())
    n = len(problem.motions)
    assert pred.joint_ratios.shape == (2 * n, 6)
    limits = pred.constraints[problem.torque_slice.start : problem.velocity_slice.stop]
    np.testing.assert_allclose(np.max(pred.joint_ratios, axis=1) - 1.0, limits, rtol=0, atol=1e-12)
    m = SimulatedCell(case.task, thermal_model=thermal, seed=0).execute(CycleCommand.nominal())
    c, _ = problem.measured(m, CycleCommand.nominal())
    joint = problem.measured_joint_ratios(m)
    assert joint.shape == (2 * n, 6)
    np.testing.assert_allclose(np.max(joint, axis=1) - 1.0, c[problem.torque_slice.start :], atol=1e-12)
    # Independently: motion 0's torque row is the max of |Γ_j|/Γ_peak,j over its own window.
    seg = next(s for s in m.segments if s.kind == "motion" and s.motion_index == 0)
    w = (m.t >= seg.start_s - 1e-9) & (m.t < seg.end_s - 1e-9)
    expected = np.max(np.abs(m.torque[w]) / problem.planner.robot.peak_torque, axis=0)
    np.testing.assert_allclose(joint[0], expected, rtol=1e-12)


def test_the_two_level_tables_carry_exact_joint_ratios_at_their_nodes(case):
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    problem = TwoLevelResources(case.task, default_rx90(), thermal, table_nodes=5)
    nodes = [problem.tables._table(k)[0] for k in range(len(problem.motions))]
    x = np.array([ps[2] for ps in nodes])
    exact, tab = problem.predict(x), problem.tables.predict(x)
    np.testing.assert_allclose(tab.joint_ratios, exact.joint_ratios, rtol=1e-10, atol=1e-12)
