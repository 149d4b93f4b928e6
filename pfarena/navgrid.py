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

import math

import numpy as np

from .level import Level

MIN_CELL = 0.25
MAX_CELLS = 100_000
#: Cells looked at around a robot's cell, per side, when choosing its heading.
LOOKAHEAD = 2
#: Memory for the distance fields :meth:`NavGrid.distance_to` keeps (beyond it they are recomputed).
FIELD_CACHE_BYTES = 512 * 1024 * 1024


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
        self._row: dict[tuple[float, float], int] = {}  # point -> row of the stacked fields
        self._stack = np.empty((0, self.ny, self.nx), dtype=np.float32)
        #: distance_to's results by point (read-only), up to FIELD_CACHE_BYTES in all.
        self._fields: dict[tuple[float, float], np.ndarray] = {}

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
        cut off). The path starts from the free cell nearest to ``point``."""
        key = (float(point[0]), float(point[1]))
        kept = self._fields.get(key)
        if kept is not None:  # the places never move: a field is computed once while the budget lasts
            return kept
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
        dist = dist.reshape(self.ny, self.nx)
        if (len(self._fields) + 1) * dist.nbytes <= FIELD_CACHE_BYTES:
            dist.flags.writeable = False
            self._fields[key] = dist
        return dist

    def _rows_for(self, targets: np.ndarray) -> np.ndarray:
        """Row of each target's distance field in the stacked array, computing new ones."""
        uniq, inv = np.unique(targets, axis=0, return_inverse=True)
        rows = np.empty(len(uniq), dtype=np.intp)
        new = []
        for k, tp in enumerate(uniq.tolist()):  # one look-up per distinct target, not per robot
            key = (float(tp[0]), float(tp[1]))
            row = self._row.get(key)
            if row is None:
                row = len(self._stack) + len(new)
                new.append(self.distance_to(key).astype(np.float32))
                self._row[key] = row
            rows[k] = row
        if new:
            self._stack = np.concatenate([self._stack, np.stack(new)])
        return rows[inv.ravel()]

    def downhill(self, positions: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Unit headings ``(K, 2)`` along the shortest paths from ``positions`` to ``targets``
        (both ``(K, 2)``); zero where no free cell nearby leads anywhere shorter."""
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        t = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
        out = np.zeros((len(p), 2))
        if not len(p):
            return out
        field = self._rows_for(t)
        j, i = self.cell_of(p)
        offs = np.arange(-LOOKAHEAD, LOOKAHEAD + 1)
        dj, di = np.meshgrid(offs, offs, indexing="ij")
        jj = np.clip(j[:, None] + dj.ravel()[None, :], 0, self.ny - 1)
        ii = np.clip(i[:, None] + di.ravel()[None, :], 0, self.nx - 1)
        d = self._stack[field[:, None], jj, ii]  # (K, 25): one gather for every robot
        best = np.argmin(d, axis=1)
        k = np.arange(len(p))
        finite = np.isfinite(d[k, best])
        vec = np.column_stack([(ii[k, best] + 0.5) * self.h, (jj[k, best] + 0.5) * self.h]) - p
        norm = np.hypot(vec[:, 0], vec[:, 1])
        ok = finite & (norm > 1e-9)
        out[ok] = vec[ok] / norm[ok, None]
        return out
