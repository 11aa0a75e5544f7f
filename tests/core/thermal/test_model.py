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
