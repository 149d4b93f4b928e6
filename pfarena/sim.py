"""The fixed-dt loop: physics + controller + battery + tasks, emitting immutable snapshots.

A control step, for all robots at once (numpy masks, no Python loop over robots):

1. switch mode: latch ``to_charger`` for robots that must charge now (``controller.divert``: the
   paper's ``beta/alpha`` threshold, or the energy rule) and pick their charger
   (``controller.charger_choice``); at chargers with limited slots, robots near a full charger
   join its first-come, first-served queue and wait at a waiting point (:mod:`pfarena.energy`);
2. pick each robot's attractor terms and the gradient of its field at its position;
3. command ``-grad U`` clipped to ``max_step`` and to ``arrival_gain`` times the distance to the
   target; an escaping robot's step is bent or replaced (:mod:`pfarena.escape`); zero while
   charging or depleted; the velocity ``step/dt`` goes through the safety brake and to the physics,
   whose drive servos each robot toward it with a bounded force in every substep;
4. drain batteries by the distance actually travelled and the time spent (idle drain while
   queued); flat -> depleted;
5. arrivals: at its charger (holding a slot, if slots are limited) -> charge, instantly or at the
   charger's rate; at the task target -> swap goal/home;
6. stall detection: net motion below ``stall_distance`` over ``stall_window`` steps; a stalled
   robot starts an escape (``controller.escape``).

Time is an integer tick ``step``; ``time = step * dt``. Randomness comes from one
``np.random.default_rng(seed)`` per simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from . import kernels
from .controller import Controller
from .controllers.base import ControllerError, TeamState, check_command
from .energy import Batteries, Chargers, Diversion
from .errors import InputError
from .level import Level
from .modes import CHARGING, DEPLETED, MODES, QUEUED, STALLED, TO_CHARGER, TO_GOAL, TO_HOME  # noqa: F401 (re-exported)
from .physics import World, drive_force
from .records import maker


@dataclass(frozen=True)
class Event:
    """Something that happened at a control step.

    ``kind``: ``goal``, ``home`` (arrivals), ``queue`` (joined a full charger's queue; ``value``: the
    battery), ``charge`` (charging began), ``charged`` (full again), ``depleted``, ``stall``,
    ``unstall``, ``contact`` (a contact episode began) or ``separate`` (it ended). ``robot`` is a
    robot id; ``other`` the id of the place or body involved (for contacts, the other robot,
    obstacle or wall); ``detail`` holds the contact kind; ``value`` the closing speed at impact
    (``contact``, units/s), the episode's summed impulse (``separate``), or the battery level (for
    ``charge``: the battery the robot arrived with, before charging; for ``charged``: after). The
    episodes themselves are in :attr:`Simulation.contacts`.
    """

    step: int
    kind: str
    robot: str
    other: str = ""
    detail: str = ""
    value: float = 0.0


@dataclass(frozen=True)
class Snapshot:
    """The state after ``step`` control steps. Arrays are fresh copies, ``(N, ...)`` in level order."""

    step: int
    time: float
    positions: np.ndarray  # (N, 2) world units
    velocities: np.ndarray  # (N, 2) units/s
    batteries: np.ndarray  # (N,) percent
    modes: np.ndarray  # (N,) int8, index into MODES
    targets: np.ndarray  # (N,) int, index into Simulation.place_ids
    odometer: np.ndarray  # (N,) distance travelled so far
    events: tuple[Event, ...] = ()
    energy: np.ndarray | None = None  # (N,) battery used so far, percent of each robot's own battery
    #: Where the contact episodes that touched during this step touched last, (M, 2) world units, and
    #: (M,) bool: True for those that began in this step.
    contact_points: np.ndarray = field(default_factory=lambda: _NO_POINTS)
    contact_new: np.ndarray = field(default_factory=lambda: _NO_NEW)


_new_snapshot = maker(Snapshot)  # Snapshot(...) without the frozen dataclass's per-field __init__
_new_state = maker(TeamState)
_NO_ROWS = np.zeros(0, dtype=np.intp)
#: The flags that set a robot's mode over to_goal / to_home, in the order _labels applies them (a
#: later one wins), and their codes for the labels kernel, which takes the flags in this order.
_LABEL_ORDER = (("to_charger", TO_CHARGER), ("stalled", STALLED), ("_queued", QUEUED), ("charging", CHARGING),
                ("depleted", DEPLETED))
_LABEL_CODES = np.array([code for _, code in _LABEL_ORDER], dtype=np.int64)

_NO_POINTS = np.zeros((0, 2))
_NO_POINTS.flags.writeable = False
_NO_NEW = np.zeros(0, dtype=bool)
_NO_NEW.flags.writeable = False


#: Bytes a run needs per robot and per obstacle, measured (pymunk bodies, shapes and joints, the
#: controller's neighbour lists, the step's arrays, the metrics), with a margin; plus a fixed part
#: (the free-space grid and the distance fields it keeps).
BYTES_PER_ROBOT = 16_000
BYTES_PER_OBSTACLE = 4_000
BYTES_FIXED = 64 * 1024 * 1024


class LevelTooLarge(InputError):
    """A level whose run would not fit in the memory available; raised before anything is built."""


def memory_needed(level: Level) -> int:
    """Estimated bytes a :class:`Simulation` of ``level`` needs (see BYTES_PER_ROBOT)."""
    return BYTES_FIXED + BYTES_PER_ROBOT * len(level.robots) + BYTES_PER_OBSTACLE * len(level.obstacles)


def memory_available() -> int | None:
    """Bytes of memory available now (Linux ``MemAvailable``), or None where it cannot be told."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_memory(level: Level) -> None:
    """Raise :class:`LevelTooLarge` (one line) when ``level`` would not fit in the memory available."""
    need, have = memory_needed(level), memory_available()
    if have is not None and need > have:
        gib = 1024**3
        raise LevelTooLarge(f"level: {len(level.robots)} robots and {len(level.obstacles)} obstacles need about "
                            f"{need / gib:.1f} GiB of memory, more than the {have / gib:.1f} GiB available; "
                            "use fewer robots")


#: A robot on its way to a charger that has come no closer to it by 1 unit for this many control
#: steps chooses again, leaving that charger out if it can reach another (switch mode, path choice).
NO_PROGRESS_STEPS = 200


class Simulation:
    """One run of a level. ``seed=None`` uses ``level.run.seed``. ``grid``: a
    :class:`~pfarena.navgrid.NavGrid` of the same geometry to use instead of building one (runs of
    a :class:`~pfarena.batch.Batch` share it; the run is the same either way). A level whose run
    would not fit in the memory available raises :class:`LevelTooLarge` before anything is built.

    >>> from pfarena.level import load_level  # doctest: +SKIP
    >>> sim = Simulation(load_level("levels/paper.json"))  # doctest: +SKIP
    >>> for snap in sim.run(100): pass  # doctest: +SKIP
    """

    def __init__(self, level: Level, seed: int | None = None, controller=None, brake: bool = False, grid=None):
        check_memory(level)
        self.level = level
        self.seed = level.run.seed if seed is None else int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.ctrl = Controller(level, accel=drive_force(level) / level.physics.robot_mass)
        self.world = World(level)
        self._wire_controller(level, controller, brake)
        self._grid = None
        if grid is not None:  # a grid of the same geometry, shared with other runs (pfarena.batch)
            self._grid = grid
            if self.escape is not None and getattr(self.escape, "_grid", None) is None:
                self.escape._grid = grid
        self.dt = level.run.dt
        n = self.n = len(level.robots)
        self.robot_ids = tuple(r.id for r in level.robots)

        places = [*level.homes, *level.goals, *level.chargers]
        self.place_ids = tuple(p.id for p in places)
        self.place_kinds = tuple(["home"] * len(level.homes) + ["goal"] * len(level.goals)
                                 + ["charger"] * len(level.chargers))
        self.place_pos = np.array([[p.x, p.y] for p in places], dtype=np.float64)
        index = {p: k for k, p in enumerate(self.place_ids)}
        self.goal_idx = np.array([index[r.goal] for r in level.robots], dtype=np.intp)
        self.home_idx = np.array([index[r.home] for r in level.robots], dtype=np.intp)
        first_charger = len(level.homes) + len(level.goals)
        self.charger_idx = np.arange(first_charger, len(places), dtype=np.intp)
        self.has_chargers = len(self.charger_idx) > 0
        self.threshold = level.switch_threshold
        self.switch = level.controller.mode == "switch" and self.has_chargers
        self.inv_dt = 1.0 / self.dt

        c = level.controller
        self.arrival_r2 = c.arrival_radius**2
        self.window = c.stall_window
        self.stall_distance = c.stall_distance
        self.stall_d2 = c.stall_distance**2
        self.unstall_d2 = (2.0 * c.stall_distance) ** 2
        self.bat = Batteries(level)
        self.first_charger = first_charger
        radii = np.array([r.radius for r in level.robots], dtype=np.float64)
        self.chargers = Chargers(level, lambda: self.grid, radii, self.dt)
        self.limited = self.switch_limited = self.chargers.limited
        self.diversion = Diversion(level, lambda: self.grid, self.bat, self.chargers, self.place_pos) \
            if self.has_chargers else None
        self.energy_rule = self.switch and c.divert == "energy"
        self.by_path = self.switch and (c.divert == "energy" or c.charger_choice == "least_time"
                                        or len(level.chargers) > 1)
        self._queued = self.chargers.queued

        self.step_count = 0
        self._pos = self.world.positions
        self.battery = np.array([r.battery for r in level.robots], dtype=np.float64)
        self.heading_home = np.zeros(n, dtype=bool)  # task: False -> goal, True -> home
        self.to_charger = np.zeros(n, dtype=bool)  # switch-mode latch
        self.charging = np.zeros(n, dtype=bool)
        self.depleted = np.zeros(n, dtype=bool)
        self.stalled = np.zeros(n, dtype=bool)
        self._was_stalled = self.stalled.copy()
        #: Robots on their way to a charger: the closest they have come to it (straight line) and
        #: the step they last came 1 unit closer (:meth:`_divert`: a robot that makes no progress for
        #: NO_PROGRESS_STEPS tries another charger).
        self._charger_best = np.full(n, np.inf)
        self._charger_since = np.zeros(n, dtype=np.int64)
        self.charger_of = np.full(n, -1 if not self.has_chargers else self.charger_idx[0], dtype=np.intp)
        self.odometer = np.zeros(n)
        self.energy_used = np.zeros(n)
        self._none = np.zeros(n, dtype=bool)
        self._switched_for = -1  # the step whose mode switches are made (see _switch_modes)
        self._switched = (self._none, self._none)
        self._charger_tree = None
        self._label_key = self._labels_cache = None
        self._target_pos = (None, None)  # (targets, their positions) for the team state, read-only
        self._views: dict[int, np.ndarray] = {}  # read-only views for the team state (_read_only)
        self._history = np.repeat(self._pos[None], self.window, axis=0)
        self._window_start = np.zeros(n, dtype=np.int64)  # step at which each robot's stall window began
        self._last_events: tuple[Event, ...] = ()
        self._contact_points = (_NO_POINTS, _NO_NEW)
        self._obstacle_ids = tuple(o.id for o in level.obstacles)
        from .metrics import MetricsCollector

        self._metrics = MetricsCollector(self)
        self._refresh_places()
        self._update_chargers()
        self._metrics.update(self.snapshot())

    # -- the controller ------------------------------------------------------------------------

    def _wire_controller(self, level: Level, controller, brake: bool) -> None:
        """The controller that drives the robots (default: the paper's field controller, with its
        escape), set up with this run's level and generator; ``brake`` applies the field's safety
        brake to the commands of any other controller, or to :meth:`step`'s ``command``."""
        from .controllers.field import FieldController

        if controller is None:
            controller = FieldController()
        elif not callable(getattr(controller, "command", None)):
            raise TypeError(f"controller: {type(controller).__name__} has no command(state) method")
        self.controller = controller
        self._who = (None, "")  # (controller, its name in command errors)
        self.is_field = isinstance(controller, FieldController)
        setup = getattr(controller, "setup", None)
        if callable(setup):
            setup(level, self.rng)
        #: The field controller's escape (its state arrays), or None for another controller.
        self.escape = controller.escape if self.is_field else None
        self.max_speed = level.controller.max_step / level.run.dt
        self.brake = bool(brake)
        self._brake_ctrl = None
        if self.brake:
            lv = level if level.controller.safety == "brake" else level.with_overrides({"controller.safety": "brake"})
            self._brake_ctrl = Controller(lv, accel=drive_force(level) / level.physics.robot_mass)
        self._sense_cache: dict = {}
        self._shaped = tuple(o for o in level.obstacles if o.shape != "circle")  # TeamState.shaped_obstacles

    def team_state(self) -> TeamState:
        """The state the controller sees at the next step (:class:`~pfarena.controllers.base.TeamState`):
        read-only views of the simulation's arrays, valid until the next step. The next step's
        mode switches (a battery below the threshold latches ``to_charger``) are made first, as
        the step itself would make them, so an outside controller given this state commands
        exactly what the simulation's own controller would."""
        busy = self.depleted | self.charging
        self._switch_modes(busy, np.count_nonzero(busy))
        return self._team_state(busy)

    def _team_state(self, busy: np.ndarray) -> TeamState:
        """The team state; ``busy`` is the step's ``depleted | charging`` (made read-only here)."""
        modes, targets = self._labels()
        views = []
        for a in (self._pos, self.battery, self.stalled):
            a = a.view()
            a.flags.writeable = False
            views.append(a)
        pos, bat, stalled = views
        to_charger = self.to_charger | self.charging  # fresh, as busy is: no views needed
        to_charger.flags.writeable = busy.flags.writeable = False
        task_pos = self._read_only(self._task_pos)
        charger_pos = self._read_only(self._charger_pos) if self.has_chargers else None
        if self._target_pos[0] is not targets:  # the targets' positions change with the targets
            tp = self.place_pos[targets]
            tp.flags.writeable = False
            self._target_pos = (targets, tp)
        return _new_state(self.step_count, self.time, self.dt, self.max_speed, pos, self.world.velocities, bat,
                          modes, targets, self._target_pos[1], task_pos, charger_pos, to_charger, busy, stalled,
                          self.ctrl.robot_r, self.ctrl.obstacles, self.ctrl.obs_r,
                          (self.level.width, self.level.height), self._sense_cache, {}, self._shaped)

    def _read_only(self, a: np.ndarray) -> np.ndarray:
        """A read-only view of ``a``, kept while ``a`` is the same array (the places' positions
        change on events only)."""
        v = self._views.get(id(a))
        if v is None or v.base is not a:
            if len(self._views) > 8:
                self._views.clear()
            v = self._views[id(a)] = a.view()
            v.flags.writeable = False
        return v

    def _command(self, command, busy: np.ndarray, any_busy: int) -> np.ndarray:
        """The velocities ``(N, 2)`` units/s that go to the physics this step: ``command`` or the
        controller's, checked and bounded to ``max_speed`` (:func:`check_command`), 0 for busy
        robots, and through the safety brake when ``brake`` was asked for."""
        external = command is not None
        if not external:
            try:
                command = self.controller.command(self._team_state(busy))
            except (ControllerError, KeyboardInterrupt):
                raise
            except Exception as e:
                if self.is_field:
                    raise
                from .controllers.loader import one_line

                raise ControllerError(f"controller {type(self.controller).__name__}.command raised at step "
                                      f"{self.step_count + 1}: {one_line(e)}") from e
        if external:
            who = "step(command)"
        else:  # the controller's name for the messages, made once per controller
            if self._who[0] is not self.controller:
                self._who = (self.controller, f"controller {type(self.controller).__name__}.command")
            who = self._who[1]
        cmd = check_command(command, self.n, self.max_speed, self.robot_ids, who)
        if any_busy:
            cmd[busy] = 0.0
        if self._brake_ctrl is not None and (external or not self.is_field):
            b = self._brake_ctrl
            pos, k, w = self._terms()
            b.gradients(self._pos, pos, k, w)  # this step's neighbours, for the brake
            cmd = b.safe_velocity(cmd)
        return cmd

    @property
    def grid(self):
        """The level's free-space grid (:class:`pfarena.navgrid.NavGrid`), built on first use."""
        if self._grid is None:
            if self.escape is not None:
                self._grid = self.escape.grid  # one grid for the escapes and the chargers
            else:
                from .navgrid import NavGrid

                self._grid = NavGrid(self.level)
        return self._grid

    # -- read-only state ---------------------------------------------------------------------

    @property
    def positions(self) -> np.ndarray:
        return self._pos.copy()

    @property
    def velocities(self) -> np.ndarray:
        return self.world.velocities

    @property
    def batteries(self) -> np.ndarray:
        return self.battery.copy()

    @property
    def time(self) -> float:
        return self.step_count * self.dt

    @property
    def task_targets(self) -> np.ndarray:
        """Place index of each robot's goal or home, whichever its shuttle heads for."""
        return np.where(self.heading_home, self.home_idx, self.goal_idx)

    @property
    def targets(self) -> np.ndarray:
        """Place index of each robot's current attractor (goal, home or charger), ``(N,)`` read-only."""
        return self._labels()[1]

    @property
    def modes(self) -> np.ndarray:
        """Each robot's mode, ``(N,)`` int8 codes into MODES, read-only."""
        return self._labels()[0]

    def _labels(self) -> tuple[np.ndarray, np.ndarray]:
        """Modes and targets, recomputed only when the state they derive from changed (they change
        on events, not every step)."""
        cached = self._labels_cache
        fast = kernels.kernel("labels_same")
        if fast is not None:  # one compiled pass: are the cached modes and targets still right?
            if cached is not None and fast(self.heading_home, self.to_charger, self.stalled, self._queued,
                                           self.charging, self.depleted, self.charger_of, self.home_idx,
                                           self.goal_idx, _LABEL_CODES, *cached):
                return cached
            key = None
        else:
            key = b"".join(a.tobytes() for a in (self.heading_home, self.to_charger, self.charging, self.depleted,
                                                 self.stalled, self.charger_of, self._queued))
        if key is None or key != self._label_key:
            m = self.heading_home.astype(np.int8)  # TO_GOAL = 0, TO_HOME = 1
            for name, code in _LABEL_ORDER:
                mask = getattr(self, name)
                if np.count_nonzero(mask):
                    m[mask] = code
            t = np.where(self.to_charger | self.charging, self.charger_of, self.task_targets)
            m.flags.writeable = False
            t.flags.writeable = False
            self._label_key, self._labels_cache = key, (m, t)
        return self._labels_cache

    def mode_names(self) -> list[str]:
        return [MODES[m] for m in self.modes]

    def snapshot(self) -> Snapshot:
        """The current state as an immutable Snapshot: fresh arrays, marked read-only."""
        modes, targets = self._labels()  # cached, already read-only
        arrays = (self._pos.copy(), self.world.velocities, self.battery.copy(), self.odometer.copy(),
                  self.energy_used.copy())
        for a in arrays:
            a.flags.writeable = False
        pos, vel, bat, odo, used = arrays
        return _new_snapshot(self.step_count, self.time, pos, vel, bat, modes, targets, odo, self._last_events, used,
                             *self._contact_points)

    @property
    def contacts(self):
        """Every contact episode so far: the :class:`pfarena.contacts.ContactBook`."""
        return self.world.contacts

    def metrics(self) -> dict:
        """Run metrics so far (see :mod:`pfarena.metrics`)."""
        return self._metrics.result()

    # -- the field a robot sees --------------------------------------------------------------

    def _terms(self):
        charger_pos = self._charger_pos if self.has_chargers else None
        return self.ctrl.attractors(self._task_pos, charger_pos, self.battery, self.to_charger | self.charging)

    def _refresh_places(self) -> None:
        """Cache each robot's task-target and charger positions (they change only on events)."""
        self._task_pos = self.place_pos[self.task_targets]
        if self.has_chargers:
            self._charger_pos = self.place_pos[self.charger_of]

    def attractor_terms(self, i: int):
        """Robot i's attractor terms now: positions ``(T, 2)``, strengths ``(T,)`` and well weights
        ``(T,)`` (T = 1 in switch mode or without chargers, 2 in sum mode)."""
        if not 0 <= i < self.n:
            raise IndexError(f"robot index {i} out of range 0..{self.n - 1}")
        pos, k, w = self._terms()
        return pos[i].copy(), k[i].copy(), w[i].copy()

    def _view(self, i: int, points):
        if not 0 <= i < self.n:
            raise IndexError(f"robot index {i} out of range 0..{self.n - 1}")
        pos, k, w = self._terms()
        others = np.delete(self._pos, i, axis=0)
        return self.ctrl.view(i, points, others, pos[i], k[i], w[i])

    def potential(self, i: int, points) -> np.ndarray:
        """U_i at ``points`` ``(K, 2)`` -> ``(K,)``: the field robot i sees now (its charger term
        scaled by its battery, the other robots included, itself excluded)."""
        return self._view(i, points)[0]

    def gradient(self, i: int, points) -> np.ndarray:
        """grad U_i at ``points`` ``(K, 2)`` -> ``(K, 2)``."""
        return self._view(i, points)[1]

    # -- the loop ----------------------------------------------------------------------------

    def _update_chargers(self, rows: np.ndarray | None = None) -> None:
        """Point robots at their nearest charger. ``rows`` (bool (N,)) limits it to some robots: in
        switch mode only a robot that latches needs one, and it keeps that charger until charged.
        With ``rows=None`` every robot not latched or charging is updated (sum mode, every step)."""
        if len(self.charger_idx) < 2:
            return  # zero or one charger: nothing to choose
        if rows is None:
            rows = ~(self.to_charger | self.charging)
        if not np.count_nonzero(rows):
            return
        pts = self._pos[rows]
        cp = self.place_pos[self.charger_idx]
        if len(cp) * len(pts) <= 4096:
            diff = pts[:, None, :] - cp[None, :, :]
            nearest = np.argmin(np.einsum("ncj,ncj->nc", diff, diff), axis=1)
        else:  # many robots and chargers: a KD-tree over the (static) chargers
            if self._charger_tree is None:
                from scipy.spatial import cKDTree

                self._charger_tree = cKDTree(cp)
            nearest = self._charger_tree.query(pts)[1]
        self.charger_of[rows] = self.charger_idx[nearest]
        self._charger_pos = self.place_pos[self.charger_of]

    def _divert(self, step_no: int, busy: np.ndarray, any_busy: int) -> np.ndarray:
        """Switch mode: latch robots that must charge now, point them at a charger, and let robots
        near a limited charger take a slot or queue. Returns the robots that joined a queue."""
        cand = ~self.to_charger
        if any_busy:
            cand &= ~busy
        ch = self.chargers
        wait = None
        if self.energy_rule or self.diversion.choice == "least_time":
            committed = self.to_charger | self.charging
            wait = ch.expected_wait(committed, self.charger_of - self.first_charger, self.battery, self.bat.capacity)
        if self.energy_rule:
            latch = self.diversion.need(cand, self._pos, self.battery, self.task_targets, wait)
        else:
            latch = cand & (self.battery < self.threshold)
        # a robot on its way to a charger that has just stalled chooses again (the crowd it is stuck
        # in counts against that charger)
        rethink = self._none
        if np.count_nonzero(self.stalled):
            rethink = self.to_charger & self.stalled & ~self._was_stalled & (ch.slot < 0) & ~self._queued
        self._was_stalled = self.stalled.copy()
        # ... and so does one that has come no closer to its charger for NO_PROGRESS_STEPS (a crowd it
        # cannot get through need not stall it: it wanders), leaving that charger out if it can reach
        # another
        avoid = None
        if self.by_path and ch.n_chargers > 1:
            heading = self.to_charger & ~self.charging & (ch.slot < 0) & ~self._queued
            if np.count_nonzero(heading):
                rows_h = np.flatnonzero(heading)
                d = np.hypot(*(self._pos[rows_h] - self._charger_pos[rows_h]).T)
                closer = d <= self._charger_best[rows_h] - 1.0
                self._charger_best[rows_h[closer]] = d[closer]
                self._charger_since[rows_h[closer]] = step_no
                late = rows_h[step_no - self._charger_since[rows_h] >= NO_PROGRESS_STEPS]
                if len(late):
                    rethink = rethink.copy()  # never self._none itself
                    rethink[late] = True
                    avoid = np.full(self.n, -1, dtype=np.intp)
                    avoid[late] = self.charger_of[late] - self.first_charger
        if (np.count_nonzero(latch) or np.count_nonzero(rethink)) and self.by_path:
            rows = np.flatnonzero(latch | rethink)
            committed = (self.to_charger | self.charging) & ~rethink
            crowd = np.bincount(self.charger_of[committed] - self.first_charger,
                                minlength=ch.n_chargers).astype(np.float64)
            self.charger_of[rows] = self.first_charger + self.diversion.choose(
                rows, self._pos, self.battery, wait if wait is not None else np.zeros(ch.n_chargers), crowd,
                None if avoid is None else avoid[rows])
            self._charger_pos = self.place_pos[self.charger_of]
            self._charger_best[rows] = np.inf  # a new way to a charger: progress counts from here
            self._charger_since[rows] = step_no
        if np.count_nonzero(latch):
            if not self.by_path:
                self._update_chargers(latch)
            self.to_charger |= latch
        joined = self._none
        if self.limited:
            joined = ch.admit(step_no, self.to_charger & ~self.charging, self.charger_of - self.first_charger,
                              self._pos)
            self._charger_pos = self.place_pos[self.charger_of]
            q = np.flatnonzero(self._queued)
            if len(q):
                self._charger_pos[q] = ch.waiting_positions(q)
        return joined

    def _switch_modes(self, busy: np.ndarray, any_busy: int):
        """The step's mode switches, made once per step (:meth:`team_state` may make them early, so a
        state read between steps is the one the step uses): switch mode diverts robots to chargers
        and lets them take a slot or queue (:meth:`_divert`); sum mode points every robot at its
        nearest charger. Returns ``(joined, called)``: robots that joined a queue, robots called in."""
        step_no = self.step_count + 1
        if self._switched_for == step_no:
            return self._switched
        joined = called = self._none
        if self.switch:
            held = self.chargers.slot >= 0 if self.limited else None
            joined = self._divert(step_no, busy, any_busy)
            called = (self.chargers.slot >= 0) & ~held if self.limited else self._none
        else:
            self._update_chargers()
        self._switched_for, self._switched = step_no, (joined, called)
        return joined, called

    def step(self, command=None) -> Snapshot:
        """Advance one control step and return the new snapshot.

        ``command``: velocities ``(N, 2)`` units/s for this step instead of the controller's (the
        controller is then not called). Either way the command is checked and bounded
        (:meth:`_command`); a NaN, an infinite value or a wrong shape raises
        :class:`~pfarena.controllers.base.CommandError` before anything moves.
        """
        step_no = self.step_count + 1
        busy = self.depleted | self.charging  # robots that do not move this step
        any_busy = np.count_nonzero(busy)
        if command is None and self.is_field:  # a big team's neighbour searches start on the background thread
            self.controller.prefetch(self._pos)
        joined, called = self._switch_modes(busy, any_busy)

        cmd = self._command(command, busy, any_busy)
        began, ended = self.world.step(cmd)
        contacts = len(began) or len(ended)
        self._note_contact_points(contacts)

        new_pos = self.world.positions
        slot = step_no % self.window
        # the odometer, the battery (distance always costs; time costs unless charging or flat, idle
        # drain while queued) and the distances the step is judged by
        near, arrived, still, battery, (any_flat, any_near, any_arrived, any_still, any_was) = \
            self._motion(new_pos, self._history[slot], busy)
        self._pos = new_pos
        self.step_count = step_no
        flat = self._none
        if any_flat:
            flat = (battery <= 0.0) & ~self.depleted
            np.maximum(battery, 0.0, out=battery)
            any_flat = np.count_nonzero(flat)
            self.depleted |= flat
            self.to_charger &= ~self.depleted
            if self.limited:
                self.chargers.release(flat)
        idle = busy if not any_flat else self.charging | self.depleted  # (the same robots unless one ran flat)

        # charging at the robot's charger: in switch mode when it diverted (or, under the threshold
        # rule, is below beta/alpha), in sum mode when below beta/alpha; with limited slots only
        # when it holds one
        start = done = self._none
        # else nothing starts or charges (any_busy first: a charging robot is busy, and it is a count already)
        if any_near or (near is not None and any_busy and np.count_nonzero(self.charging)):
            if any_near:
                if self.energy_rule:
                    start = near & self.to_charger & ~idle
                elif self.switch:
                    start = near & (self.to_charger | (battery < self.threshold)) & ~idle
                else:
                    start = near & (battery < self.threshold) & ~idle
                if self.limited and np.count_nonzero(start):
                    if not self.switch:  # sum mode has no queue: a robot at a full charger waits its turn there
                        self.chargers.grant(start, self.charger_of - self.first_charger)
                    start &= self.chargers.slot >= 0
                self._arrival_battery = battery.copy()  # what each robot arrived with (events, metrics)
            rate = self.chargers.rate[self.charger_of - self.first_charger] / self.bat.capacity
            instant = np.isinf(rate)
            s_inst = start & instant
            if np.count_nonzero(s_inst):
                battery[s_inst] = 100.0
            done = s_inst
            if not instant.all():
                self.charging |= start & ~instant
                ch = self.charging
                if np.count_nonzero(ch):
                    battery[ch] = np.minimum(battery[ch] + rate[ch] * self.dt, 100.0)
                    done = s_inst | (ch & (battery >= 100.0))
                    self.charging &= ~done
                idle = self.charging | self.depleted
            if np.count_nonzero(done):
                self.to_charger &= ~done
                if self.limited:
                    self.chargers.release(done)
        self.battery = battery

        # task arrivals (not while heading to or sitting at a charger)
        was_home = self.heading_home
        task = None
        if any_arrived:
            arrived &= ~(self.to_charger | idle)
            any_arrived = np.count_nonzero(arrived)
            if any_arrived:
                task = self.task_targets
                self.heading_home = was_home ^ arrived
                self._task_pos = self.place_pos[self.task_targets]

        # stalls: net motion over the last `window` steps. Arriving, starting or finishing a charge
        # restarts a robot's window (a robot that turned at its goal, or sat at the charger, has not
        # stalled), and a stalled robot must move twice stall_distance to count as moving again.
        none = self._none
        if any_arrived or start is not none or done is not none or called is not none:
            restart = arrived | start | done | called
            if np.count_nonzero(restart):
                self._window_start[restart] = step_no
        self._history[slot] = self._pos
        stalled = still
        if any_still:
            stalled &= (step_no - self._window_start) >= self.window
            stalled &= ~(idle | self._queued)
        changed = stalled ^ self.stalled if any_still or any_was else self._none
        self.stalled = stalled  # the field controller's escape starts from it (pfarena.controllers.field)

        events = ()
        if (contacts or any_flat or any_arrived or (changed is not none and np.count_nonzero(changed))
                or (start is not none and np.count_nonzero(start)) or (done is not none and np.count_nonzero(done))
                or (joined is not none and np.count_nonzero(joined))):
            events = self._events(step_no, arrived, was_home, task, start, done, flat, stalled & changed,
                                  changed & ~stalled, began, ended, joined)
        self._last_events = events
        snap = self.snapshot()
        self._metrics.update(snap)
        return snap

    def _motion(self, new_pos: np.ndarray, then: np.ndarray, busy: np.ndarray):
        """The step's motion to ``new_pos`` (from :attr:`_pos`): adds the distance moved to the
        odometer and the battery used to ``energy_used``, and returns ``(near, arrived, still,
        battery, counts)``: whether each robot is within the arrival radius of its charger (None
        without chargers) and of its task target, whether it moved less than the stall distance
        (twice that while stalled) since ``then`` (where it was ``window`` steps ago), its battery
        after the step's drain (:meth:`pfarena.energy.Batteries.drain`), ``(N,)`` each, and how
        many batteries are at or below 0, robots near, arrived, still and stalled before."""
        fast = kernels.kernel("step_motion")
        n, r2 = self.n, self.arrival_r2
        if fast is not None:  # the same arithmetic, one compiled call
            b = self.bat
            arrived, still, battery = np.empty(n, dtype=bool), np.empty(n, dtype=bool), np.empty(n)
            near = np.empty(n, dtype=bool) if self.has_chargers else None
            counts = np.empty(5, dtype=np.int64)
            fast(new_pos, self._pos, self.place_pos, self.charger_of if self.has_chargers else _NO_ROWS,
                 self._task_pos, then, b.per_unit, b.per_second, b.idle, self._queued, busy, float(self.dt),
                 self.battery, self.odometer, self.energy_used, float(r2), self.stalled, float(self.stall_d2),
                 float(self.unstall_d2), arrived if near is None else near, arrived, still, battery, counts)
            return near, arrived, still, battery, counts.tolist()
        delta = new_pos - self._pos
        moved = np.hypot(delta[:, 0], delta[:, 1])
        self.odometer += moved
        near = None
        if self.has_chargers:
            dc = new_pos - self.place_pos[self.charger_of]
            near = (dc * dc).sum(1) <= r2
        dt_ = new_pos - self._task_pos
        net = new_pos - then
        arrived = (dt_ * dt_).sum(1) <= r2
        still = (net * net).sum(1) < np.where(self.stalled, self.unstall_d2, self.stall_d2)
        drain = self.bat.drain(moved, self.dt, busy, self._queued)
        battery = self.battery - drain
        self.energy_used += np.minimum(drain, self.battery)
        counts = [np.count_nonzero(battery <= 0.0), 0 if near is None else np.count_nonzero(near),
                  np.count_nonzero(arrived), np.count_nonzero(still), np.count_nonzero(self.stalled)]
        return near, arrived, still, battery, counts

    def _note_contact_points(self, changed: bool) -> None:
        """The contact points of the step for its snapshot (nothing to do while nothing touches)."""
        if changed or self.world.contacts.touching:
            pts, new = self.world.contacts.step_points()
            pts.flags.writeable = new.flags.writeable = False
            self._contact_points = (pts, new)
        elif len(self._contact_points[0]):
            self._contact_points = (_NO_POINTS, _NO_NEW)

    def _events(self, step_no, arrived, was_home, task, start, done, flat, new_stall, end_stall, began, ended,
                joined):
        """Build the step's events; loops run over the robots an event happened to, not over all robots."""
        events: list[Event] = []
        ids, pids = self.robot_ids, self.place_ids
        for i in np.flatnonzero(arrived):
            events.append(Event(step_no, "home" if was_home[i] else "goal", ids[i], pids[task[i]]))
        for i in np.flatnonzero(joined):
            events.append(Event(step_no, "queue", ids[i], pids[self.charger_of[i]], value=float(self.battery[i])))
        for i in np.flatnonzero(start):
            events.append(Event(step_no, "charge", ids[i], pids[self.charger_of[i]],
                                value=float(self._arrival_battery[i])))
        for i in np.flatnonzero(done):
            events.append(Event(step_no, "charged", ids[i], pids[self.charger_of[i]], value=float(self.battery[i])))
        for i in np.flatnonzero(flat):
            events.append(Event(step_no, "depleted", ids[i]))
        targets = self.targets
        for i in np.flatnonzero(new_stall):
            events.append(Event(step_no, "stall", ids[i], pids[targets[i]]))
        for i in np.flatnonzero(end_stall):
            events.append(Event(step_no, "unstall", ids[i]))
        book = self.world.contacts
        for kind, rows, value in (("contact", began, "impact_speed"), ("separate", ended, "impulse")):
            if len(rows):
                robots = book.column_at("a", rows)
                others = book.other_ids(rows, ids, self._obstacle_ids)
                kinds = book.kinds_at(rows)
                for a, other, k, v in zip(robots.tolist(), others, kinds, book.column_at(value, rows).tolist()):
                    events.append(Event(step_no, kind, ids[a], other, k, v))
        return tuple(events)

    def run(self, steps: int | None = None) -> Iterator[Snapshot]:
        """Yield the snapshot after each of ``steps`` control steps (default ``level.run.steps``)."""
        steps = self.level.run.steps if steps is None else int(steps)
        for _ in range(steps):
            yield self.step()
