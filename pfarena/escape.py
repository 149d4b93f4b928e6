"""Escape from traps: what a robot does once the stall detector fires (``controller.escape``).

A potential field has local minima (a robot in front of an obstacle, the goal behind it) and
limit cycles (two robots nudging each other to and fro); gradient descent alone stays in them. When
the simulation's stall detector fires for a robot, its escape runs for ``escape_steps`` control
steps, and again if the robot is still stalled when it ends:

* ``vortex``: the robot circles the strongest repulsor it feels: the step gains a component of
  ``max_step`` along the repulsion turned by 90 degrees, on alternating sides at each new escape
  (first counter-clockwise), so a robot that cannot get round one way tries the other;
* ``random``: the robot heads in a seeded random direction at ``max_step``;
* ``virtual``: a repulsor (a Gaussian of the obstacles' amplitude and sigma, seen by this robot
  only) is left close to the trap, offset in a seeded random direction, for ``10 x escape_steps``
  steps, filling the local minimum; up to :data:`VIRTUAL_SLOTS` per robot;
* ``path``: the robot follows the shortest path on the level's free-space grid toward its active
  target (:class:`pfarena.navgrid.NavGrid`), which has no local minimum to be caught in; every
  second escape of the same robot backs off in a seeded random direction instead, which breaks
  the deadlock of two robots whose paths run into each other. And before any stall, a robot whose
  straight line to its target crosses an obstacle is pulled along the shortest path's heading
  instead of straight at the target (:meth:`Escape.guide`), so it does not drive into the pocket
  in front of the obstacle in the first place;
* ``none``: nothing (the paper).

The safety brake (:meth:`pfarena.controller.Controller.safe_velocity`) still applies to an escaping
robot. State is arrays over robots; there is no Python loop over robots.
"""

from __future__ import annotations

import numpy as np

from .level import Level

STRATEGIES = ("path", "vortex", "random", "virtual", "none")
#: Virtual repulsors kept per robot (the oldest is replaced first).
VIRTUAL_SLOTS = 4
#: A virtual repulsor lives this many times escape_steps.
VIRTUAL_LIFE = 10


class Escape:
    """Escape state for the robots of one run; ``rng`` is the run's generator."""

    def __init__(self, level: Level, rng: np.random.Generator):
        c, fp = level.controller, level.field
        self.kind = c.escape
        self.steps = c.escape_steps
        self.max_step = c.max_step
        self.rng = rng
        self.amp = fp.obstacle_amplitude
        self.denom = 2.0 * fp.obstacle_sigma**2
        self.offset = 0.3 * fp.obstacle_sigma
        self._level = level
        self._grid = None
        self.reset()

    def reset(self) -> None:
        """Forget every escape and virtual repulsor (a new run on the same level; the grid is kept)."""
        n = len(self._level.robots)
        self.left = np.zeros(n, dtype=np.int64)  # steps of escape left
        self.count = np.zeros(n, dtype=np.int64)  # escapes started, per robot
        self.heading = np.zeros((n, 2))
        self.vpos = np.zeros((n, VIRTUAL_SLOTS, 2))
        self.vlife = np.zeros((n, VIRTUAL_SLOTS), dtype=np.int64)
        self.started = 0

    @property
    def active(self) -> np.ndarray:
        """Robots escaping now, ``(N,)`` bool."""
        return self.left > 0

    def escaping(self) -> np.ndarray | None:
        """:attr:`active`, or None when no robot is escaping (the usual step)."""
        return self.left > 0 if np.count_nonzero(self.left) else None

    def start(self, rows: np.ndarray, positions: np.ndarray) -> None:
        """Begin an escape for the robots in ``rows`` (bool ``(N,)``: stalled, not escaping)."""
        if self.kind == "none" or not np.count_nonzero(rows):
            return
        k = int(np.count_nonzero(rows))
        self.started += k
        self.left[rows] = self.steps
        self.count[rows] += 1
        if self.kind in ("random", "virtual", "path"):
            a = self.rng.uniform(0.0, 2.0 * np.pi, k)
            self.heading[rows] = np.column_stack([np.cos(a), np.sin(a)])
        if self.kind == "virtual":
            idx = np.flatnonzero(rows)
            slot = (self.count[idx] - 1) % VIRTUAL_SLOTS
            self.vpos[idx, slot] = positions[idx] - self.offset * self.heading[idx]
            self.vlife[idx, slot] = VIRTUAL_LIFE * self.steps

    def gradient(self, positions: np.ndarray) -> np.ndarray | None:
        """Gradient ``(N, 2)`` of each robot's own virtual repulsors, or None when there are none."""
        if self.kind != "virtual" or not np.count_nonzero(self.vlife):
            return None
        diff = positions[:, None, :] - self.vpos  # (N, S, 2)
        d2 = np.einsum("nsj,nsj->ns", diff, diff)
        w = (-2.0 * self.amp / self.denom) * np.exp(-d2 / self.denom) * (self.vlife > 0)
        return np.einsum("ns,nsj->nj", w, diff)

    @property
    def grid(self):
        """The level's free-space grid (built on first use)."""
        if self._grid is None:
            from .navgrid import NavGrid

            self._grid = NavGrid(self._level)
        return self._grid

    def guide(self, positions: np.ndarray, targets: np.ndarray, moving: np.ndarray | None = None) -> np.ndarray | None:
        """``path`` only: attractor positions ``(N, 2)`` for the robots whose straight line to their
        active target crosses an obstacle (or a wall's margin) on the free-space grid: the point as
        far away as the target, along the shortest path's heading (:meth:`NavGrid.downhill`). The
        pull keeps its strength and only turns, so the field no longer leads such a robot into the
        pocket in front of an obstacle: a potential field's local minima lie where the straight
        line is blocked. ``moving`` (bool ``(N,)``) limits it to some robots. None when no robot
        needs it (or for the other strategies)."""
        if self.kind != "path" or not len(positions):
            return None
        g = self.grid
        out = np.array(targets, dtype=np.float64, copy=True)
        done = g.guide_all(positions, out, moving)
        if done is not None:  # compiled: the test and the points in one call
            return out if done else None
        if moving is not None and np.count_nonzero(moving) < len(moving):
            rows = np.flatnonzero(moving)
            if not len(rows):
                return None
            rows = rows[g.line_blocked(positions[rows], targets[rows])]
        else:  # every robot (the usual case): no subsets to take
            rows = np.flatnonzero(g.line_blocked(positions, targets))
        if not len(rows):
            return None
        if not g.guide_points(positions, targets, rows, out):
            return None
        return out

    def steer(self, step: np.ndarray, repulsion: np.ndarray, positions: np.ndarray | None = None,
              targets: np.ndarray | None = None, priority: np.ndarray | None = None) -> np.ndarray:
        """The step ``(N, 2)`` (world units) with the escaping robots' steps replaced or bent.
        ``positions`` and active ``targets`` ``(N, 2)`` are needed by ``path``; under ``path``, robots
        with ``priority`` (bool ``(N,)``: on their way to a charger, battery low) never back off, so in a
        deadlock the others make way for them."""
        act = self.active
        if self.kind in ("none", "virtual") or not np.count_nonzero(act):
            return step
        step = step.copy()
        if self.kind == "path":
            heading = self.grid.downhill(positions[act], targets[act])
            # Every other escape of a robot backs off at random instead: two robots whose shortest
            # paths run into each other (a head-on pair in a corridor) would otherwise push forever.
            back = self.count[act] % 2 == 0
            if priority is not None:
                back &= ~priority[act]
            back |= ~np.any(heading != 0.0, axis=1)
            heading[back] = self.heading[act][back]
            step[act] = self.max_step * heading
            return step
        if self.kind == "random":
            step[act] = self.max_step * self.heading[act]
            return step
        # vortex: along the repulsion turned by +-90 degrees, on top of the field's own step
        rep = -repulsion[act]
        norm = np.hypot(rep[:, 0], rep[:, 1])
        sign = np.where(self.count[act] % 2 == 1, 1.0, -1.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            tangent = np.column_stack([-rep[:, 1], rep[:, 0]]) * (sign / norm)[:, None]
        lone = ~(norm > 1e-9)  # nothing repels: head off at random instead
        if np.count_nonzero(lone):
            a = self.rng.uniform(0.0, 2.0 * np.pi, int(np.count_nonzero(lone)))
            tangent[lone] = np.column_stack([np.cos(a), np.sin(a)])
        s = step[act] + self.max_step * tangent
        n2 = np.hypot(s[:, 0], s[:, 1])
        step[act] = s * np.minimum(1.0, self.max_step / np.maximum(n2, 1e-300))[:, None]
        return step

    def tick(self) -> None:
        """One control step has passed."""
        if self.kind == "none":
            return
        if np.count_nonzero(self.left):
            np.maximum(self.left - 1, 0, out=self.left)
        if self.kind == "virtual":
            np.maximum(self.vlife - 1, 0, out=self.vlife)
