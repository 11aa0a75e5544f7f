import pytest

from thermopt_core.robot import simulated_hardware_rx90
from thermopt_core.thermal.defaults import default_plant
from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments
from thermopt_core.thermal.plant import ThermalPlant

CAMPAIGN_SEED = 31


@pytest.fixture(scope="session")
def hardware_robot():
    return simulated_hardware_rx90()


@pytest.fixture(scope="session")
def campaign(hardware_robot):
    """100 runs of 6 h on the default plant (every non-linearity on), sensor σ = 0.3 K."""
    settings = ExperimentSettings(n_runs=100, seed=CAMPAIGN_SEED)
    return run_experiments(settings, plant=default_plant(hardware_robot), robot=hardware_robot)


@pytest.fixture(scope="session")
def linear_plant(hardware_robot):
    return ThermalPlant(default_plant(hardware_robot).params.linear())


@pytest.fixture(scope="session")
def linear_campaign(campaign, linear_plant, hardware_robot):
    """The same trajectories on the plant with every non-linearity off, read by a perfect sensor."""
    settings = ExperimentSettings(n_runs=100, seed=CAMPAIGN_SEED, noise_k=0.0)
    return run_experiments(
        settings,
        plant=linear_plant,
        robot=hardware_robot,
        trajectories=campaign.trajectories,
        loads=campaign.loads,
    )
