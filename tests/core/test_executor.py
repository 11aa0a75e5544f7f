import sys
import time

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from thermopt_core.executor import DaskExecutor, Executor, LocalExecutor, RayExecutor, make_executor
from thermopt_core.robot import simulated_hardware_rx90
from thermopt_core.thermal.experiments import ExperimentResult, ExperimentSettings, run_experiments

SETTINGS = ExperimentSettings(n_runs=12, seed=7)


def _square_and_blas_threads(x: int) -> tuple[int, int]:
    """Module-level (the workers import it): x² and the most BLAS threads the worker would use."""
    blas = [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]
    return x * x, max(blas, default=1)


@pytest.fixture(scope="module")
def hardware_robot():
    return simulated_hardware_rx90()


@pytest.fixture(scope="module")
def pool():
    """Two spawned workers, shared by the tests (each worker imports thermopt once: ≈ 1.5 s)."""
    with LocalExecutor(max_workers=2) as ex:
        yield ex


@pytest.fixture(scope="module")
def reference(hardware_robot) -> ExperimentResult:
    """Seed 7, 12 runs, no executor."""
    return run_experiments(SETTINGS, robot=hardware_robot)


def assert_same_result(a: ExperimentResult, b: ExperimentResult) -> None:
    """Bit-identical datasets, plant temperatures and trajectories."""
    for name in ("mean_sq_torque", "mean_sq_velocity", "t_amb_c", "t_meas_c", "duration_s", "run"):
        np.testing.assert_array_equal(getattr(a.dataset, name), getattr(b.dataset, name), err_msg=name)
    assert a.dataset.point_names == b.dataset.point_names
    assert a.dataset.metadata == b.dataset.metadata
    np.testing.assert_array_equal(a.t_true_c, b.t_true_c)
    for ta, tb in zip(a.trajectories, b.trajectories, strict=True):
        for name in ("center", "peak_speed", "harmonics", "shape"):
            np.testing.assert_array_equal(getattr(ta, name), getattr(tb, name), err_msg=name)
        assert (ta.motion_s, ta.pause_s, ta.payload, ta.t_amb_c) == (
            tb.motion_s,
            tb.pause_s,
            tb.payload,
            tb.t_amb_c,
        )
    for la, lb in zip(a.loads, b.loads, strict=True):
        np.testing.assert_array_equal(la.mean_abs_velocity, lb.mean_abs_velocity)


def test_local_executor_serial_and_spawned_give_the_same_dataset(reference, hardware_robot, pool):
    with LocalExecutor() as serial:
        assert_same_result(run_experiments(SETTINGS, robot=hardware_robot, executor=serial), reference)
    assert pool.parallel
    assert_same_result(run_experiments(SETTINGS, robot=hardware_robot, executor=pool), reference)
    # Chunks of another size: the same result to the bit.
    assert_same_result(
        run_experiments(SETTINGS, robot=hardware_robot, executor=pool, chunk_size=5), reference
    )


def test_replaying_trajectories_or_loads_on_an_executor_gives_the_same_campaign(
    reference, hardware_robot, pool
):
    from_trajectories = run_experiments(
        SETTINGS, robot=hardware_robot, trajectories=reference.trajectories, executor=pool, chunk_size=3
    )
    assert_same_result(from_trajectories, reference)
    replay = run_experiments(
        SETTINGS, robot=hardware_robot, trajectories=reference.trajectories, loads=reference.loads
    )
    assert_same_result(replay, reference)


def test_local_executor_keeps_order_and_single_threaded_blas(pool):
    out = pool.map(_square_and_blas_threads, range(9))
    assert [x for x, _ in out] == [i * i for i in range(9)]
    assert all(threads == 1 for _, threads in out)
    assert LocalExecutor().map(_square_and_blas_threads, [3]) == [(9, 1)]
    assert LocalExecutor(2).map(_square_and_blas_threads, []) == []
    assert isinstance(LocalExecutor(), Executor)


def test_closed_local_executor_refuses_work():
    ex = LocalExecutor(2)
    ex.close()
    with pytest.raises(RuntimeError, match="closed"):
        ex.map(_square_and_blas_threads, [1, 2])


def test_bad_arguments_are_refused_naming_the_field(hardware_robot):
    with pytest.raises(ValueError, match="kind"):
        make_executor("spark")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="address"):
        make_executor("local", address="tcp://scheduler:8786")
    with pytest.raises(ValueError, match="max_workers"):
        LocalExecutor(0)
    with pytest.raises(ValueError, match="chunk_size"):
        run_experiments(SETTINGS, robot=hardware_robot, chunk_size=0)
    assert isinstance(make_executor("local", max_workers=3), LocalExecutor)
    assert isinstance(make_executor("local", address=""), LocalExecutor)  # THERMOPT_EXECUTOR_ADDRESS=""


@pytest.mark.parametrize(
    ("cls", "package", "pip"), [(DaskExecutor, "dask", "dask[distributed]"), (RayExecutor, "ray", "ray")]
)
def test_missing_cluster_package_names_it_and_the_pip_command(monkeypatch, cls, package, pip):
    for name in list(sys.modules):
        if name == package or name.startswith(package + "."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, package, None)  # makes `import package` raise ImportError
    with pytest.raises(ImportError, match=package) as info:
        cls()
    assert f"pip install {pip}" in str(info.value).replace('"', "")


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_dataset(reference, hardware_robot):
    distributed = pytest.importorskip("distributed", reason="dask[distributed] is not installed")
    t0 = time.perf_counter()
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with make_executor("dask", address=cluster.scheduler_address) as ex:
            assert_same_result(run_experiments(SETTINGS, robot=hardware_robot, executor=ex), reference)
            out = ex.map(_square_and_blas_threads, range(5))
            assert out == [(i * i, 1) for i in range(5)]
    # A cluster the executor starts and owns, closed with it.
    with DaskExecutor(max_workers=2) as ex:
        assert_same_result(run_experiments(SETTINGS, robot=hardware_robot, executor=ex), reference)
    assert ex.client.status == "closed"
    print(f"dask: {time.perf_counter() - t0:.1f} s")


@pytest.mark.slow
def test_ray_gives_the_same_dataset(reference, hardware_robot, monkeypatch):
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install ray)")
    # No address: a new local Ray, not the cluster ray.init(None) would join (RAY_ADDRESS, or the last
    # `ray start` on this machine).
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:9")
    with make_executor("ray", max_workers=2) as ex:
        assert_same_result(run_experiments(SETTINGS, robot=hardware_robot, executor=ex), reference)
        assert ex.map(_square_and_blas_threads, range(5)) == [(i * i, 1) for i in range(5)]
    assert not ray.is_initialized()
