import json
import re

import numpy as np
import pytest

from thermopt_core.thermal import RX90_CASINGS, ThermalModel, ThermalModelError, casing_mask, cycle_integrals


@pytest.fixture
def model():
    mask = casing_mask(6, 6, RX90_CASINGS)
    a = np.where(mask, 1e-4, 0.0)
    b = np.where(mask, 0.5, 0.0)
    return ThermalModel(a, b, gamma=np.full(6, 8.0), t_amb_c=25.0, t_max_c=70.0, provenance={"robot": "rx90"})


def test_casing_mask_couples_pairs():
    mask = casing_mask(6, 6, RX90_CASINGS)
    assert mask.sum() == 12 and mask[0, 1] and mask[1, 0] and not mask[0, 2] and mask[5, 4]


def test_cycle_integrals_are_exact_for_linear_traces():
    t = np.linspace(0, 2, 3)
    y = np.tile(np.array([[1.0], [1.0], [1.0]]), (1, 2))
    i2, v2, tc = cycle_integrals(t, 3 * y, y)
    np.testing.assert_allclose(i2, 18.0)
    np.testing.assert_allclose(v2, 2.0)
    assert tc == 2.0


def test_prediction_constraint_and_margin_agree(model, rng):
    t = np.linspace(0, 3.0, 3001)
    tau = rng.normal(0, 50, (t.size, 6))
    qd = rng.normal(0, 1.5, (t.size, 6))
    i2, v2, tc = cycle_integrals(t, tau, qd)
    T = model.predict_cycle(t, tau, qd)
    np.testing.assert_allclose(T, 25 + model.A @ (i2 / tc) + model.B @ (v2 / tc) + 8.0)
    np.testing.assert_allclose(model.constraint(t, tau, qd) / tc, T - model.t_max_c, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(model.margin(t, tau, qd), model.t_max_c - T)
    # Eq. (4): the heat of a cycle split into motions adds up.
    h = model.heat(t[:1501], tau[:1501], qd[:1501]) + model.heat(t[1500:], tau[1500:], qd[1500:])
    np.testing.assert_allclose(h, model.heat(t, tau, qd))


def test_json_round_trip(model):
    text = model.to_json()
    back = ThermalModel.from_json(text)
    assert back == model
    assert '"unit": "K/(N·m)^2"' in text or "K/(N\\u00b7m)^2" in text
    assert back.provenance["robot"] == "rx90"


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"A": np.ones((6, 6)), "B": np.ones((6, 5))}, "B"),
        ({"gamma": np.ones(5)}, "gamma"),
        ({"t_max_c": 20.0}, "t_max_c"),
        ({"A": np.full((6, 6), np.nan)}, "A"),
    ],
)
def test_bad_model_is_refused_naming_the_field(model, kwargs, field):
    args = {"A": model.A, "B": model.B, "gamma": model.gamma, "t_amb_c": 25.0, "t_max_c": 70.0} | kwargs
    with pytest.raises(ThermalModelError, match=field):
        ThermalModel(**args)


def test_bad_traces_are_refused(model):
    t = np.array([0.0, 1.0, 1.0])
    with pytest.raises(ThermalModelError, match="increasing"):
        model.predict_cycle(t, np.zeros((3, 6)), np.zeros((3, 6)))
    with pytest.raises(ThermalModelError, match="must both be"):
        model.predict_cycle(np.arange(3.0), np.zeros((3, 6)), np.zeros((3, 5)))
    bad = np.zeros((3, 6))
    bad[1, 2] = np.nan
    with pytest.raises(ThermalModelError, match="finite"):
        model.predict_cycle(np.arange(3.0), bad, np.zeros((3, 6)))


def test_from_dict_refuses_other_schema(model):
    d = model.to_dict() | {"schema": "other/9"}
    with pytest.raises(ThermalModelError, match="schema"):
        ThermalModel.from_dict(d)


def test_a_model_file_in_other_units_or_with_unknown_fields_is_refused_by_name():
    from thermopt_core.thermal.defaults import default_thermal_model

    base = default_thermal_model().to_dict()
    for edit, field in (
        (lambda d: d["B"].__setitem__("unit", "K/(deg/s)^2"), "B.unit"),
        (lambda d: d.__setitem__("extra", 1), "extra"),
        (lambda d: d.__setitem__("n_joints", 5), "n_joints"),
        (lambda d: d.__setitem__("n_joints", 6.0), "n_joints"),
        (lambda d: d["gamma"].__setitem__("stderr", [0.1] * 6), "gamma"),
    ):
        d = json.loads(json.dumps(base))
        edit(d)
        with pytest.raises(ThermalModelError, match=rf"^{re.escape(field)}"):
            ThermalModel.from_dict(d)


def test_model_problems_names_what_no_motor_could_have():
    from thermopt_core.robot import default_rx90
    from thermopt_core.thermal.defaults import default_thermal_model
    from thermopt_core.thermal.plausibility import model_problems

    m = default_thermal_model()
    robot = default_rx90()
    assert model_problems(m, robot.peak_torque, robot.velocity_limit) == []
    A = m.A.copy()
    A[3, 3] = -0.1
    bad = ThermalModel(A=A, B=m.B, gamma=-m.gamma, t_amb_c=m.t_amb_c, t_max_c=m.t_max_c + 2 * m.gamma)
    fields = [f for f, _ in model_problems(bad)]
    assert fields == ["A[3][3]", "gamma[5]"]  # the most negative γ is named
    huge = ThermalModel(A=m.A * 1e9, B=m.B, gamma=m.gamma, t_amb_c=m.t_amb_c, t_max_c=m.t_max_c)
    assert [f for f, _ in model_problems(huge, robot.peak_torque, robot.velocity_limit)] == ["A"]
