"""Contact episodes, built from bulk arbiter reads (numpy only; physics hands it arrays).

An *episode* is one uninterrupted touch of a pair: it starts in the substep whose collision
detection first finds the two shapes touching and ends in the first substep in which they no
longer touch. Over its substeps it accumulates the magnitude of the solver's impulse and the
deepest overlap. A press held for 285 steps is one episode; a robot bouncing off an obstacle
every 4 steps makes one episode per bounce.

Bodies are named by a *global index* ``g``: robots ``0..N-1`` in level order, then obstacles
``N..N+M-1``, then the four walls (left, right, bottom, top). A pair is the integer key
``lo * G + hi`` (``lo < hi``). Every robot has a smaller index than every obstacle or wall, so
``lo`` is always a robot and, for a robot-robot pair, the one earlier in the level.

The book keeps its episodes as growable arrays, and the touching pairs as a sorted key array.
Physics hands it a whole control step's substeps at once, so a step with K observations of
touching pairs costs a few numpy calls on K entries, not K Python objects.

>>> import numpy as np
>>> book = ContactBook(n_robots=2, n_obstacles=1)
>>> at = np.array([[3.0, 4.0]])
>>> book.observe(np.array([0]), np.array([2]), np.array([0.5]), np.array([0.01]), at,
...              time=0.05, step=1, impacts={2: 1.5})
>>> book.observe(np.array([0]), np.array([2]), np.array([0.25]), np.array([0.02]), at,
...              time=0.10, step=2, impacts={})
>>> none = np.array([], dtype=np.int64)
>>> book.observe(none, none, np.array([]), np.array([]), np.zeros((0, 2)), time=0.15, step=3, impacts={})
>>> e = book.episodes()[0]
>>> (e.kind, e.a, e.b, e.begin_step, e.end_step, round(e.duration, 9), e.impulse, e.peak_penetration)
('robot-obstacle', 0, 0, 1, 3, 0.1, 0.75, 0.02)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Episode kinds, by code.
KINDS = ("robot-robot", "robot-obstacle", "robot-wall")
#: Metric keys of the kinds (``metrics["contacts"]["robot_wall"]``).
KIND_KEYS = tuple(k.replace("-", "_") for k in KINDS)
WALL_NAMES = ("wall-left", "wall-right", "wall-bottom", "wall-top")

_FLOAT_FIELDS = ("begin_time", "end_time", "x", "y", "impact_speed", "peak_penetration", "impulse", "last_x",
                 "last_y")
_INT_FIELDS = ("a", "b", "kind", "begin_step", "end_step")
_BEGIN_TIME, _END_TIME, _X, _Y, _IMPACT, _PEN, _IMPULSE, _LAST_X, _LAST_Y = range(len(_FLOAT_FIELDS))
_END_STEP = _INT_FIELDS.index("end_step")
_COLUMN = {**{f: (True, k) for k, f in enumerate(_FLOAT_FIELDS)}, **{f: (False, k) for k, f in enumerate(_INT_FIELDS)}}
#: No episode rows (read-only): what a step without contact changes gives.
_NO_ROWS = np.zeros(0, dtype=np.int64)
_NO_ROWS.flags.writeable = False


@dataclass(frozen=True)
class Episode:
    """One contact episode. ``a`` is a robot index; ``b`` a robot, obstacle or wall index (walls:
    0 left, 1 right, 2 bottom, 3 top), by ``kind``. Steps are control steps (the step during which
    it began or ended); times in seconds at substep resolution. ``end_step`` is ``None`` while the
    pair still touches (``end_time`` and ``duration`` then run to the latest observation).
    ``x, y``: the contact point where it began (world units); ``impact_speed``: the closing speed
    along the contact normal when it began (units/s, positive when closing); ``peak_penetration``:
    the deepest overlap seen (world units); ``impulse``: the sum over its substeps of the
    magnitude of the solver's impulse (mass units x units/s)."""

    kind: str
    a: int
    b: int
    begin_step: int
    end_step: int | None
    begin_time: float
    end_time: float
    x: float
    y: float
    impact_speed: float
    peak_penetration: float
    impulse: float

    @property
    def duration(self) -> float:
        return self.end_time - self.begin_time


class ContactBook:
    """Every contact episode of a run, as arrays (module docstring)."""

    def __init__(self, n_robots: int, n_obstacles: int, n_walls: int = 4):
        self.n_robots, self.n_obstacles, self.n_walls = n_robots, n_obstacles, n_walls
        self.G = n_robots + n_obstacles + n_walls
        self._offsets = np.array([0, n_robots, n_robots + n_obstacles], dtype=np.int64)
        self.count = 0
        self._episodes_at = -1  # self.count when episodes_per_robot last counted
        self._cap = 0
        self._f = np.zeros((0, len(_FLOAT_FIELDS)))
        self._i = np.zeros((0, len(_INT_FIELDS)), dtype=np.int64)
        self._grow(64)
        self._akey = np.empty(0, dtype=np.int64)  # sorted keys of the touching pairs
        self._arow = np.empty(0, dtype=np.int64)  # their episode rows
        self._step_first = 0
        self._ended: list[np.ndarray] = []

    def _grow(self, cap: int) -> None:
        f = np.zeros((cap, len(_FLOAT_FIELDS)))
        i = np.full((cap, len(_INT_FIELDS)), -1, dtype=np.int64)
        f[: self.count] = self._f[: self.count]
        i[: self.count] = self._i[: self.count]
        self._f, self._i, self._cap = f, i, cap

    # -- fed by physics, once per control step in which any pair touched or began to --------

    def observe_step(self, lo, hi, sub, impulse, penetration, points, times, step: int,
                     impact_codes=None, impact_speeds=None) -> None:
        """Record the touching pairs of one control step's substeps, in bulk.

        ``lo, hi`` ``(K,)`` int64 global indices (``lo < hi``) and ``sub`` ``(K,)`` the substep
        (1..n) of each observation; ``impulse`` ``(K,)`` that substep's impulse magnitude,
        ``penetration`` ``(K,)`` overlap (>= 0), ``points`` ``(K, 2)`` contact point; ``times``
        ``(n + 1,)`` the end time of each substep (``times[0]``, the step's start, is not used);
        ``step`` the control step. ``impact_codes`` (sorted) and ``impact_speeds`` give the impact
        speed of a pair that began in substep ``s``, under the code ``key * (n + 1) + s``.

        A pair's consecutive substeps form one episode; one touching at the step's start continues
        if it touches in substep 1. An episode ends in the first substep in which its pair does not
        touch; one still touching in substep n stays open."""
        n = len(times) - 1
        times = np.asarray(times, dtype=np.float64)
        key = lo * self.G + hi
        code = key * (n + 1) + sub
        order = np.argsort(code)
        code, key, sub = code[order], key[order], sub[order]
        k = len(key)
        akey, arow = self._akey, self._arow
        start = np.ones(k, dtype=bool)
        if k > 1:
            start[1:] = (key[1:] != key[:-1]) | (sub[1:] != sub[:-1] + 1)
        rs = np.flatnonzero(start)  # the runs of consecutive substeps: first and last observation
        re = np.empty_like(rs)
        re[:-1] = rs[1:] - 1
        if len(re):
            re[-1] = k - 1
        rkey, s0, s1 = key[rs], sub[rs], sub[re]
        rows = np.full(len(rs), -1, dtype=np.int64)
        kept = np.zeros(len(akey), dtype=bool)
        if len(akey) and len(rs):
            at = np.minimum(np.searchsorted(akey, rkey), len(akey) - 1)
            hit = (akey[at] == rkey) & (s0 == 1)
            rows[hit] = arow[at[hit]]
            kept[at[hit]] = True
        if not kept.all():  # touching at the step's start, not in its first substep
            gone = arow[~kept]
            self._i[gone, _END_STEP] = step
            self._f[gone, _END_TIME] = times[1]
            self._ended.append(gone)
        new = np.flatnonzero(rows < 0)
        if len(new):
            first = self.count
            need = first + len(new)
            if need > self._cap:
                self._grow(max(need, 2 * self._cap))
            r = np.arange(first, need)
            rows[new] = r
            nk = rkey[new]
            lo_new, hi_new = nk // self.G, nk % self.G
            kind = (hi_new >= self.n_robots).astype(np.int64) + (hi_new >= self.n_robots + self.n_obstacles)
            self._i[r] = np.column_stack((lo_new, hi_new - self._offsets[kind], kind,
                                          np.full(len(r), step), np.full(len(r), -1)))
            f = self._f
            f[r, _BEGIN_TIME] = times[s0[new]]
            f[r, _X:_Y + 1] = points[order[rs[new]]]
            speed = np.full(len(new), np.nan)
            if impact_codes is not None and len(impact_codes):
                c = code[rs[new]]
                at = np.minimum(np.searchsorted(impact_codes, c), len(impact_codes) - 1)
                found = impact_codes[at] == c
                speed[found] = impact_speeds[at[found]]
            f[r, _IMPACT] = speed
            self.count = need
        if len(rs):
            f = self._f
            f[rows, _IMPULSE] += np.add.reduceat(impulse[order], rs)
            f[rows, _PEN] = np.maximum(f[rows, _PEN], np.maximum.reduceat(penetration[order], rs))
            f[rows, _LAST_X:_LAST_Y + 1] = points[order[re]]
            still = s1 == n
            f[rows, _END_TIME] = np.where(still, times[s1], times[np.minimum(s1 + 1, n)])
            if not still.all():
                done = rows[~still]
                self._i[done, _END_STEP] = step
                self._ended.append(done)
            self._akey, self._arow = rkey[still], rows[still]
        else:
            self._akey, self._arow = rkey, rows

    def observe(self, lo, hi, impulse, penetration, points, time: float, step: int, impacts: dict) -> None:
        """One substep as a control step of its own (:meth:`observe_step` with n = 1): ``impacts``
        maps a new pair's key to its impact speed."""
        codes = np.array(sorted(impacts), dtype=np.int64)
        speeds = np.array([impacts[c] for c in codes.tolist()], dtype=np.float64)
        self.observe_step(np.asarray(lo, dtype=np.int64), np.asarray(hi, dtype=np.int64),
                          np.ones(len(lo), dtype=np.int64), np.asarray(impulse, dtype=np.float64),
                          np.asarray(penetration, dtype=np.float64), np.asarray(points, dtype=np.float64).reshape(-1, 2),
                          (time, time), step, codes * 2 + 1, speeds)

    @property
    def touching(self) -> int:
        """How many pairs touch now (after the latest observed substep)."""
        return len(self._akey)

    def touching_robots(self) -> np.ndarray:
        """Indices of the robots in a touching pair now (sorted, unique)."""
        lo, hi = np.divmod(self._akey, self.G)
        return np.unique(np.concatenate([lo, hi[hi < self.n_robots]]))

    # -- per control step ---------------------------------------------------------------------

    def start_step(self) -> None:
        """Mark the start of a control step (for :meth:`step_changes`)."""
        self._step_first = self.count
        self._ended = []

    def step_changes(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows of the episodes that began, and of those that ended, since :meth:`start_step`
        (an episode begun and ended within the step is in both)."""
        if self.count == self._step_first and not self._ended:  # the usual step: no change
            return _NO_ROWS, _NO_ROWS
        began = np.arange(self._step_first, self.count)
        ended = np.concatenate(self._ended) if self._ended else began[:0]
        return began, ended

    def step_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Where the episodes that touched during the latest control step touched last: points
        ``(M, 2)`` world units, and ``(M,)`` bool, True for those that began in that step."""
        began, ended = self.step_changes()
        rows = np.union1d(self._arow, ended) if len(ended) else np.sort(self._arow)
        return self._f[rows, _LAST_X:_LAST_Y + 1], rows >= self._step_first

    def active_rows(self) -> np.ndarray:
        """Rows of the episodes still open, in key order."""
        return self._arow.copy()

    # -- reading ------------------------------------------------------------------------------

    def column(self, name: str) -> np.ndarray:
        """A fresh copy of one column over every episode so far: ``a, b, kind`` (code into KINDS),
        ``begin_step, end_step`` (-1 while open), ``begin_time, end_time, x, y`` (where it began),
        ``impact_speed, peak_penetration, impulse``, ``last_x, last_y`` (where it touched last), or
        ``duration`` (s)."""
        return self.column_at(name, slice(0, self.count)).copy()

    def column_at(self, name: str, rows) -> np.ndarray:
        """One column at some rows (a fresh array for an index array; a view for a slice)."""
        if name == "duration":
            return self._f[rows, _END_TIME] - self._f[rows, _BEGIN_TIME]
        is_float, k = _COLUMN[name]
        return (self._f if is_float else self._i)[rows, k]

    def kinds_at(self, rows) -> list[str]:
        return [KINDS[k] for k in self.column_at("kind", rows).tolist()]

    def other_ids(self, rows, robot_ids, obstacle_ids) -> list[str]:
        """The id of body ``b`` of each episode in ``rows``: a robot's or obstacle's id, or a wall's
        name (``wall-left``, ``wall-right``, ``wall-bottom``, ``wall-top``)."""
        names = (robot_ids, obstacle_ids, WALL_NAMES)
        return [names[k][b] for k, b in zip(self.column_at("kind", rows).tolist(), self.column_at("b", rows).tolist())]

    def table(self) -> dict[str, np.ndarray]:
        """Every column (and ``duration``) over every episode so far, as fresh arrays."""
        return {name: self.column(name) for name in (*_INT_FIELDS, *_FLOAT_FIELDS, "duration")}

    def episode(self, row: int) -> Episode:
        a, b, kind, begin, end = self._i[row].tolist()
        t0, t1, x, y, speed, pen, imp, _, _ = self._f[row].tolist()
        return Episode(KINDS[kind], a, b, begin, None if end < 0 else end, t0, t1, x, y, speed, pen, imp)

    def episodes(self) -> list[Episode]:
        """Every episode so far, in the order they began (one Python object each: not for the step loop)."""
        return [self.episode(r) for r in range(self.count)]

    def stats(self) -> dict:
        """Per kind: ``episodes``, ``contact_time`` (s, summed durations), ``worst_penetration``
        (world units), ``max_impulse`` and ``max_impact_speed`` (units/s); JSON-ready."""
        kind, dur = self.column("kind"), self.column("duration")
        pen, imp, spd = self.column("peak_penetration"), self.column("impulse"), self.column("impact_speed")
        out = {}
        for code, key in enumerate(KIND_KEYS):
            sel = kind == code
            k = int(np.count_nonzero(sel))
            s = spd[sel]
            s = s[np.isfinite(s)]
            out[key] = {"episodes": k,
                        "contact_time": round(float(dur[sel].sum()), 9),
                        "worst_penetration": round(float(pen[sel].max(initial=0.0)), 9),
                        "max_impulse": round(float(imp[sel].max(initial=0.0)), 9),
                        "max_impact_speed": round(float(s.max(initial=0.0)), 9)}
        return out

    def episodes_per_robot(self) -> np.ndarray:
        """Episodes each robot has been in, all kinds together, ``(N,)`` int64 (read-only). Rows are
        only ever added, and a row's robots and kind never change, so the count is kept until the
        next episode begins (an environment asks every step)."""
        if self._episodes_at != self.count:
            self._episodes = self.per_robot()[0].sum(axis=1)
            self._episodes.flags.writeable = False
            self._episodes_at = self.count
        return self._episodes

    def per_robot(self) -> tuple[np.ndarray, np.ndarray]:
        """``(counts (N, 3) int64, contact_time (N,) s)``: episodes per robot and kind (robot,
        obstacle, wall), both robots of a robot-robot episode counted, and each robot's total
        time in contact."""
        n = self.n_robots
        a, b, kind, dur = self.column("a"), self.column("b"), self.column("kind"), self.column("duration")
        counts = np.zeros((n, 3), dtype=np.int64)
        np.add.at(counts, (a, kind), 1)
        rr = kind == 0
        np.add.at(counts, (b[rr], 0), 1)
        time = np.zeros(n)
        np.add.at(time, a, dur)
        np.add.at(time, b[rr], dur[rr])
        return counts, time
