"""Energy: battery models, charger slots and queues, and when and where a robot goes to charge.

Three parts, each holding its state as arrays over robots (no Python loop over robots inside a step;
loops run over chargers, or over the few robots an event happened to):

* :class:`Batteries`: each robot's drains, like ARGoS's ``time``, ``motion`` and ``time_motion``
  models: percent per unit travelled, per second (moving or not) and per second while waiting in a
  queue, each divided by the robot's ``battery_capacity`` (a bigger battery loses fewer percent);
* :class:`Chargers`: slots (``chargers[].capacity``), rates (``chargers[].rate``) and first-come,
  first-served queues. A robot that comes within :attr:`Chargers.approach` of a full charger (or one
  with a queue) is given a waiting point outside the dock and waits there; when a slot frees, the
  robot that has waited longest is called in. Waiting points are at least :attr:`Chargers.spacing`
  apart (so queued robots keep well clear of each other), on free cells of the level's free-space
  grid, ordered by path length to the charger; a new arrival takes the innermost free one;
* :class:`Diversion`: ``controller.divert``. ``threshold`` is the paper's rule (battery below
  beta/alpha); ``energy`` diverts a robot when the energy to go on to its task target and from
  there to a charger -- path length on the free-space grid times ``path_factor`` times the drain
  per unit, the travel time times the drain per second, the expected wait at the charger times the
  idle drain, plus ``divert_reserve`` -- would exceed its battery. Because the path from here to a
  charger is never longer than the path through the target, a robot that diverts the first step the
  test fails still holds the energy to get there. A leg that even a full battery cannot afford is
  driven anyway, and the robot turns back the step its battery would no longer reach a charger from
  where it is (charging first would not make the leg affordable). The paper's ``beta/alpha`` stays a
  floor: under ``energy`` a robot below it diverts too, so the energy rule never diverts later than
  the threshold rule. ``controller.charger_choice`` picks the charger:
  ``nearest`` by path, or ``least_time`` (travel plus expected wait) among those it can reach.

:func:`unreachable` lists (robot, charger) pairs with no path between them on the free-space grid.
"""

from __future__ import annotations

import math

import numpy as np

from .level import Level

#: Fraction of the top speed (max_step / dt) a robot is assumed to average when predicting travel time.
SPEED_SHARE = 0.5
#: ``least_time``: seconds added to a charger's expected time for every robot already heading to,
#: waiting at or charging at it (a crowd round a dock slows everyone down, even at a charger with
#: no slot limit, where the expected wait is zero).
CROWD_SECONDS = 1.0


def _per_robot(level: Level, key: str) -> np.ndarray:
    base = getattr(level.battery, key)
    return np.array([base if getattr(r, key) is None else getattr(r, key) for r in level.robots], dtype=np.float64)


class Batteries:
    """Per-robot drain rates, ``(N,)`` float64 each, in percent of the robot's own battery."""

    def __init__(self, level: Level):
        self.capacity = np.array([r.battery_capacity for r in level.robots], dtype=np.float64)
        self.per_unit = _per_robot(level, "drain_per_unit") / self.capacity  # percent / world unit
        self.per_second = _per_robot(level, "drain_per_second") / self.capacity  # percent / s
        self.idle = _per_robot(level, "drain_idle") / self.capacity  # percent / s, while queued

    def drain(self, moved: np.ndarray, dt: float, busy: np.ndarray, queued: np.ndarray) -> np.ndarray:
        """Percent used this step ``(N,)``: distance always costs; time costs ``per_second``, or
        ``idle`` while queued, and nothing while ``busy`` (charging or flat). The compiled step
        (:func:`pfarena.kernels._step_motion`) applies the same rule; ``tests/test_kernels.py``
        checks the two agree."""
        rate = self.per_second
        if np.count_nonzero(queued) or np.count_nonzero(busy):
            rate = np.where(queued, self.idle, self.per_second)
            rate[busy] = 0.0
        return self.per_unit * moved + rate * dt


def path_lengths(grid, dist: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Shortest-path length ``(K,)`` from ``points`` ``(K, 2)`` to the target of the distance field
    ``dist`` (``grid.distance_to(target)``): the best of the free cells within two cells of each
    point, plus the straight line to that cell's centre (a robot next to an obstacle may sit in a
    blocked cell). ``inf`` where no nearby cell leads to the target."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not len(p):
        return np.zeros(0)
    j, i = grid.cell_of(p)
    offs = np.arange(-2, 3)
    dj, di = (a.ravel() for a in np.meshgrid(offs, offs, indexing="ij"))
    jj = np.clip(j[:, None] + dj[None, :], 0, grid.ny - 1)
    ii = np.clip(i[:, None] + di[None, :], 0, grid.nx - 1)
    cx, cy = (ii + 0.5) * grid.h, (jj + 0.5) * grid.h
    step = np.hypot(cx - p[:, 0:1], cy - p[:, 1:2])
    return (dist[jj, ii] + step).min(axis=1)


def unreachable(level: Level, grid=None) -> list[tuple[str, str]]:
    """(robot id, charger id) for every robot that has no path to a charger on the free-space grid."""
    if not level.chargers:
        return []
    if grid is None:
        from .navgrid import NavGrid

        grid = NavGrid(level)
    pts = np.array([[r.x, r.y] for r in level.robots], dtype=np.float64)
    out = []
    for c in level.chargers:
        d = path_lengths(grid, grid.distance_to((c.x, c.y)), pts)
        out += [(level.robots[k].id, c.id) for k in np.flatnonzero(~np.isfinite(d))]
    return out


class Chargers:
    """Slots, rates and first-come, first-served queues of a level's chargers.

    Robot state, ``(N,)`` each: ``slot`` (local charger index whose slot the robot holds -- it is
    charging there or has been called in -- or -1), ``queued`` (waiting at ``point`` of charger
    ``queue_of``) and ``since`` (the step it joined the queue).
    """

    def __init__(self, level: Level, grid_fn, robot_radius: np.ndarray, dt: float):
        ch = level.chargers
        self.n_chargers = c = len(ch)
        n = len(level.robots)
        self.pos = np.array([[p.x, p.y] for p in ch], dtype=np.float64).reshape(-1, 2)
        self.capacity = np.array([math.inf if p.capacity is None else p.capacity for p in ch], dtype=np.float64)
        b = level.battery
        default_rate = math.inf if b.charging == "instant" else b.charge_rate
        self.rate = np.array([default_rate if p.rate is None else p.rate for p in ch], dtype=np.float64)
        self.limited = bool(np.isfinite(self.capacity).any())
        self.dt = dt
        rmax = float(robot_radius.max())
        self.spacing = max(1.2, 6.0 * rmax)
        self.inner = level.controller.arrival_radius + 4.0 * rmax + 1.0
        self.approach = self.inner + self.spacing
        self.slot = np.full(n, -1, dtype=np.intp)
        self.queued = np.zeros(n, dtype=bool)
        self.queue_of = np.full(n, -1, dtype=np.intp)
        self.point = np.full(n, -1, dtype=np.intp)
        self.since = np.zeros(n, dtype=np.int64)
        self.holders = np.zeros(c, dtype=np.int64)  # robots holding a slot, per charger
        self.points: list[np.ndarray] = [np.zeros((0, 2))] * c
        self.taken: list[np.ndarray] = [np.zeros(0, dtype=bool)] * c
        if self.limited:
            self._make_points(level, grid_fn(), rmax, n)

    # -- waiting points ------------------------------------------------------------------------

    def _make_points(self, level: Level, grid, rmax: float, n: int) -> None:
        """Rings of candidate points around each limited charger, kept where a robot fits: on a
        free grid cell, clear of obstacles, walls, other places and other chargers' points."""
        s = self.spacing
        obs = np.array([[o.x, o.y, o.radius] for o in level.obstacles], dtype=np.float64).reshape(-1, 3)
        places = np.array([[p.x, p.y] for p in (*level.homes, *level.goals, *level.chargers)]).reshape(-1, 2)
        used = np.zeros((0, 2))
        for k in np.flatnonzero(np.isfinite(self.capacity)):
            centre = self.pos[k]
            dist = grid.distance_to(centre)
            need = n
            found = []
            count = 0
            ring = 0
            max_r = max(level.width, level.height)
            while count < need and self.inner + ring * s < max_r:
                r = self.inner + ring * s
                m = max(6, int(2 * math.pi * r / s))
                a = np.arange(m) * (2 * math.pi / m) + (ring % 2) * (math.pi / m)
                pts = centre + r * np.column_stack([np.cos(a), np.sin(a)])
                ok = (pts[:, 0] > rmax + 0.3) & (pts[:, 0] < level.width - rmax - 0.3)
                ok &= (pts[:, 1] > rmax + 0.3) & (pts[:, 1] < level.height - rmax - 0.3)
                if len(obs):
                    d = np.hypot(pts[:, None, 0] - obs[None, :, 0], pts[:, None, 1] - obs[None, :, 1]) - obs[None, :, 2]
                    ok &= d.min(axis=1) > rmax + 0.4
                other = np.delete(places, len(level.homes) + len(level.goals) + k, axis=0)
                if len(other):
                    ok &= np.hypot(pts[:, None, 0] - other[None, :, 0], pts[:, None, 1] - other[None, :, 1]).min(1) > 1.5
                if len(used):
                    ok &= np.hypot(pts[:, None, 0] - used[None, :, 0], pts[:, None, 1] - used[None, :, 1]).min(1) >= s
                pts = pts[ok]
                if len(pts):
                    pl = path_lengths(grid, dist, pts)
                    good = np.isfinite(pl) & (pl <= 1.5 * r + 2.0)  # not behind a wall or an obstacle
                    found.append(np.column_stack([pts[good], pl[good]]))
                    count += int(good.sum())
                ring += 1
            allp = np.concatenate(found) if found else np.zeros((0, 3))
            allp = allp[np.argsort(allp[:, 2], kind="stable")][:need]
            self.points[k] = allp[:, :2].copy()
            self.taken[k] = np.zeros(len(allp), dtype=bool)
            used = np.concatenate([used, self.points[k]])

    # -- queue state -----------------------------------------------------------------------------

    def queue_lengths(self) -> np.ndarray:
        """Robots waiting at each charger ``(C,)``."""
        return np.bincount(self.queue_of[self.queued], minlength=self.n_chargers)

    def release(self, rows: np.ndarray) -> None:
        """Robots in ``rows`` (bool (N,)) give up their slot or waiting point (charged, or flat)."""
        held = rows & (self.slot >= 0)
        if np.count_nonzero(held):
            np.subtract.at(self.holders, self.slot[held], 1)
            self.slot[held] = -1
        q = rows & self.queued
        for i in np.flatnonzero(q):
            self.taken[self.queue_of[i]][self.point[i]] = False
        self.queued[q] = False
        self.queue_of[q] = -1
        self.point[q] = -1

    def admit(self, step: int, seeking: np.ndarray, charger: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Robots ``seeking`` (bool (N,)) a charger (local index ``charger`` (N,)) that are within
        :attr:`approach` of it take a free slot if there is one and nobody waits, and otherwise
        join its queue. Then, at each charger with free slots, the longest-waiting robots are called
        in. Returns the robots that joined a queue (bool (N,))."""
        joined = np.zeros(len(seeking), dtype=bool)
        rows = seeking & (self.slot < 0) & ~self.queued
        if np.count_nonzero(rows):
            d = positions[rows] - self.pos[charger[rows]]
            near = np.flatnonzero(rows)[(d * d).sum(1) <= self.approach**2]
            for i in near:  # robots that reached a charger's approach this step: a handful
                k = charger[i]
                if self.holders[k] < self.capacity[k] and not np.any(self.queued & (self.queue_of == k)):
                    self.slot[i] = k
                    self.holders[k] += 1
                    continue
                free = np.flatnonzero(~self.taken[k])
                if not len(free):  # more robots than waiting points: wait where it is
                    continue
                self.taken[k][free[0]] = True
                self.queued[i], self.queue_of[i], self.point[i], self.since[i] = True, k, free[0], step
                joined[i] = True
        self.call_in()
        return joined

    def grant(self, rows: np.ndarray, charger: np.ndarray) -> None:
        """Give free slots to robots in ``rows`` (bool (N,)) that hold none, in robot order (sum
        mode: no queue, a robot at a full charger tries again next step)."""
        want = np.flatnonzero(rows & (self.slot < 0))
        for k in np.unique(charger[want]):
            free = self.capacity[k] - self.holders[k]
            if free <= 0:
                continue
            got = want[charger[want] == k][: int(min(free, len(want)))]
            self.slot[got] = k
            self.holders[k] += len(got)

    def call_in(self) -> np.ndarray:
        """At chargers with free slots, call in queued robots, longest wait first (ties by robot
        order). Returns the robots called (bool (N,))."""
        called = np.zeros(len(self.slot), dtype=bool)
        if not np.count_nonzero(self.queued):
            return called
        for k in range(self.n_chargers):
            free = self.capacity[k] - self.holders[k]
            if free <= 0:
                continue
            waiting = np.flatnonzero(self.queued & (self.queue_of == k))
            if not len(waiting):
                continue
            order = waiting[np.lexsort((waiting, self.since[waiting]))][: int(min(free, len(waiting)))]
            for i in order:
                self.taken[k][self.point[i]] = False
            self.queued[order], self.queue_of[order], self.point[order] = False, -1, -1
            self.slot[order] = k
            self.holders[k] += len(order)
            called[order] = True
        return called

    def waiting_positions(self, rows: np.ndarray) -> np.ndarray:
        """Waiting point ``(R, 2)`` of each queued robot in ``rows`` (int indices)."""
        out = np.zeros((len(rows), 2))
        for k in range(self.n_chargers):
            m = self.queue_of[rows] == k
            if np.count_nonzero(m):
                out[m] = self.points[k][self.point[rows[m]]]
        return out

    def expected_wait(self, committed: np.ndarray, charger: np.ndarray, battery: np.ndarray,
                      capacity: np.ndarray) -> np.ndarray:
        """Expected wait ``(C,)`` in seconds for a robot arriving now at each charger: zero while
        fewer robots than slots are committed to it (charging, queued or on their way), else their
        remaining charging time (100 - battery over the rate) shared among the slots."""
        c = self.n_chargers
        rows = np.flatnonzero(committed)
        count = np.bincount(charger[rows], minlength=c)
        rate = self.rate[charger[rows]] / capacity[rows]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(np.isfinite(rate), (100.0 - battery[rows]) / rate, 0.0)
        work = np.bincount(charger[rows], weights=t, minlength=c)
        cap = self.capacity
        wait = np.where(count >= cap, work / np.where(np.isfinite(cap), cap, 1.0), 0.0)
        wait[~np.isfinite(cap)] = 0.0
        return wait


class Diversion:
    """``controller.divert`` and ``controller.charger_choice`` for a level with chargers."""

    def __init__(self, level: Level, grid_fn, batteries: Batteries, chargers: Chargers, place_pos: np.ndarray):
        c = level.controller
        self.rule = c.divert
        self.choice = c.charger_choice
        self.reserve = c.divert_reserve
        self.factor = c.path_factor
        self.speed = SPEED_SHARE * c.max_step / level.run.dt
        self.threshold = level.switch_threshold
        self.bat = batteries
        self.ch = chargers
        self._grid_fn = grid_fn
        self._grid = None
        self.place_pos = place_pos
        self._task_to_charger = None

    @property
    def grid(self):
        if self._grid is None:
            self._grid = self._grid_fn()
        return self._grid

    def to_chargers(self, points: np.ndarray) -> np.ndarray:
        """Predicted travel ``(K, C)`` (path_factor x path length) from ``points`` to each charger."""
        return self.factor * self.grid.path_lengths_to_each(points, self.ch.pos).reshape(-1, self.ch.n_chargers)

    def place_to_chargers(self) -> np.ndarray:
        """Predicted travel ``(P, C)`` from each place (homes, goals, chargers) to each charger."""
        if self._task_to_charger is None:
            self._task_to_charger = self.to_chargers(self.place_pos)
        return self._task_to_charger

    def cost(self, rows: np.ndarray, dist: np.ndarray, wait: np.ndarray) -> np.ndarray:
        """Battery ``(R, C)`` the robots ``rows`` would use to travel ``dist`` ``(R, C)`` and wait
        ``wait`` ``(C,)`` seconds, plus the reserve."""
        b = self.bat
        return (dist * b.per_unit[rows, None] + dist / self.speed * b.per_second[rows, None]
                + wait[None, :] * b.idle[rows, None] + self.reserve)

    def need(self, candidates: np.ndarray, positions: np.ndarray, battery: np.ndarray, task_idx: np.ndarray,
             wait: np.ndarray) -> np.ndarray:
        """Robots among ``candidates`` (bool (N,)) that must divert now (bool (N,))."""
        if self.rule == "threshold":
            return candidates & (battery < self.threshold)
        out = np.zeros(len(candidates), dtype=bool)
        rows = np.flatnonzero(candidates)
        if not len(rows):
            return out
        tgt = task_idx[rows]
        leg = self.grid.path_lengths(positions[rows], self.place_pos[tgt])  # one gather, fields kept
        direct = np.hypot(*(positions[rows] - self.place_pos[tgt]).T)
        leg = self.factor * np.where(np.isfinite(leg), leg, direct)
        onward = self.place_to_chargers()[tgt]  # (R, C)
        b = self.bat
        leg_cost = leg * b.per_unit[rows] + leg / self.speed * b.per_second[rows]
        back = self.cost(rows, onward, wait)
        back[~np.isfinite(onward)] = np.inf
        best = back.min(axis=1)
        required = leg_cost + np.where(np.isfinite(best), best, 0.0)
        need = battery[rows] < required
        # A leg that even a full battery cannot afford: charging first would not help (and at an
        # instant charger it would loop), so the robot sets off and turns back at the last moment
        # its battery still reaches a charger from where it is.
        refill = onward * b.per_unit[rows, None] + onward / self.speed * b.per_second[rows, None]
        hopeless = need & (refill.min(axis=1) + best > 100.0)  # charger -> target -> charger, from full
        if np.count_nonzero(hopeless):
            h = rows[hopeless]
            here = self.cost(h, self.to_chargers(positions[h]), wait).min(axis=1)
            need[hopeless] = battery[h] < here
        out[rows[need]] = True
        # beta/alpha stays a floor: the energy rule never diverts later than the paper's rule (real
        # paths through crowds can be far longer than any prediction)
        out |= candidates & (battery < self.threshold)
        return out

    def choose(self, rows: np.ndarray, positions: np.ndarray, battery: np.ndarray, wait: np.ndarray,
               crowd: np.ndarray | None = None, avoid: np.ndarray | None = None) -> np.ndarray:
        """Local charger index ``(R,)`` for robots ``rows`` (int indices) that divert now. ``wait``
        ``(C,)`` and ``crowd`` ``(C,)`` (robots committed to each charger) are updated in place as
        each robot commits (the next one sees the longer queue). ``avoid`` ``(R,)``: a charger each
        robot should not choose again if it can reach another one (-1: none)."""
        dist = self.to_chargers(positions[rows])  # (R, C)
        if crowd is None:
            crowd = np.zeros(self.ch.n_chargers)
        out = np.zeros(len(rows), dtype=np.intp)
        reach = np.isfinite(dist)
        for k, i in enumerate(rows):  # only the robots that divert this step
            d = dist[k]
            if self.choice == "nearest":
                score = np.where(reach[k], d, np.inf)
            else:
                cost = self.cost(np.array([i]), d[None, :], wait)[0]
                ok = reach[k] & (cost <= battery[i])
                score = d / self.speed + wait + CROWD_SECONDS * crowd
                score = np.where(ok, score, np.inf)
                if not ok.any():  # nothing within reach of the battery: the cheapest
                    score = np.where(reach[k], cost, np.inf)
            if avoid is not None and avoid[k] >= 0:
                other = score.copy()
                other[avoid[k]] = np.inf
                if np.isfinite(other).any():
                    score = other
            c = int(np.argmin(score)) if np.isfinite(score).any() else int(np.argmin(np.where(reach[k], d, 0)))
            out[k] = c
            crowd[c] += 1
            if np.isfinite(self.ch.rate[c]) and np.isfinite(self.ch.capacity[c]):
                wait[c] += (100.0 - battery[i]) / (self.ch.rate[c] / self.bat.capacity[i]) / self.ch.capacity[c]
        return out
