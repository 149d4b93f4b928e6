"""The free-space grid of a level, and shortest-path distances on it to any place.

The world is rasterised into square cells (side ``h``, at least :data:`MIN_CELL`, coarser for big
worlds so that there are at most :data:`MAX_CELLS`); a cell is blocked when a robot of the level's
largest radius centred there would be within one cell of an obstacle or a wall
(:func:`pfarena.generate.occupancy`). :meth:`NavGrid.distance_to` gives the 8-connected
shortest-path length (world units) from every free cell to a point, computed once per point with
scipy's Dijkstra and cached; :meth:`NavGrid.downhill` turns it into a heading per robot: toward the
lowest-distance free cell within two cells, which is where the shortest path goes.

The ``path`` escape (:mod:`pfarena.escape`) follows these headings; because a shortest-path distance
has no local minimum but the target, a robot following it cannot be trapped. Work grows with the
number of distinct targets asked for, never with the number of robots.
"""

from __future__ import annotations

import math

import numpy as np

from .level import Level

MIN_CELL = 0.25
MAX_CELLS = 250_000
#: Cells looked at around a robot's cell, per side, when choosing its heading.
LOOKAHEAD = 2


class NavGrid:
    """The free-space grid of ``level`` and cached distance fields to places."""

    def __init__(self, level: Level):
        from .generate import occupancy

        w, hgt = level.width, level.height
        self.h = max(MIN_CELL, math.sqrt(w * hgt / MAX_CELLS))
        robot_r = max((r.radius for r in level.robots), default=0.0)
        obs = np.array([[o.x, o.y, o.radius] for o in level.obstacles], dtype=np.float64).reshape(-1, 3)
        self.blocked, _ = occupancy(w, hgt, obs, robot_r, cell=self.h)
        self.ny, self.nx = self.blocked.shape
        self.free = np.flatnonzero(~self.blocked.ravel())
        self._graph = None
        self._cache: dict[tuple[float, float], np.ndarray] = {}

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
        if key in self._cache:
            return self._cache[key]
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
        out = dist.reshape(self.ny, self.nx)
        self._cache[key] = out
        return out

    def downhill(self, positions: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Unit headings ``(K, 2)`` along the shortest paths from ``positions`` to ``targets``
        (both ``(K, 2)``); zero where no free cell nearby leads anywhere shorter."""
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        t = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
        out = np.zeros((len(p), 2))
        if not len(p):
            return out
        j, i = self.cell_of(p)
        offs = np.arange(-LOOKAHEAD, LOOKAHEAD + 1)
        dj, di = np.meshgrid(offs, offs, indexing="ij")
        dj, di = dj.ravel(), di.ravel()
        uniq, inv = np.unique(t, axis=0, return_inverse=True)
        for k, tp in enumerate(uniq):  # one pass per distinct target, not per robot
            rows = np.flatnonzero(inv.ravel() == k)
            dist = self.distance_to(tp)
            jj = np.clip(j[rows, None] + dj[None, :], 0, self.ny - 1)
            ii = np.clip(i[rows, None] + di[None, :], 0, self.nx - 1)
            d = dist[jj, ii]  # (R, 25)
            best = np.argmin(d, axis=1)
            finite = np.isfinite(d[np.arange(len(rows)), best])
            cx = (ii[np.arange(len(rows)), best] + 0.5) * self.h
            cy = (jj[np.arange(len(rows)), best] + 0.5) * self.h
            vec = np.column_stack([cx, cy]) - p[rows]
            norm = np.hypot(vec[:, 0], vec[:, 1])
            ok = finite & (norm > 1e-9)
            out[rows[ok]] = vec[ok] / norm[ok, None]
        return out
