"""A 3D view of the Stäubli Rx90 in the browser, with viser, that replays joint trajectories.

The web service starts one :class:`RobotViewer` at start-up and embeds its page (``viewer.url``)
in an iframe of the dashboard::

    viewer = RobotViewer(port=0)  # 0: any free port
    viewer.start()  # non-blocking: viser serves from its own threads
    viewer.load_trajectories({"nominal": nominal, "optimised": optimised})
    ...
    viewer.stop()

What it shows is the robot of the dynamics: ``thermopt_core/robot/data/rx90.urdf`` (its cylinder
and box visuals) loaded with ``viser.extras.ViserUrdf``, standing on a ground grid in the world
frame (z up, the base on the floor at the origin). Joint values are the controller's, in radians,
ordered ``joint_1 … joint_6``: the URDF already carries the Khalil–Dombre zero offsets
(docs/robot.md), so q = 0 is the arm vertical ("candle") and q goes to the URDF unchanged.

The replay panel has a dropdown choosing the trajectory, a Play/Pause button, a time slider (s)
to scrub, a speed slider (0.25× … 4×), a loop checkbox and a line with the current time and
the cycle length. A daemon thread advances the time at wall-clock rate × speed, about 30 times
a second, and poses the robot by linear interpolation of the samples. Every public method is
thread-safe; the same state is driven from Python (``play``, ``seek``, …) and from the page.

viser behaviours worth knowing (1.1.1):

- ``port=0`` works: the OS picks a free port and :attr:`RobotViewer.port` gives it. A port
  already in use is *not* an error: viser silently takes the next free one (port + 1, …);
  :attr:`port` tells, and a warning is logged. The ``_VISER_PORT_OVERRIDE`` environment
  variable, if set, overrides the port asked for.
- A host that cannot be bound makes viser hang forever in its constructor, so :meth:`start`
  first checks the host with a plain socket and raises :class:`OSError`.
- viser prints a banner on start and "Server stopped" on stop whatever ``verbose`` says.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import viser
import yourdfpy
from viser.extras import ViserUrdf

from thermopt_core.robot import DEFAULT_URDF

__all__ = ["N_JOINTS", "RobotViewer", "Trajectory"]

N_JOINTS = 6
MIN_SPEED, MAX_SPEED = 0.25, 4.0
_TICK_S = 1.0 / 30.0  # playback refresh period (wall clock)
_NO_TRAJECTORY = "(none)"
_ROOT_NODE = "/rx90"


def _float_array(value: object, name: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers: {exc}") from exc
    return array


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Joint samples of one motion or cycle, replayed by linear interpolation.

    Attributes:
        t: (N,) sample times in s, strictly increasing, N ≥ 2 (need not start at 0).
        q: (N, 6) joint values in rad, the controller's convention (joint_1 … joint_6).
        label: text shown in the viewer beside the time.

    The arrays are float copies, read-only. Construction validates the shapes and raises a
    :class:`ValueError` naming the field (``t``, ``q`` or ``label``).
    """

    t: np.ndarray
    q: np.ndarray
    label: str = field(default="")

    def __post_init__(self) -> None:
        t = _float_array(self.t, "t")
        q = _float_array(self.q, "q")
        if not isinstance(self.label, str):
            raise ValueError(f"label must be a str, got {type(self.label).__name__}")
        if t.ndim != 1:
            raise ValueError(f"t must have shape (N,), got {t.shape}")
        if t.shape[0] < 2:
            raise ValueError(f"t must hold at least 2 samples, got {t.shape[0]}")
        if not np.all(np.isfinite(t)):
            raise ValueError("t must be finite")
        if not np.all(np.diff(t) > 0):
            raise ValueError("t must be strictly increasing")
        if q.shape != (t.shape[0], N_JOINTS):
            raise ValueError(f"q must have shape (N, {N_JOINTS}) = ({t.shape[0]}, {N_JOINTS}), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError("q must be finite")
        t.setflags(write=False)
        q.setflags(write=False)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", q)

    @classmethod
    def from_samples(cls, t: object, q: object, label: str = "") -> Trajectory:
        """Build a trajectory from array-likes ``t`` (N,) s and ``q`` (N, 6) rad, validating them.

        Raises:
            ValueError: a shape, value or type is wrong; the message names the field.
        """
        return cls(t=t, q=q, label=label)  # type: ignore[arg-type]

    @property
    def start(self) -> float:
        """First sample time (s)."""
        return float(self.t[0])

    @property
    def end(self) -> float:
        """Last sample time (s)."""
        return float(self.t[-1])

    @property
    def duration(self) -> float:
        """Cycle length ``t[-1] - t[0]`` (s)."""
        return float(self.t[-1] - self.t[0])

    def configuration_at(self, time_s: float) -> np.ndarray:
        """Joint values (6,) rad at ``time_s`` (s), linear between samples, clamped to [start, end]."""
        t = self.t
        time_s = min(max(float(time_s), self.start), self.end)
        i = int(np.searchsorted(t, time_s, side="right")) - 1
        i = min(max(i, 0), t.shape[0] - 2)
        w = (time_s - t[i]) / (t[i + 1] - t[i])
        return (1.0 - w) * self.q[i] + w * self.q[i + 1]


@dataclass
class _Gui:
    """The viser handles of one running server."""

    server: viser.ViserServer
    urdf: ViserUrdf
    trajectory: viser.GuiDropdownHandle[str]
    status: viser.GuiMarkdownHandle
    play: viser.GuiButtonHandle
    time: viser.GuiSliderHandle[float]
    speed: viser.GuiSliderHandle[float]
    loop: viser.GuiCheckboxHandle


def _check_bindable(host: str) -> None:
    """Raise OSError if ``host`` cannot be bound (viser would hang forever trying)."""
    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except OSError as exc:
        raise OSError(f"viewer host {host!r} cannot be resolved: {exc}") from exc
    family, kind, proto, _, sockaddr = infos[0]
    try:
        with socket.socket(family, kind, proto) as sock:
            sock.bind(sockaddr)
    except OSError as exc:
        raise OSError(f"viewer host {host!r} cannot be bound: {exc}") from exc


class RobotViewer:
    """A viser server showing the Rx90 and replaying :class:`Trajectory` objects.

    Args:
        urdf_path: the robot's URDF; by default the one the dynamics load
            (``thermopt_core.robot.DEFAULT_URDF``). It must have 6 actuated joints.
        host: address to bind.
        port: port to bind; 0 picks a free one (see :attr:`port`).
        clock: the playback clock (s, monotonic); tests inject a manual one and call :meth:`tick`.

    Constructing loads the URDF but starts nothing; :meth:`start` starts the server and the
    playback thread, :meth:`stop` ends both. It can be started again after a stop; the
    trajectories, time and speed are kept. Also a context manager (start … stop).
    """

    def __init__(
        self,
        urdf_path: Path = DEFAULT_URDF,
        host: str = "127.0.0.1",
        port: int = 8080,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        urdf_path = Path(urdf_path)
        if not urdf_path.is_file():
            raise FileNotFoundError(f"urdf_path: no such file {urdf_path}")
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise ValueError(f"port must be an int in [0, 65535], got {port!r}")
        self._urdf_path = urdf_path
        self._clock = clock
        self._host = host
        self._requested_port = port
        self._urdf = yourdfpy.URDF.load(str(urdf_path), build_scene_graph=True, load_meshes=True)
        self._joint_names: tuple[str, ...] = tuple(self._urdf.actuated_joint_names)
        if len(self._joint_names) != N_JOINTS:
            raise ValueError(
                f"urdf_path: {urdf_path} has {len(self._joint_names)} actuated joints, expected {N_JOINTS}"
            )

        self._lock = threading.RLock()
        self._trajectories: dict[str, Trajectory] = {}
        self._selected: str | None = None
        self._time = 0.0
        self._q = np.zeros(N_JOINTS)
        self._playing = False
        self._speed = 1.0
        self._loop = True
        self._last_tick = self._clock()
        self._gui: _Gui | None = None
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        self._urdf.update_cfg(self._q)

    # ----------------------------------------------------------------------------------- lifecycle
    def start(self) -> None:
        """Start the viser server and the playback thread; returns at once. No-op if running.

        Raises:
            OSError: the host cannot be bound.
        """
        with self._lock:
            if self._gui is not None:
                return
            _check_bindable(self._host)
            server = viser.ViserServer(
                host=self._host, port=self._requested_port, label="Stäubli Rx90", verbose=False
            )
            actual = server.get_port()
            if self._requested_port not in (0, actual):
                logging.getLogger(__name__).warning(
                    "viewer port %d is in use; viser took port %d instead", self._requested_port, actual
                )
            try:
                self._gui = self._build(server)
            except BaseException:
                server.stop()
                raise
            self._sync_gui_locked()
            self._render_locked()
            self._last_tick = self._clock()
            self._stop_event = threading.Event()
            self._thread = threading.Thread(
                target=self._run, args=(self._stop_event,), name="RobotViewer-playback", daemon=True
            )
            self._thread.start()

    def stop(self) -> None:
        """Pause, end the playback thread and stop the viser server. No-op if not running."""
        with self._lock:
            gui, thread = self._gui, self._thread
            if gui is None:
                return
            self._advance_locked()
            self._playing = False
            self._gui, self._thread = None, None
            self._stop_event.set()
        if thread is not None:
            thread.join(timeout=5.0)
        gui.server.stop()

    def __enter__(self) -> RobotViewer:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    @property
    def is_running(self) -> bool:
        """Whether the server is started."""
        with self._lock:
            return self._gui is not None

    @property
    def port(self) -> int:
        """The port actually bound (differs from the one asked for if that was 0 or busy).

        Raises:
            RuntimeError: the viewer is not running.
        """
        with self._lock:
            if self._gui is None:
                raise RuntimeError("the viewer is not running: call start() first")
            return self._gui.server.get_port()

    @property
    def url(self) -> str:
        """HTTP address of the page, e.g. ``http://127.0.0.1:8080`` (a wildcard host maps to loopback).

        Raises:
            RuntimeError: the viewer is not running.
        """
        port = self.port
        host = {"0.0.0.0": "127.0.0.1", "": "127.0.0.1", "::": "::1"}.get(self._host, self._host)
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{port}"

    @property
    def urdf_path(self) -> Path:
        """The URDF shown."""
        return self._urdf_path

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The URDF's actuated joints, in the order of q: ``joint_1 … joint_6`` for the Rx90."""
        return self._joint_names

    # ------------------------------------------------------------------------------ configuration
    def show_configuration(self, q: object) -> None:
        """Pause playback and pose the robot at ``q`` (6,) rad, the controller's joint values.

        Raises:
            ValueError: q is not 6 finite numbers (the message names ``q``).
        """
        array = _float_array(q, "q")
        if array.shape != (N_JOINTS,):
            raise ValueError(f"q must have shape ({N_JOINTS},), got {array.shape}")
        if not np.all(np.isfinite(array)):
            raise ValueError("q must be finite")
        with self._lock:
            self._playing = False
            self._q = array
            self._render_locked()

    def current_configuration(self) -> np.ndarray:
        """The joint values (6,) rad the robot is shown at (a copy)."""
        with self._lock:
            return self._q.copy()

    def current_time(self) -> float:
        """The replay time (s) of the configuration shown, in the selected trajectory's time base."""
        with self._lock:
            return self._time

    def link_pose(self, link: str) -> np.ndarray:
        """World-from-``link`` homogeneous transform (4, 4), m, of the configuration shown."""
        with self._lock:
            if link not in self._urdf.link_map:
                raise ValueError(f"link: no link {link!r} in {self._urdf_path.name}")
            return np.array(self._urdf.get_transform(link), dtype=float)

    # ------------------------------------------------------------------------------- trajectories
    def load_trajectories(self, trajectories: Mapping[str, Trajectory]) -> None:
        """Replace the trajectories offered for replay (an empty mapping clears them).

        Selects the first one (or keeps the selection if its name is still there) at its start
        time; playback keeps playing or stays paused.

        Raises:
            ValueError: a key is not a non-empty str or a value is not a :class:`Trajectory`.
        """
        checked: dict[str, Trajectory] = {}
        for name, trajectory in trajectories.items():
            if not isinstance(name, str) or not name or name == _NO_TRAJECTORY:
                raise ValueError(f"trajectories: invalid name {name!r}")
            if not isinstance(trajectory, Trajectory):
                raise ValueError(
                    f"trajectories[{name!r}] must be a Trajectory, got {type(trajectory).__name__}"
                )
            checked[name] = trajectory
        with self._lock:
            self._trajectories = checked
            if self._selected not in checked:
                self._selected = next(iter(checked), None)
            if self._selected is None:
                self._playing = False
            self._sync_gui_locked()
            self._seek_locked(self._current_locked().start if self._selected else 0.0)

    @property
    def trajectory_names(self) -> tuple[str, ...]:
        """Names of the loaded trajectories, in the dropdown's order."""
        with self._lock:
            return tuple(self._trajectories)

    @property
    def selected(self) -> str | None:
        """Name of the trajectory being replayed, None if none is loaded."""
        with self._lock:
            return self._selected

    def select(self, name: str) -> None:
        """Replay trajectory ``name`` from its start; playing goes on if it was on.

        Raises:
            ValueError: no trajectory of that name.
        """
        with self._lock:
            if name not in self._trajectories:
                raise ValueError(f"name: no trajectory {name!r}; loaded: {list(self._trajectories)}")
            self._selected = name
            self._sync_gui_locked()
            self._seek_locked(self._trajectories[name].start)

    # ----------------------------------------------------------------------------------- playback
    def play(self) -> None:
        """Start advancing the time (from the start if paused at the end with loop off).

        Raises:
            RuntimeError: no trajectory is loaded.
        """
        with self._lock:
            trajectory = self._current_locked()
            if trajectory is None:
                raise RuntimeError("no trajectory loaded: call load_trajectories() first")
            if not self._loop and self._time >= trajectory.end:
                self._time = trajectory.start
            self._q = trajectory.configuration_at(self._time)
            self._playing = True
            self._last_tick = self._clock()
            self._render_locked()

    def pause(self) -> None:
        """Stop advancing the time; the robot stays where it is."""
        with self._lock:
            self._advance_locked()
            self._playing = False
            self._render_locked()

    @property
    def is_playing(self) -> bool:
        """Whether the time is advancing."""
        with self._lock:
            return self._playing

    def seek(self, time_s: float) -> None:
        """Move the replay to ``time_s`` (s, clamped to the trajectory) and pose the robot there.

        Raises:
            RuntimeError: no trajectory is loaded.
            ValueError: time_s is not finite.
        """
        time_s = float(time_s)
        if not math.isfinite(time_s):
            raise ValueError(f"time_s must be finite, got {time_s}")
        with self._lock:
            if self._current_locked() is None:
                raise RuntimeError("no trajectory loaded: call load_trajectories() first")
            self._seek_locked(time_s)

    @property
    def speed(self) -> float:
        """Replay speed, a multiple of real time in [0.25, 4]."""
        with self._lock:
            return self._speed

    def set_speed(self, speed: float) -> None:
        """Set the replay speed (× real time, in [0.25, 4]).

        Raises:
            ValueError: speed is outside [0.25, 4].
        """
        speed = float(speed)
        if not MIN_SPEED <= speed <= MAX_SPEED:
            raise ValueError(f"speed must be in [{MIN_SPEED}, {MAX_SPEED}], got {speed}")
        with self._lock:
            self._advance_locked()  # the time so far ran at the old speed
            self._speed = speed
            if self._gui is not None:
                self._gui.speed.value = speed

    @property
    def loop(self) -> bool:
        """Whether playback wraps to the start at the end (else it pauses there)."""
        with self._lock:
            return self._loop

    def set_loop(self, loop: bool) -> None:
        """Wrap at the end (True) or pause there (False)."""
        with self._lock:
            self._loop = bool(loop)
            if self._gui is not None:
                self._gui.loop.value = self._loop

    # ----------------------------------------------------------------------------------- internals
    def _current_locked(self) -> Trajectory | None:
        return None if self._selected is None else self._trajectories[self._selected]

    def _seek_locked(self, time_s: float) -> None:
        trajectory = self._current_locked()
        if trajectory is None:
            self._time = 0.0
        else:
            self._time = min(max(time_s, trajectory.start), trajectory.end)
            self._q = trajectory.configuration_at(self._time)
        self._last_tick = self._clock()
        self._render_locked()

    def _advance_locked(self) -> None:
        """Bring the time up to now if playing (wrapping or pausing at the end)."""
        now = self._clock()
        elapsed, self._last_tick = now - self._last_tick, now
        trajectory = self._current_locked()
        if not self._playing or trajectory is None:
            return
        t = self._time + elapsed * self._speed
        if t > trajectory.end:
            if self._loop:
                t = trajectory.start + (t - trajectory.start) % trajectory.duration
            else:
                t, self._playing = trajectory.end, False
        self._time = t
        self._q = trajectory.configuration_at(t)

    def tick(self) -> None:
        """Advance the playback to the clock now and render (what the playback thread does ~30×/s)."""
        with self._lock:
            if self._playing:
                self._advance_locked()
                self._render_locked()

    def _run(self, stop_event: threading.Event) -> None:
        """Playback thread: advance and render every tick until ``stop_event``."""
        while not stop_event.wait(_TICK_S):
            with self._lock:
                if stop_event.is_set():
                    return
                if self._playing:
                    self._advance_locked()
                    self._render_locked()

    def _render_locked(self) -> None:
        """Pose the robot at ``self._q`` and refresh the time widgets."""
        gui = self._gui
        if gui is None:
            self._urdf.update_cfg(self._q)
            return
        gui.urdf.update_cfg(self._q)  # also updates self._urdf, which it wraps
        trajectory = self._current_locked()
        if trajectory is None:
            gui.status.content = "No trajectory loaded."
        else:
            gui.time.value = self._time
            label = f"**{trajectory.label}** · " if trajectory.label else ""
            gui.status.content = f"{label}t = {self._time:.2f} s · cycle {trajectory.duration:.2f} s"
        gui.play.label = "Pause" if self._playing else "Play"
        gui.play.icon = viser.Icon.PLAYER_PAUSE if self._playing else viser.Icon.PLAYER_PLAY

    def _sync_gui_locked(self) -> None:
        """Refresh the dropdown and the time slider's range after the trajectories changed."""
        gui = self._gui
        if gui is None:
            return
        trajectory = self._current_locked()
        if trajectory is None:
            gui.trajectory.options = (_NO_TRAJECTORY,)
            gui.trajectory.value = _NO_TRAJECTORY
        else:
            assert self._selected is not None
            gui.trajectory.options = tuple(self._trajectories)
            gui.trajectory.value = self._selected
            step = min(0.01, trajectory.duration / 100.0)
            gui.time.min, gui.time.max, gui.time.step = trajectory.start, trajectory.end, step
            gui.time.precision = min(6, max(2, math.ceil(-math.log10(step))))
        for handle in (gui.trajectory, gui.play, gui.time):
            handle.disabled = trajectory is None

    def _build(self, server: viser.ViserServer) -> _Gui:
        """Create the scene (grid, robot) and the replay panel on ``server``."""
        server.scene.add_grid("/ground", width=4.0, height=4.0, cell_size=0.1, section_size=0.5)
        server.scene.add_frame(_ROOT_NODE, show_axes=False)
        urdf = ViserUrdf(server, self._urdf, root_node_name=_ROOT_NODE)
        server.initial_camera.position = (1.7, -1.7, 1.3)
        server.initial_camera.look_at = (0.2, 0.0, 0.6)

        with server.gui.add_folder("Replay"):
            dropdown = server.gui.add_dropdown("Trajectory", (_NO_TRAJECTORY,), disabled=True)
            status = server.gui.add_markdown("No trajectory loaded.")
            play = server.gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            time_slider = server.gui.add_slider("Time (s)", 0.0, 1.0, 0.01, 0.0, disabled=True)
            speed = server.gui.add_slider("Speed (×)", MIN_SPEED, MAX_SPEED, 0.25, self._speed)
            loop = server.gui.add_checkbox("Loop", self._loop)

        # Our own writes to these handles call the callbacks synchronously with no client:
        # only the page's events (client_id set, run in viser's thread pool) act.
        @dropdown.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client_id is None:
                return
            with self._lock:
                if event.target.value in self._trajectories:
                    self.select(event.target.value)

        @play.on_click
        def _(event: viser.GuiEvent) -> None:
            if event.client_id is None:
                return
            with self._lock:
                if self._playing:
                    self.pause()
                elif self._selected is not None:
                    self.play()

        @time_slider.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client_id is None:
                return
            with self._lock:
                if self._selected is not None:
                    self._seek_locked(float(event.target.value))

        @speed.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client_id is not None:
                self.set_speed(min(max(event.target.value, MIN_SPEED), MAX_SPEED))

        @loop.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client_id is not None:
                self.set_loop(event.target.value)

        return _Gui(server, urdf, dropdown, status, play, time_slider, speed, loop)
