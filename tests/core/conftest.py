import numpy as np
import pytest

from thermopt_core.robot import default_rx90


@pytest.fixture(scope="session")
def rx90():
    return default_rx90()


@pytest.fixture
def rng():
    return np.random.default_rng(20061222)
