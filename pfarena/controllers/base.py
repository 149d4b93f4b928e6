"""The controller protocol: a batched function of the team's state that returns a command per robot.

A controller is any object with one method, ``command(state: TeamState) -> (N, 2)``: each robot's
commanded velocity in world units per second. :class:`pfarena.sim.Simulation` calls it once per
control step, then bounds and checks what comes back (:func:`check_command`) before the physics
sees it, whoever produced it: the paper's field (:class:`pfarena.controllers.field.FieldController`),
a user's class, a learned policy, or an environment's action.

An optional ``setup(level, rng)`` is called when a simulation starts with the controller: the
level and the run's one ``np.random.Generator`` (draw every random number from it, and a run stays
reproducible from its seed). The same object may be set up again for another run.

>>> import numpy as np
>>> check_command(np.array([[3.0, 4.0], [0.0, 0.1]]), 2, max_speed=1.0).round(3).tolist()
[[0.6, 0.8], [0.0, 0.1]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .. import kernels
from ..errors import InputError

#: A command whose speed exceeds ``max_speed`` by more than this fraction is scaled down to it.
#: (The slack keeps a command already clipped to ``max_speed``, up to rounding, exactly as it is.)
SPEED_SLACK = 1e-9


class CommandError(InputError):
    """A controller's (or an external) command that cannot go to the physics: wrong shape or
    type, or not finite. Nothing was stepped."""


class ControllerError(RuntimeError):
    """A controller raised an exception of its own; the original is chained as ``__cause__``."""


@dataclass(frozen=True, eq=False)
class TeamState:
    """What a controller sees at a control step: arrays ``(N, ...)`` in level order, read-only.

    Units: world units, seconds, battery percent. ``targets`` index ``Simulation.place_ids``;
    ``modes`` are :data:`pfarena.modes.MODES` codes.
    """

    step: int  # control steps done so far
    time: float  # s
    dt: float  # s per control step
    max_speed: float  # units/s: commands are bounded to this speed
    positions: np.ndarray  # (N, 2)
    velocities: np.ndarray  # (N, 2) units/s
    batteries: np.ndarray  # (N,) percent
    modes: np.ndarray  # (N,) int8
    targets: np.ndarray  # (N,) place index of each robot's current attractor (goal, home or charger)
    target_positions: np.ndarray  # (N, 2) position of that place
    task_positions: np.ndarray  # (N, 2) each robot's goal or home, whichever its shuttle heads for
    charger_positions: np.ndarray | None  # (N, 2) each robot's charger (nearest, or latched); None: no chargers
    to_charger: np.ndarray  # (N,) bool: heading for its charger, or charging
    busy: np.ndarray  # (N,) bool: charging or depleted; such a robot's command is replaced by 0
    stalled: np.ndarray  # (N,) bool: the stall detector's verdict after the last step
    radii: np.ndarray  # (N,) robot radii
    obstacles: np.ndarray  # (M, 2) centres of the circle obstacles
    obstacle_radii: np.ndarray  # (M,)
    world: tuple[float, float]  # (width, height)
    _static: dict = field(default_factory=dict, repr=False)  # shared across steps (the obstacles' KD-tree)
    _cache: dict = field(default_factory=dict, repr=False)  # this state's neighbour queries
    #: The polygon and segment obstacles (:class:`pfarena.level.Obstacle`); in
    #: :meth:`nearest_obstacles` they are obstacles ``M, M + 1, ...``.
    shaped_obstacles: tuple = ()

    @property
    def n(self) -> int:
        return len(self.positions)

    def nearest_robots(self, k: int):
        """Each robot's ``k`` nearest other robots: ``(index (N, k), offset (N, k, 2), distance
        (N, k))``, offsets from the robot to the neighbour's centre; ``-1`` / ``inf`` where the
        team has fewer than ``k + 1`` robots (:func:`pfarena.sense.nearest`)."""
        key = ("robots", k)
        if key not in self._cache:
            from ..sense import nearest

            self._cache[key] = nearest(self.positions, k, exclude_self=True)
        return self._cache[key]

    @property
    def obstacle_set(self):
        """The obstacles of every shape, prepared for :func:`pfarena.sense.nearest_obstacles`
        (built once per run): the circles ``0 .. M-1``, then :attr:`shaped_obstacles`."""
        obs = self._static.get("obstacle_set")
        if obs is None:  # the obstacles do not move
            from ..sense import Obstacles

            obs = self._static["obstacle_set"] = Obstacles(self.obstacles, self.obstacle_radii, self.shaped_obstacles)
        return obs

    @property
    def obstacle_disc_radii(self) -> np.ndarray:
        """Per obstacle of :meth:`nearest_obstacles`: the radius of the disc it is reported as (a
        circle's radius, half a wall's thickness, 0 for a polygon)."""
        return self.obstacle_set.disc_radii

    def nearest_obstacles(self, k: int):
        """Each robot's ``k`` nearest obstacles by clearance (centre to the obstacle's surface, any
        shape): ``(index (N, k), offset (N, k, 2), clearance (N, k))``, nearest first. Index
        ``j < M`` is circle ``j`` of :attr:`obstacles`, ``M + i`` is ``shaped_obstacles[i]``.
        The offset goes from the robot's centre to a circle's centre, to the nearest point of a
        wall's centreline, or to the nearest point of a polygon's boundary, so that ``clearance =
        |offset| - obstacle_disc_radii[index]`` (:func:`pfarena.sense.nearest_obstacles`); ``-1``
        / 0 / ``inf`` where the level has fewer than ``k`` obstacles."""
        key = ("obstacles", k)
        if key not in self._cache:
            from ..sense import nearest_obstacles

            self._cache[key] = nearest_obstacles(self.positions, k, self.obstacle_set)
        return self._cache[key]


@runtime_checkable
class Controller(Protocol):
    """Anything with ``command(state) -> (N, 2)`` velocities in units/s (see the module docstring)."""

    def command(self, state: TeamState) -> np.ndarray: ...


def _peak_sq(cmd: np.ndarray) -> float | None:
    """The largest squared speed ``x*x + y*y`` of ``cmd`` ``(N, 2)`` (NaN if it holds one), None
    for no rows."""
    if not len(cmd):
        return None
    fast = kernels.kernel("max_sq")
    if fast is not None:
        return fast(cmd, _NO_ROWS)
    return float(np.einsum("ij,ij->i", cmd, cmd).max())


_NO_ROWS = np.zeros((0, 2))


def check_command(command, n: int, max_speed: float, robot_ids=None, who: str = "command",
                  quantity: str = "velocity", unit: str = "units/s") -> np.ndarray:
    """``command`` as a fresh ``(N, 2)`` float64 array of velocities bounded to ``max_speed``
    (a faster row is scaled down to it, its direction kept), or :class:`CommandError`: not an
    array of real numbers, the wrong shape, or a NaN or infinite entry (naming the first robot).
    ``quantity`` and ``unit`` name what the rows are in the messages (e.g. ``"force"``, ``"N"``,
    with ``max_speed`` the force bound)."""
    try:
        a = np.asarray(command)
    except (ValueError, TypeError) as e:  # a ragged list, ...
        raise CommandError(f"{who}: not an array of numbers ({' '.join(str(e).split())})") from None
    if a.dtype == bool or a.dtype.kind not in "fiu":
        raise CommandError(f"{who}: expected real numbers (float), got dtype {a.dtype}")
    if a.shape != (n, 2):
        raise CommandError(f"{who}: expected shape ({n}, 2) (a {quantity} per robot, {unit}), got {a.shape}")
    cmd = np.array(a, dtype=np.float64)  # a fresh copy: the caller's array is never changed
    lim = max_speed * (1.0 + SPEED_SLACK)
    peak = _peak_sq(cmd)
    if peak is not None and peak <= lim * lim < math.inf:  # finite and within a finite bound: the usual case
        return cmd
    s2 = np.einsum("ij,ij->i", cmd, cmd)
    finite = np.isfinite(cmd)
    if not finite.all():
        i = int(np.flatnonzero(~finite.all(axis=1))[0])
        name = f"robot {robot_ids[i]!r}" if robot_ids is not None else f"row {i}"
        bad = cmd[i, 0] if not finite[i, 0] else cmd[i, 1]
        count = int(np.count_nonzero(~finite.all(axis=1)))
        more = f" (and {count - 1} more robot{'s' if count > 2 else ''})" if count > 1 else ""
        raise CommandError(f"{who}: {name} has a non-finite {quantity} ({bad}){more}; commands must be finite")
    fast = s2 > lim * lim
    if np.count_nonzero(fast):
        cmd[fast] *= (max_speed / np.sqrt(s2[fast]))[:, None]
    return cmd
