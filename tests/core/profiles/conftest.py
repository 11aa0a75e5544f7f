import numpy as np
import pytest

from thermopt_core.path import LinearPath
from thermopt_core.robot import FLAT_CONFIGURATION
from thermopt_core.thermal import RX90_CASINGS, ThermalModel, casing_mask

FLAT = FLAT_CONFIGURATION


@pytest.fixture(scope="session")
def axis1_path():
    """The report's simple motion: axis 1 in flat configuration, −2.26 → +2.26 rad."""
    q0, q1 = FLAT.copy(), FLAT.copy()
    q0[0], q1[0] = -2.26, 2.26
    return LinearPath(q0, q1)


@pytest.fixture(scope="session")
def six_dof_path():
    return LinearPath(
        np.array([-1.0, 0.3, -1.6, 0.2, 0.5, -1.0]), np.array([1.2, -0.2, -0.9, -0.5, 1.0, 1.5])
    )


@pytest.fixture(scope="session")
def casing_model():
    """A 6-point model with the Rx90's casing structure (hand-set numbers, not identified)."""
    mask = casing_mask(6, 6, RX90_CASINGS)
    return ThermalModel(
        np.where(mask, 2e-4, 0.0),
        np.where(mask, 1.0, 0.0),
        gamma=np.full(6, 10.0),
        t_amb_c=25.0,
        t_max_c=60.0,
    )


def single_axis_model(a=2e-4, b=1.0, c=10.0, t_max=30.0):
    """One point, counting only joint 1's torque and velocity (report §4.1)."""
    A = np.zeros((1, 6))
    B = np.zeros((1, 6))
    A[0, 0], B[0, 0] = a, b
    return ThermalModel(A, B, gamma=[c], t_amb_c=0.0, t_max_c=[t_max])
