import socket

import httpx
import numpy as np
import pytest
import viser

from server.viewer import RobotViewer, Trajectory
from thermopt_core.robot import DEFAULT_URDF, FLAT_CONFIGURATION, JOINT_NAMES, default_rx90

pytestmark = pytest.mark.timeout(60)


def _samples(duration: float, n: int = 201) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, duration, n)
    phase = 2 * np.pi * t / duration
    q = np.column_stack([0.3 * np.sin(phase + k) * (k + 1) / 6 for k in range(6)])
    return t, q


def _interp(trajectory: Trajectory, time_s: float) -> np.ndarray:
    return np.array([np.interp(time_s, trajectory.t, trajectory.q[:, j]) for j in range(6)])


@pytest.fixture(scope="module")
def rx90():
    return default_rx90()


class ManualClock:
    """The viewer's playback clock, moved by the test: no test sleeps for the playback."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture(scope="module")
def clock() -> ManualClock:
    return ManualClock()


@pytest.fixture(scope="module")
def running(clock):
    viewer = RobotViewer(port=0, clock=clock)
    viewer.start()
    yield viewer
    viewer.stop()


@pytest.fixture
def viewer(running):
    running.pause()
    running.set_speed(1.0)
    running.set_loop(True)
    running.load_trajectories({})
    return running


# ------------------------------------------------------------------------------------- Trajectory
@pytest.mark.parametrize(
    ("t", "q", "field"),
    [
        (np.zeros((3, 1)), np.zeros((3, 6)), "t"),
        ([0.0], np.zeros((1, 6)), "t"),
        ([0.0, 1.0, 1.0], np.zeros((3, 6)), "t"),
        ([0.0, np.nan, 2.0], np.zeros((3, 6)), "t"),
        (["a", "b"], np.zeros((2, 6)), "t"),
        ([0.0, 1.0, 2.0], np.zeros((3, 5)), "q"),
        ([0.0, 1.0, 2.0], np.zeros((2, 6)), "q"),
        ([0.0, 1.0, 2.0], np.zeros(6), "q"),
        ([0.0, 1.0], [[0.0] * 6, [np.inf] * 6], "q"),
    ],
)
def test_bad_samples_raise_value_error_naming_the_field(t, q, field):
    with pytest.raises(ValueError, match=rf"^{field} "):
        Trajectory.from_samples(t, q, "bad")


def test_bad_label_raises_value_error_naming_it():
    with pytest.raises(ValueError, match=r"^label "):
        Trajectory.from_samples([0.0, 1.0], np.zeros((2, 6)), label=3)  # type: ignore[arg-type]


def test_trajectory_is_a_read_only_copy_and_interpolates_like_numpy():
    t, q = _samples(2.0, n=17)
    trajectory = Trajectory.from_samples(t, q, "nominal")
    q[0, 0] = 99.0
    assert trajectory.q[0, 0] != 99.0
    assert not trajectory.q.flags.writeable and not trajectory.t.flags.writeable
    assert trajectory.duration == pytest.approx(2.0)
    for time_s in (0.0, 0.123, 0.5, 1.0001, 1.999, 2.0):
        np.testing.assert_allclose(
            trajectory.configuration_at(time_s), _interp(trajectory, time_s), atol=1e-12
        )
    np.testing.assert_allclose(trajectory.configuration_at(-1.0), trajectory.q[0])
    np.testing.assert_allclose(trajectory.configuration_at(5.0), trajectory.q[-1])


# ---------------------------------------------------------------------------------------- viewer
def test_constructing_starts_nothing_and_reads_the_dynamics_urdf(rx90):
    viewer = RobotViewer()
    assert viewer.urdf_path == DEFAULT_URDF
    assert viewer.joint_names == JOINT_NAMES
    assert not viewer.is_running
    with pytest.raises(RuntimeError):
        _ = viewer.url
    # Same joint convention as the dynamics: q goes to the URDF unchanged.
    viewer.show_configuration(FLAT_CONFIGURATION)
    np.testing.assert_allclose(
        viewer.link_pose("flange")[:3, 3], rx90.flange_position(FLAT_CONFIGURATION), atol=1e-9
    )
    viewer.show_configuration(np.zeros(6))
    np.testing.assert_allclose(viewer.link_pose("flange")[:3, 3], [0, 0, 1.405], atol=1e-9)


def test_starts_on_a_free_port_serves_the_page_and_stops():
    viewer = RobotViewer(port=0)
    viewer.start()
    try:
        assert viewer.is_running and viewer.port > 0
        assert viewer.url == f"http://127.0.0.1:{viewer.port}"
        response = httpx.get(viewer.url, timeout=10.0)
        assert response.status_code == 200
        assert "text/html" in response.headers["content-type"]
        assert viewer.joint_names == JOINT_NAMES  # the 6 actuated joints ViserUrdf poses
        assert len(viewer._gui.urdf.get_actuated_joint_names()) == 6
    finally:
        viewer.stop()
    assert not viewer.is_running
    with pytest.raises(RuntimeError):
        _ = viewer.port
    viewer.stop()  # idempotent
    with viewer:  # and it starts again
        assert httpx.get(viewer.url, timeout=10.0).status_code == 200
    assert not viewer.is_running


def test_a_host_that_cannot_be_bound_raises_instead_of_hanging():
    # 192.0.2.1 (TEST-NET-1) is no local address: bind() fails at once, nothing is sent.
    with pytest.raises(OSError, match="cannot be bound"):
        RobotViewer(host="192.0.2.1", port=0).start()


def test_a_busy_port_is_reported_as_the_port_viser_took_instead():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        viewer = RobotViewer(port=taken)
        viewer.start()
        try:
            assert viewer.port != taken
            assert httpx.get(viewer.url, timeout=10.0).status_code == 200
        finally:
            viewer.stop()


def test_show_configuration_validates_q_and_pauses(viewer, rx90):
    viewer.load_trajectories({"nominal": Trajectory.from_samples(*_samples(2.0), "nominal")})
    viewer.play()
    viewer.show_configuration(FLAT_CONFIGURATION)
    assert not viewer.is_playing
    np.testing.assert_array_equal(viewer.current_configuration(), FLAT_CONFIGURATION)
    np.testing.assert_allclose(
        viewer.link_pose("flange")[:3, 3], rx90.flange_position(FLAT_CONFIGURATION), atol=1e-9
    )
    for bad in (np.zeros(5), np.zeros((1, 6)), [0, 0, 0, 0, 0, np.nan], "abcdef"):
        with pytest.raises(ValueError, match=r"^q "):
            viewer.show_configuration(bad)


def test_load_trajectories_validates_and_selects(viewer):
    a = Trajectory.from_samples(*_samples(2.0), "nominal")
    b = Trajectory.from_samples(np.linspace(1.0, 4.0, 31), np.ones((31, 6)), "optimised")
    with pytest.raises(ValueError, match=r"trajectories\['x'\]"):
        viewer.load_trajectories({"x": (a.t, a.q)})  # type: ignore[dict-item]
    viewer.load_trajectories({"nominal": a, "optimised": b})
    assert viewer.trajectory_names == ("nominal", "optimised")
    assert viewer.selected == "nominal" and viewer.current_time() == 0.0
    viewer.select("optimised")
    assert viewer.current_time() == 1.0
    np.testing.assert_array_equal(viewer.current_configuration(), np.ones(6))
    with pytest.raises(ValueError, match="name"):
        viewer.select("missing")
    viewer.load_trajectories({})
    assert viewer.selected is None and not viewer.is_playing
    with pytest.raises(RuntimeError):
        viewer.play()


def test_playback_advances_at_speed_pauses_and_scrubs(viewer, rx90, clock):
    trajectory = Trajectory.from_samples(*_samples(2.0), "nominal")
    viewer.load_trajectories({"nominal": trajectory})
    viewer.set_loop(False)
    viewer.set_speed(2.0)
    viewer.play()
    clock.advance(0.5)
    viewer.tick()
    advanced = viewer.current_time()
    assert advanced == pytest.approx(1.0)  # 1 s of trajectory time in 0.5 s of clock time at 2×

    viewer.pause()
    paused_at = viewer.current_time()
    assert paused_at == advanced
    clock.advance(0.2)
    viewer.tick()
    assert not viewer.is_playing
    assert viewer.current_time() == paused_at
    np.testing.assert_allclose(viewer.current_configuration(), _interp(trajectory, paused_at), atol=1e-12)

    viewer.seek(0.737)
    assert viewer.current_time() == pytest.approx(0.737)
    expected = _interp(trajectory, 0.737)
    np.testing.assert_allclose(viewer.current_configuration(), expected, atol=1e-12)
    np.testing.assert_allclose(viewer.link_pose("flange")[:3, 3], rx90.flange_position(expected), atol=1e-9)
    assert viewer._gui.time.value == pytest.approx(0.737)  # the slider follows

    viewer.seek(10.0)
    assert viewer.current_time() == 2.0
    with pytest.raises(ValueError, match="speed"):
        viewer.set_speed(8.0)
    with pytest.raises(ValueError, match="time_s"):
        viewer.seek(float("nan"))


def test_playback_loops_over_a_short_cycle(viewer, clock):
    viewer.load_trajectories({"short": Trajectory.from_samples(*_samples(0.2, n=21), "short")})
    viewer.set_speed(1.0)
    viewer.play()
    clock.advance(0.53)
    viewer.tick()
    assert viewer.is_playing
    assert viewer.current_time() == pytest.approx(0.13)  # 0.53 s wrapped over a 0.2 s cycle
    viewer.pause()


def test_without_loop_playback_stops_at_the_end(viewer, clock):
    trajectory = Trajectory.from_samples(*_samples(0.2, n=21), "short")
    viewer.load_trajectories({"short": trajectory})
    viewer.set_loop(False)
    viewer.set_speed(4.0)
    viewer.play()
    clock.advance(0.4)
    viewer.tick()
    assert not viewer.is_playing
    assert viewer.current_time() == 0.2
    np.testing.assert_allclose(viewer.current_configuration(), trajectory.q[-1])


def test_page_events_drive_the_replay(viewer):
    a = Trajectory.from_samples(*_samples(2.0), "nominal")
    b = Trajectory.from_samples(np.linspace(0.0, 3.0, 31), np.ones((31, 6)), "optimised")
    viewer.load_trajectories({"nominal": a, "optimised": b})
    gui = viewer._gui

    def client_sets(handle, value=None):
        # What viser does on a browser's update: store the value, run the callbacks with a client id.
        if value is not None:
            handle._impl.value = value
        for callback in handle._impl.update_cb:
            callback(viser.GuiEvent(client=None, client_id=1, target=handle))

    client_sets(gui.time, 1.25)
    assert viewer.current_time() == pytest.approx(1.25)
    np.testing.assert_allclose(viewer.current_configuration(), _interp(a, 1.25), atol=1e-12)
    client_sets(gui.speed, 0.5)
    assert viewer.speed == 0.5
    client_sets(gui.play)
    assert viewer.is_playing and gui.play.label == "Pause"
    client_sets(gui.play)
    assert not viewer.is_playing and gui.play.label == "Play"
    client_sets(gui.trajectory, "optimised")
    assert viewer.selected == "optimised" and gui.time.max == 3.0
    client_sets(gui.loop, False)
    assert not viewer.loop
