"""The free-space grid of a level, and shortest-path distances on it to any place.

The world is rasterised into square cells (side ``h``, at least :data:`MIN_CELL`, coarser for big
worlds so that there are at most :data:`MAX_CELLS`); a cell is blocked when a robot of the level's
largest radius centred there would be within one cell of an obstacle or a wall
(:func:`pfarena.generate.occupancy`). :meth:`NavGrid.distance_to` gives the 8-connected
shortest-path length (world units) from every free cell to a point, with scipy's Dijkstra; :meth:`NavGrid.downhill` turns it into a heading per robot: toward the
lowest-distance free cell within two cells, which is where the shortest path goes.

The ``path`` escape (:mod:`pfarena.escape`) follows these headings; because a shortest-path distance
has no local minimum but the target, a robot following it cannot be trapped. Work grows with the
number of distinct targets asked for, never with the number of robots: each target's field is
computed once, the first time a robot needs it, and kept (float32, at most ``MAX_CELLS`` cells
each) in one stacked array that a single gather reads for every robot.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from . import kernels
from .level import Level

MIN_CELL = 0.25
MAX_CELLS = 100_000
#: Cells looked at around a robot's cell, per side, when choosing its heading.
LOOKAHEAD = 2
#: Memory the distance fields a grid keeps may take in all (a float64 and a float32 stack).
#: Beyond it a field is computed again each time it is asked for: the same values, only slower.
FIELD_CACHE_BYTES = 512 * 1024 * 1024


@functools.lru_cache(maxsize=None)
def _offsets(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column offsets ``((2n+1)**2,)`` of the cells within ``n`` of a cell (row-major)."""
    offs = np.arange(-n, n + 1)
    return tuple(a.ravel() for a in np.meshgrid(offs, offs, indexing="ij"))


class _FieldStack:
    """Distance fields of one dtype stacked ``(rows, ny, nx)`` for one-gather reads, grown by
    doubling; ``source(key)`` gives a point's float64 field. ``rows_for`` falls back to a stack of
    this call's fields alone once the grid's budget is spent."""

    def __init__(self, grid: NavGrid, dtype, source):
        self.grid, self.dtype, self.source = grid, np.dtype(dtype), source
        self.buf = np.empty((0, grid.ny, grid.nx), dtype=self.dtype)
        self.n = 0
        self.row: dict[tuple[float, float], int] = {}
        self._views: dict[tuple[float, float], np.ndarray] = {}  # read-only rows of buf, as handed out
        # the last call's targets and rows, per number of targets (callers asking for a whole team's
        # targets and for a few robots' take turns)
        self._last: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def keep(self, keys: list[tuple[float, float]], room: int = 0) -> bool:
        """Compute and keep the fields of ``keys`` (not kept yet), if the grid's budget allows all
        of them; a new buffer has room for ``room`` fields at least."""
        missing = [k for k in dict.fromkeys(keys) if k not in self.row]
        if not missing:
            return True
        field_bytes = self.grid.ny * self.grid.nx * self.dtype.itemsize
        if not self.grid._reserve(len(missing) * field_bytes):
            return False
        if self.n + len(missing) > len(self.buf):
            grown = np.empty((max(2 * len(self.buf), self.n + len(missing), room, 4), self.grid.ny, self.grid.nx),
                             dtype=self.dtype)
            grown[:self.n] = self.buf[:self.n]
            self.buf = grown
            self._views.clear()  # views of the old buffer would keep it alive
        for k in missing:
            self.buf[self.n] = self.source(k)
            self.row[k] = self.n
            self.n += 1
        return True

    def get(self, key: tuple[float, float]) -> np.ndarray | None:
        """The kept field of ``key`` (a read-only view), or None."""
        v = self._views.get(key)
        if v is None:
            r = self.row.get(key)
            if r is None:
                return None
            v = self._views[key] = self.buf[r]
            v.flags.writeable = False
        return v

    def rows_for(self, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(stack, rows)``: the row of each target's field ``(K,)`` in ``stack``. The targets of
        one step are mostly the last step's: only the ones that changed since the last call are
        looked up (a row, once given to a target, stays that target's)."""
        t = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
        last = self._last.get(len(t))
        if last is not None:
            ne = t != last[0]
            if not ne.any():  # one flat test: mostly nothing changed
                return self.buf, last[1]
            changed = np.flatnonzero(ne[:, 0] | ne[:, 1])
            if 4 * len(changed) < len(t):
                sub = self._kept_rows(t[changed])[2]
                if sub is not None:
                    rows = last[1].copy()
                    rows[changed] = sub
                    rows.flags.writeable = False
                    self._last[len(t)] = (t.copy(), rows)
                    return self.buf, rows
        uniq, inv, rows = self._kept_rows(t)
        if rows is None:  # over the grid's budget: a stack of this call's fields alone
            got = [self.get(k) for k in uniq]
            stack = np.stack([(self.source(k) if g is None else g).astype(self.dtype, copy=False)
                              for k, g in zip(uniq, got)])
            return stack, np.arange(len(uniq))[inv]
        rows.flags.writeable = False
        if len(self._last) >= 8:
            self._last.clear()
        self._last[len(t)] = (t.copy(), rows)
        return self.buf, rows

    @staticmethod
    def _distinct(t: np.ndarray) -> tuple[list[tuple[float, float]], np.ndarray]:
        """The distinct targets of ``t`` ``(K, 2)`` as keys, and each row's index among them."""
        if len(t) <= 16:  # a few (a small team, or the targets that changed): a dict is cheaper than a sort
            rows = [tuple(r) for r in t.tolist()]
            index: dict[tuple[float, float], int] = {}
            inv = np.array([index.setdefault(r, len(index)) for r in rows], dtype=np.intp)
            return list(index), inv
        # as complex numbers: a 1-D unique, far cheaper than unique(axis=0)
        uniq, inv = np.unique(t[:, 0] + 1j * t[:, 1], return_inverse=True)
        return [(z.real, z.imag) for z in uniq.tolist()], inv.ravel()

    def _kept_rows(self, t: np.ndarray) -> tuple[list[tuple[float, float]], np.ndarray, np.ndarray | None]:
        """``(keys, inv, rows)``: the distinct targets of ``t`` ``(K, 2)`` and each row's index among
        them (:meth:`_distinct`), and the rows in ``buf`` of their fields, computing and keeping
        those not kept yet; ``rows`` is None if the grid's budget cannot keep them all."""
        if not np.isfinite(t).all():  # a NaN is never found again: each call would keep a new field
            raise ValueError("targets: must be finite")
        self.grid.prepare()
        keys, inv = self._distinct(t)  # one look-up per distinct target
        if not self.keep(keys):
            return keys, inv, None
        return keys, inv, np.array([self.row[k] for k in keys], dtype=np.intp)[inv]


class NavGrid:
    """The free-space grid of ``level`` and cached distance fields to places."""

    def __init__(self, level: Level):
        from .generate import occupancy

        w, hgt = level.width, level.height
        self.h = max(MIN_CELL, math.sqrt(w * hgt / MAX_CELLS))
        robot_r = max((r.radius for r in level.robots), default=0.0)
        obs = np.array([[o.x, o.y, o.radius] for o in level.obstacles if o.shape == "circle"],
                       dtype=np.float64).reshape(-1, 3)
        self.blocked, _ = occupancy(w, hgt, obs, robot_r, cell=self.h,
                                    shaped=[o for o in level.obstacles if o.shape != "circle"])
        self.ny, self.nx = self.blocked.shape
        self.free = np.flatnonzero(~self.blocked.ravel())
        self._graph = None
        self._kept_bytes = 0  # of the fields kept below, against FIELD_CACHE_BYTES
        self._f64 = _FieldStack(self, np.float64, self._dijkstra)  # distance_to, path lengths (energy rule)
        self._f32 = _FieldStack(self, np.float32, self.distance_to)  # headings (downhill, the guide)
        self._places = [(float(q.x), float(q.y)) for q in (*level.homes, *level.goals, *level.chargers)]
        self._prepared = False

    def prepare(self) -> None:
        """Compute the fields of every home, goal and charger of the level at once, as far as
        :data:`FIELD_CACHE_BYTES` allows (the first field asked for calls it): a run then pays for
        them before its steps, not in the step where a robot first heads for a place."""
        if self._prepared:
            return
        self._prepared = True
        places = list(dict.fromkeys(self._places))
        per = self.ny * self.nx * 12  # float64 and float32
        places = places[:max(0, (FIELD_CACHE_BYTES - self._kept_bytes) // per)]
        if places and self._f64.keep(places, room=len(places)):
            self._f32.keep(places, room=len(places))

    def _reserve(self, nbytes: int) -> bool:
        """Whether ``nbytes`` more of kept fields fit the budget (and if so, count them)."""
        if self._kept_bytes + nbytes > FIELD_CACHE_BYTES:
            return False
        self._kept_bytes += nbytes
        return True

    def cell_of(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column ``(K,)`` of the cells holding ``points`` ``(K, 2)`` (clipped to the grid)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        i = np.clip((p[:, 0] / self.h).astype(np.intp), 0, self.nx - 1)
        j = np.clip((p[:, 1] / self.h).astype(np.intp), 0, self.ny - 1)
        return j, i

    def _build_graph(self):
        from scipy.sparse import coo_matrix

        ny, nx, h = self.ny, self.nx, self.h
        free = ~self.blocked
        rows, cols, wts = [], [], []
        idx = np.arange(ny * nx).reshape(ny, nx)
        for dj, di in ((0, 1), (1, 0), (1, 1), (1, -1)):
            b = free[max(0, dj):ny + min(0, dj), max(0, di):nx + min(0, di)]
            a = free[max(0, -dj):ny - max(0, dj), max(0, -di):nx - max(0, di)]
            ok = a & b
            if dj and di:  # a diagonal step may not cut a blocked corner
                ok &= free[max(0, -dj):ny - max(0, dj), max(0, di):nx + min(0, di)]
                ok &= free[max(0, dj):ny + min(0, dj), max(0, -di):nx - max(0, di)]
            ia = idx[max(0, -dj):ny - max(0, dj), max(0, -di):nx - max(0, di)][ok]
            ib = idx[max(0, dj):ny + min(0, dj), max(0, di):nx + min(0, di)][ok]
            rows.append(ia)
            cols.append(ib)
            wts.append(np.full(len(ia), h * math.hypot(dj, di)))
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        wv = np.concatenate(wts)
        n = ny * nx
        self._graph = coo_matrix((np.r_[wv, wv], (np.r_[r, c], np.r_[c, r])), shape=(n, n)).tocsr()

    def distance_to(self, point) -> np.ndarray:
        """Shortest-path length ``(ny, nx)`` from every cell to ``point`` (``inf`` where blocked or
        cut off). The path starts from the free cell nearest to ``point``. Computed once per point
        and kept while :data:`FIELD_CACHE_BYTES` lasts: the array returned is read-only and shared."""
        key = (float(point[0]), float(point[1]))
        self.prepare()
        field = self._f64.get(key)
        if field is None:
            if self._f64.keep([key]):
                return self._f64.get(key)
            field = self._dijkstra(key)
            field.flags.writeable = False
        return field

    def _dijkstra(self, key: tuple[float, float]) -> np.ndarray:
        from scipy.sparse.csgraph import dijkstra

        if self._graph is None:
            self._build_graph()
        dist = np.full(self.ny * self.nx, np.inf)
        if len(self.free):
            fj, fi = np.divmod(self.free, self.nx)
            d2 = ((fi + 0.5) * self.h - key[0]) ** 2 + ((fj + 0.5) * self.h - key[1]) ** 2
            src = int(self.free[int(np.argmin(d2))])
            dist = dijkstra(self._graph, directed=False, indices=src)
            dist[self.blocked.ravel()] = np.inf
        return dist.reshape(self.ny, self.nx)

    def path_lengths(self, points: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Shortest-path length ``(K,)`` from each of ``points`` ``(K, 2)`` to its own target
        (``targets`` ``(K, 2)``): the best of the free cells within two cells of the point, plus
        the straight line to that cell's centre (a robot next to an obstacle may sit in a blocked
        cell); ``inf`` where no nearby cell leads to the target. One gather for all points; each
        target's field is computed once per grid (:meth:`path_lengths_to_each`: every point to
        every target)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not len(p):
            return np.zeros(0)
        stack, rows = self._f64.rows_for(targets)
        fast = kernels.kernel("path_lengths")
        if fast is not None:  # the same sums and the same least, one compiled call
            out = np.empty((len(p), 1))
            fast(p, rows.reshape(-1, 1), stack, float(self.h), 2, out)
            return out[:, 0]
        jj, ii, step = self._near_cells(p)
        return (stack[rows[:, None], jj, ii] + step).min(axis=1)

    def path_lengths_to_each(self, points: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Shortest-path length ``(K, T)`` from every one of ``points`` ``(K, 2)`` to every one of
        ``targets`` ``(T, 2)`` (as :meth:`path_lengths`)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        t = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
        if not len(p) or not len(t):
            return np.zeros((len(p), len(t)))
        stack, rows = self._f64.rows_for(t)
        fast = kernels.kernel("path_lengths")
        if fast is not None:
            out = np.empty((len(p), len(t)))
            fast(p, np.broadcast_to(rows, (len(p), len(t))), stack, float(self.h), 2, out)
            return out
        jj, ii, step = self._near_cells(p)
        d = stack[rows[None, :, None], jj[:, None, :], ii[:, None, :]]  # (K, T, 25)
        return (d + step[:, None, :]).min(axis=2)

    def _near_cells(self, p: np.ndarray):
        """The cells within two of each point's cell ``(K, 25)`` (rows, columns) and the straight
        line from the point to each cell's centre."""
        j, i = self.cell_of(p)
        dj, di = _offsets(2)
        jj = np.clip(j[:, None] + dj[None, :], 0, self.ny - 1)
        ii = np.clip(i[:, None] + di[None, :], 0, self.nx - 1)
        cx, cy = (ii + 0.5) * self.h, (jj + 0.5) * self.h
        return jj, ii, np.hypot(cx - p[:, 0:1], cy - p[:, 1:2])

    def line_blocked(self, a: np.ndarray, b: np.ndarray, skip: float = 0.5) -> np.ndarray:
        """Whether the straight segment from each of ``a`` to each of ``b`` (both ``(K, 2)``) crosses
        a blocked cell, ``(K,)`` bool. The segment is sampled every half cell; its first and last
        ``skip`` world units are not looked at (a robot, or a target, right next to an obstacle may
        sit in a blocked cell). A few gathers for all segments together, in growing windows."""
        a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
        b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(len(a), dtype=bool)
        if not len(a):
            return out
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        fast = kernels.kernel("line_blocked")
        if fast is not None:  # the same samples in the same order, one compiled call
            fast(a, b, length, float(skip), float(self.h), self.blocked, out)
            return out
        span = length - 2.0 * skip
        rows = np.flatnonzero(span > 0)
        if not len(rows):
            return out
        ds = 0.5 * self.h
        sp = span[rows]
        # samples k * ds for k = 0, 1, ... while k * ds <= span: a different count per segment,
        # laid end to end (a long segment no longer pads every short one to its length)
        n = np.floor(sp / ds).astype(np.intp) + 1
        n[n * ds <= sp] += 1
        n[(n - 1) * ds > sp] -= 1
        flat = self.blocked.ravel()
        hit = np.zeros(len(rows), dtype=bool)
        lo, width = 0, 16
        live = np.arange(len(rows))  # segments with samples left and no blocked cell seen yet
        while len(live):
            # samples lo .. lo + width - 1 of each live segment, laid end to end; most segments
            # that cross an obstacle are settled in the first windows, so the rest are never sampled
            c = np.minimum(n[live], lo + width) - lo
            starts = np.zeros(len(live), dtype=np.intp)
            np.cumsum(c[:-1], out=starts[1:])
            r = np.repeat(rows[live], c)
            t = (lo + np.arange(int(c.sum())) - np.repeat(starts, c)) * ds  # distance past `skip`
            u = (skip + t) / np.take(length, r)
            # the points a + u d and their cells as in cell_of, one coordinate at a time (1-D takes)
            i = np.clip(((np.take(a[:, 0], r) + u * np.take(d[:, 0], r)) / self.h).astype(np.intp), 0, self.nx - 1)
            j = np.clip(((np.take(a[:, 1], r) + u * np.take(d[:, 1], r)) / self.h).astype(np.intp), 0, self.ny - 1)
            hit[live] = np.logical_or.reduceat(np.take(flat, j * self.nx + i), starts)
            lo += width
            width *= 2
            live = live[~hit[live] & (n[live] > lo)]
        out[rows] = hit
        return out

    def guide_points(self, positions: np.ndarray, targets: np.ndarray, rows: np.ndarray, out: np.ndarray) -> int:
        """For the robots ``rows`` ``(K,)`` of ``positions`` and ``targets`` (both ``(N, 2)``, every
        robot), write into ``out[rows]`` the point as far away as the target along the shortest
        path's heading (:meth:`downhill`), where there is one; return how many rows were written."""
        rows = np.asarray(rows, dtype=np.intp)
        if not len(rows):
            return 0
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        t = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
        stack, field = self._f32.rows_for(t)  # every robot's: the same as the last step's, mostly
        fast = kernels.kernel("headings")
        if fast is not None:  # the headings and the points, one compiled call
            return int(fast(p, t, rows, stack, field, float(self.h), LOOKAHEAD, np.zeros_like(p), out))
        p, t = p[rows], t[rows]
        heading = self._headings(p, stack, field[rows])
        ok = np.any(heading != 0.0, axis=1)
        if not np.count_nonzero(ok):
            return 0
        p, t, heading = p[ok], t[ok], heading[ok]
        out[rows[ok]] = p + np.hypot(*(t - p).T)[:, None] * heading
        return int(np.count_nonzero(ok))

    def guide_all(self, positions: np.ndarray, points: np.ndarray, moving: np.ndarray | None = None) -> int | None:
        """:meth:`line_blocked` and :meth:`guide_points` in one compiled call, for every robot (or
        those ``moving``, bool ``(N,)``): ``points`` ``(N, 2)`` holds the targets and gets, for each
        robot whose segment to its target is blocked, its guide point. Returns how many were
        written, or None without the compiled kernels."""
        fast = kernels.kernel("guide")
        n = len(points)
        if fast is None or np.shape(positions) != (n, 2) or np.shape(points) != (n, 2) or points.dtype != np.float64 \
                or not points.flags.c_contiguous or (moving is not None and np.shape(moving) != (n,)):
            return None  # (the numpy path, which checks or broadcasts its arguments)
        p = np.ascontiguousarray(positions, dtype=np.float64)
        stack, field = self._f32.rows_for(points)  # every robot's: the same as the last step's, mostly
        mask = kernels.NO_MASK if moving is None else np.ascontiguousarray(moving, dtype=bool)
        return int(fast(p, points, mask, 0.5, float(self.h), self.blocked, stack, field, LOOKAHEAD, points))

    def downhill(self, positions: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Unit headings ``(K, 2)`` along the shortest paths from ``positions`` to ``targets``
        (both ``(K, 2)``); zero where no free cell nearby leads anywhere shorter."""
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        t = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
        if not len(p):
            return np.zeros((0, 2))
        return self._headings(p, *self._f32.rows_for(t))

    def _headings(self, p: np.ndarray, stack: np.ndarray, field: np.ndarray) -> np.ndarray:
        """:meth:`downhill` for points ``p`` ``(K, 2)`` whose targets' fields are rows ``field``
        ``(K,)`` of ``stack``."""
        out = np.zeros((len(p), 2))
        fast = kernels.kernel("headings")
        if fast is not None:  # the same cells in the same order, one compiled call
            fast(p, p, np.arange(len(p)), stack, np.asarray(field, dtype=np.intp), float(self.h), LOOKAHEAD, out,
                 np.empty((0, 2)))
            return out
        j, i = self.cell_of(p)
        dj, di = _offsets(LOOKAHEAD)
        jj = np.clip(j[:, None] + dj[None, :], 0, self.ny - 1)
        ii = np.clip(i[:, None] + di[None, :], 0, self.nx - 1)
        d = stack[field[:, None], jj, ii]  # (K, 25): one gather for every robot
        best = np.argmin(d, axis=1)
        k = np.arange(len(p))
        finite = np.isfinite(d[k, best])
        bj, bi = jj[k, best], ii[k, best]
        vec = np.column_stack([(bi + 0.5) * self.h, (bj + 0.5) * self.h]) - p
        norm = np.hypot(vec[:, 0], vec[:, 1])
        ok = finite & (norm > 1e-9)
        out[ok] = vec[ok] / norm[ok, None]
        return out
