"""What a robot senses of its surroundings: its k nearest robots and obstacles, for all robots at once.

Numpy (and scipy's cKDTree for large teams) only. Shapes: ``N`` robots, ``M`` obstacles, ``k``
neighbours asked for. Fewer than ``k`` neighbours exist when the team or the obstacle set is
small: the missing rows have index ``-1``, distance ``inf`` and a zero offset.

>>> import numpy as np
>>> idx, off, dist = nearest(np.array([[0.0, 0.0], [3.0, 0.0], [1.0, 0.0]]), 1, exclude_self=True)
>>> idx[:, 0].tolist(), dist[:, 0].tolist()
([2, 2, 0], [1.0, 2.0, 1.0])
"""

from __future__ import annotations

import numpy as np

#: Up to this many point pairs, neighbours come from a dense distance matrix; above, from a KD-tree.
DENSE_LIMIT = 1024
#: The same for robot-obstacle pairs in :func:`nearest_obstacles` (measured: at 100 robots and 40
#: circles the dense clearance matrix takes 0.25 ms, the KD-tree 0.37 ms; at 200 circles 1.1 ms and 0.6 ms).
OBSTACLE_DENSE_LIMIT = 8192


def nearest(points: np.ndarray, k: int, others: np.ndarray | None = None, exclude_self: bool = False,
            tree=None):
    """The ``k`` nearest of ``others`` ``(M, 2)`` (default: ``points`` themselves) to each of
    ``points`` ``(N, 2)``, by centre distance, nearest first.

    Returns ``(index (N, k) intp, offset (N, k, 2) = other - point, distance (N, k))``. With
    ``exclude_self`` (``others`` is ``points``) a point is never its own neighbour. ``tree`` is a
    prebuilt ``cKDTree`` over ``others`` (static obstacles), used when the sets are large.
    """
    points, others, ids, d = _ranked(points, k, others, exclude_self, tree)
    o = others[ids] - points[:, None, :]
    if d is None:
        d = np.sqrt(np.einsum("nkj,nkj->nk", o, o))
    return _padded(k, ids, o, d)


def nearest_ids(points: np.ndarray, k: int, others: np.ndarray | None = None, exclude_self: bool = False,
                tree=None) -> np.ndarray:
    """Only the index ``(N, k)`` of :func:`nearest` (the same, ``-1`` where missing), without its
    offsets and distances: for a caller that gathers what it needs by the index itself."""
    _, _, ids, _ = _ranked(points, k, others, exclude_self, tree)
    n, kk = ids.shape
    if kk == k:
        return ids
    idx = np.full((n, k), -1, dtype=np.intp)
    idx[:, :kk] = ids
    return idx


def _ranked(points, k: int, others, exclude_self: bool, tree):
    """``(points, others, index (N, kk) intp, distance (N, kk) or None)`` for :func:`nearest`,
    ``kk = min(k, available)``; the distances come from the KD-tree, None from the dense path."""
    points = np.asarray(points, dtype=np.float64)
    if others is None:
        others = points
    n, m = len(points), len(others)
    avail = m - (1 if exclude_self else 0)
    kk = min(k, avail)
    if kk <= 0 or n == 0:
        return points, others, np.zeros((n, 0), dtype=np.intp), np.zeros((n, 0))
    if n * m <= DENSE_LIMIT:
        # squared distances by one matrix product (|p|^2 + |q|^2 - 2 p.q): they only rank the
        # neighbours; the offsets and distances returned are computed exactly from the centres
        d2 = np.einsum("ij,ij->i", points, points)[:, None] + np.einsum("ij,ij->i", others, others)[None, :]
        d2 -= 2.0 * (points @ others.T)
        if exclude_self:
            np.fill_diagonal(d2, np.inf)
        return points, others, _smallest(d2, kk), None
    if tree is None:
        from scipy.spatial import cKDTree

        tree = cKDTree(others)
    q = kk + (1 if exclude_self else 0)
    d, j = tree.query(points, k=q)
    d, j = d.reshape(n, q), j.reshape(n, q)
    if exclude_self:
        if (j[:, 0] == np.arange(n)).all():  # each point first in its own list: drop that column
            d, j = d[:, 1:], j[:, 1:]
        else:  # coincident points: drop each point's own entry (or the last one)
            me = j == np.arange(n)[:, None]
            me[~me.any(axis=1), -1] = True
            d, j = d[~me].reshape(n, kk), j[~me].reshape(n, kk)
    return points, others, j.astype(np.intp, copy=False), d


#: Up to this many candidate obstacles per point, one stable sort ranks them (no partition first).
SMALL_SORT = 32
#: Marks candidate columns that are the circles themselves, in order (no index array needed).
_IDENTITY = None


def _rows(n: int) -> np.ndarray:
    """Row indices ``(n, 1)`` for picking one column per row."""
    return np.arange(n)[:, None]


def _smallest(values: np.ndarray, kk: int) -> np.ndarray:
    """Columns ``(N, kk)`` of each row's ``kk`` smallest ``values`` ``(N, W)``, smallest first
    (ties by column: a stable sort)."""
    w = values.shape[1]
    if kk < w and w > SMALL_SORT:
        part = np.argpartition(values, kk - 1, axis=1)[:, :kk]
        rows = _rows(len(values))
        return part[rows, np.argsort(values[rows, part], axis=1, kind="stable")]
    return np.argsort(values, axis=1, kind="stable")[:, :kk]  # few: one sort beats partition + sort


def _padded(k: int, ids: np.ndarray, off: np.ndarray, dist: np.ndarray):
    """``(ids, off, dist)`` for ``kk <= k`` found, padded to ``k`` columns with ``-1`` / 0 / ``inf``."""
    n, kk = ids.shape
    if kk == k:
        return ids, off, dist
    idx = np.full((n, k), -1, dtype=np.intp)
    full_off = np.zeros((n, k, 2))
    full_dist = np.full((n, k), np.inf)
    idx[:, :kk], full_off[:, :kk], full_dist[:, :kk] = ids, off, dist
    return idx, full_off, full_dist


class Obstacles:
    """A level's static obstacles, prepared once for :func:`nearest_obstacles`: circle centres and
    radii, and the edges of the polygon and segment obstacles (``shaped``, any objects with the
    :class:`pfarena.level.Obstacle` fields ``shape``, ``points`` and ``thickness``).

    Obstacle ``j`` is circle ``j`` for ``j < n_circles`` and ``shaped[j - n_circles]`` after.
    :attr:`disc_radii` is, per obstacle, the radius of the disc that :func:`nearest_obstacles`
    reports it as: a circle's radius, half a wall's thickness, 0 for a polygon.

    ``bounds``: ``(x0, y0, x1, y1)``, the region the query points keep to (a level's world). With
    it, the circles' candidates are tabled once per cell of a grid over that region
    (a candidate grid), so that a query ranks a few circles per point rather than all of
    them; a point outside the region is answered without the grid. The answers are the same.
    """

    def __init__(self, centres, radii, shaped=(), bounds=None):
        self.centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
        self.radii = np.asarray(radii, dtype=np.float64).reshape(-1)
        self.n_circles = len(self.centres)
        self.shaped = tuple(shaped)
        a, b, owner, half, poly = [], [], [], [], []
        for j, o in enumerate(self.shaped):
            pts = np.asarray(o.points, dtype=np.float64).reshape(-1, 2)
            closed = o.shape == "polygon"
            ea, eb = (pts, np.roll(pts, -1, axis=0)) if closed else (pts[:-1], pts[1:])
            a.append(ea)
            b.append(eb)
            owner.append(np.full(len(ea), j, dtype=np.intp))
            half.append(0.0 if closed else 0.5 * float(o.thickness))
            poly.append(closed)
        self.edge_a = np.concatenate(a) if a else np.empty((0, 2))
        self.edge_b = np.concatenate(b) if b else np.empty((0, 2))
        self.edge_owner = np.concatenate(owner) if owner else np.empty(0, dtype=np.intp)
        self.starts = np.flatnonzero(np.r_[True, self.edge_owner[1:] != self.edge_owner[:-1]]) if a else \
            np.empty(0, dtype=np.intp)
        self.half = np.array(half, dtype=np.float64)
        self.is_polygon = np.array(poly, dtype=bool)
        self.disc_radii = np.concatenate([self.radii, self.half])
        ab = self.edge_b - self.edge_a
        self._ab = ab
        self._len2 = np.einsum("ej,ej->e", ab, ab)
        # edges of the polygons only, for the even-odd inside test
        self._pe = np.flatnonzero(self.is_polygon[self.edge_owner]) if a else np.empty(0, dtype=np.intp)
        self.tree = None
        self.bounds = None if bounds is None else tuple(float(v) for v in bounds)
        self._grids: dict = {}

    def candidate_grid(self, kk: int):
        """The candidate grid for the ``kk`` nearest circles, built on first use; None
        where a grid would not pay (no bounds, shaped obstacles, or few circles)."""
        if kk not in self._grids:
            grid = None
            if self.bounds is not None and not self.shaped and self.n_circles >= max(GRID_MIN_CIRCLES, 2 * kk + 2):
                grid = _CandidateGrid(self.centres, self.radii, kk, self.bounds)
                if grid.width * 2 > self.n_circles:  # cells see most circles: ranking them all costs no more
                    grid = None
            self._grids[kk] = grid
        return self._grids[kk]

    def __len__(self) -> int:
        return self.n_circles + len(self.shaped)

    def shaped_clearance(self, points: np.ndarray):
        """Clearance ``(N, S)`` of ``points`` (as points) from each shaped obstacle's surface
        (negative inside a polygon) and the offsets ``(N, S, 2)`` from each point to the nearest
        point of the polygon's boundary or of the wall's centreline."""
        p = points
        n, s = len(p), len(self.shaped)
        ap = p[:, None, :] - self.edge_a[None]  # (N, E, 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(self._len2 > 0, np.einsum("nej,ej->ne", ap, self._ab) / self._len2, 0.0)
        np.clip(t, 0.0, 1.0, out=t)
        rel = self.edge_a[None] + t[..., None] * self._ab[None] - p[:, None, :]  # nearest point - p
        d2 = np.einsum("nej,nej->ne", rel, rel)
        best = np.minimum.reduceat(d2, self.starts, axis=1)  # (N, S)
        e = np.arange(d2.shape[1])
        first = np.minimum.reduceat(np.where(d2 == best[:, self.edge_owner], e, d2.shape[1]), self.starts, axis=1)
        off = np.take_along_axis(rel, first[..., None], axis=1)  # (N, S, 2)
        clear = np.sqrt(best) - self.half
        if self._pe.size:  # inside a polygon: the even-odd rule over its edges, counted per polygon
            va, vb = self.edge_a[self._pe], self.edge_b[self._pe]
            py = p[:, 1:2]
            crosses = (va[None, :, 1] > py) != (vb[None, :, 1] > py)
            with np.errstate(invalid="ignore", divide="ignore"):
                x_at = va[None, :, 0] + (py - va[None, :, 1]) * (vb[None, :, 0] - va[None, :, 0]) / \
                    (vb[None, :, 1] - va[None, :, 1])
            hits = (crosses & (p[:, 0:1] < x_at)).astype(np.intp)
            count = np.zeros((n, s), dtype=np.intp)
            np.add.at(count.T, self.edge_owner[self._pe], hits.T)
            inside = count % 2 == 1
            clear = np.where(inside, -clear, clear)
        return clear, off


#: A candidate grid only for levels with at least this many circles (below, ranking all is cheap).
GRID_MIN_CIRCLES = 12
#: Cells in a candidate grid: about this many per circle, at most GRID_MAX_CELLS.
GRID_CELLS_PER_CIRCLE = 8
GRID_MAX_CELLS = 16384


class _CandidateGrid:
    """Per cell of a uniform grid over ``bounds``, the circles that can be among the ``kk``
    nearest by clearance to some point of the cell (ascending index, padded with the index
    ``M`` of a sentinel circle at infinity).

    Circle ``j``'s clearance over a cell lies between ``L_j`` (from the cell's nearest point) and
    ``U_j`` (from its farthest corner). Every point of the cell has ``kk`` circles within the
    ``kk``-th smallest ``U``, ``T``, so a circle with ``L_j > T`` is never among its ``kk``
    nearest, nor tied with the ``kk``-th (a small margin covers rounding and points a rounding
    error outside their cell).
    """

    def __init__(self, centres, radii, kk: int, bounds):
        x0, y0, x1, y1 = bounds
        m = len(centres)
        w, h = max(x1 - x0, 1e-9), max(y1 - y0, 1e-9)
        cells = min(GRID_MAX_CELLS, GRID_CELLS_PER_CIRCLE * m)
        size = max(np.sqrt(w * h / cells), 1e-9)
        self.nx, self.ny = max(1, int(np.ceil(w / size))), max(1, int(np.ceil(h / size)))
        self.x0, self.y0, self.inv = x0, y0, 1.0 / size
        bx = x0 + size * np.arange(self.nx + 1)
        by = y0 + size * np.arange(self.ny + 1)
        cx, cy = centres[:, 0], centres[:, 1]
        near_x, far_x = _spans(bx, cx)  # (nx, M)
        near_y, far_y = _spans(by, cy)  # (ny, M)
        margin = 1e-9 * (1.0 + w + h + float(np.abs(radii).max()))
        rows = []
        for iy in range(self.ny):  # a row of cells at a time: (nx, M) temporaries, whatever the grid
            low = np.hypot(near_y[iy], near_x) - radii  # (nx, M): clearance from each cell's nearest point
            high = np.hypot(far_y[iy], far_x) - radii  # ... and its farthest corner
            t = np.partition(high, kk - 1, axis=1)[:, kk - 1]
            keep = low <= (t + margin)[:, None]
            width = int(keep.sum(axis=1).max())
            order = np.argsort(~keep, axis=1, kind="stable")[:, :width]  # the kept circles first, ascending
            rows.append(np.where(np.take_along_axis(keep, order, axis=1), order, m))
        self.width = max(r.shape[1] for r in rows)
        #: ``(cells, width)``: cell ``iy * nx + ix``'s candidates, padded with ``M``
        self.cand = np.concatenate([np.pad(r, ((0, 0), (0, self.width - r.shape[1])), constant_values=m)
                                    for r in rows])
        # per cell, its candidates' centre coordinates and radii (cells, width) each, gathered once
        self.cx, self.cy = np.r_[cx, np.inf][self.cand], np.r_[cy, np.inf][self.cand]
        self.r = np.r_[radii, 0.0][self.cand]
        self.origin = np.array([x0, y0])
        self._row_starts: dict = {}

    def row_starts(self, n: int) -> np.ndarray:
        """``(n, 1)``: where each of n rows of ``width`` columns starts in the flattened array."""
        starts = self._row_starts.get(n)
        if starts is None:
            starts = self._row_starts[n] = np.arange(n)[:, None] * self.width
        return starts

    def cells(self, p: np.ndarray):
        """Each point's cell ``(N,)``, or None if a point is outside the grid (or not finite)."""
        f = (p - self.origin) * self.inv
        high = f.max(axis=0)
        if not (f.min() >= 0.0 and high[0] < self.nx and high[1] < self.ny):  # (a NaN fails too)
            return None
        ij = f.astype(np.intp)
        return ij[:, 1] * self.nx + ij[:, 0]


def _spans(edges: np.ndarray, c: np.ndarray):
    """Along one axis, per cell (between consecutive ``edges``) and circle centre coordinate ``c``:
    the distance to the cell's nearest point and to its farthest side, ``(cells, M)`` each."""
    lo, hi = edges[:-1, None] - c[None, :], c[None, :] - edges[1:, None]
    return np.maximum(np.maximum(lo, hi), 0.0), np.maximum(np.abs(lo), np.abs(hi))


def _nearest_circles_by_grid(p: np.ndarray, kk: int, grid: _CandidateGrid):
    """``(ids (N, kk), clearances (N, kk))`` of the ``kk`` nearest circles from the grid's
    candidates, or None when a point is off the grid or two of its kk + 1 nearest have equal
    clearances (the full ranking then decides, as it always has: the order of ties is its own)."""
    cell = grid.cells(p)
    if cell is None:
        return None
    # the same arithmetic as the full ranking, element by element: the same clearances, bit for bit
    dx = grid.cx[cell]
    dx -= p[:, 0:1]
    dy = grid.cy[cell]
    dy -= p[:, 1:2]
    cl = dx * dx
    dy *= dy
    cl += dy
    np.sqrt(cl, out=cl)
    cl -= grid.r[cell]
    flat = _smallest(cl, min(kk + 1, grid.width))
    flat += grid.row_starts(len(p))
    v = cl.take(flat)
    if (v[:, 1:] == v[:, :-1]).any():  # a tie among the kk + 1 nearest
        return None
    return grid.cand[cell].take(flat[:, :kk]), v[:, :kk]


def nearest_obstacle_ids(points: np.ndarray, k: int, obstacles: Obstacles) -> np.ndarray:
    """Only the index ``(N, k)`` of :func:`nearest_obstacles` (the same, ``-1`` where missing)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    kk = min(k, len(obstacles))
    grid = obstacles.candidate_grid(kk) if kk > 0 and len(p) else None
    found = _nearest_circles_by_grid(p, kk, grid) if grid is not None else None
    if found is None:
        return nearest_obstacles(p, k, obstacles)[0]
    return found[0] if kk == k else _padded(k, found[0], np.zeros((len(p), kk, 2)), found[1])[0]


def nearest_obstacles(points: np.ndarray, k: int, obstacles: Obstacles):
    """The ``k`` obstacles nearest to each of ``points`` ``(N, 2)`` by clearance, the distance from
    the point to the obstacle's surface (of any shape: :class:`Obstacles`), nearest first.

    Each obstacle is reported as the disc that touches the point's nearest part of it: a circle
    as its centre and radius, a wall as the nearest point of its centreline and half its thickness,
    a polygon as the nearest point of its boundary and radius 0 (``Obstacles.disc_radii``). So for
    every shape, ``clearance = |offset| - disc radius`` (a point inside a polygon gets a negative
    clearance, and the offset to the polygon's nearest edge). Returns ``(index (N, k), offset
    (N, k, 2), clearance (N, k))``; missing rows (fewer than ``k`` obstacles) are ``-1`` / 0 /
    ``inf``.

    >>> import numpy as np
    >>> from types import SimpleNamespace as O
    >>> wall = O(shape="segment", points=((2.0, -20.0), (2.0, -1.0)), thickness=0.5)
    >>> obs = Obstacles([[0.0, 3.0]], [0.5], [wall])  # a circle and a long wall (obstacle 1)
    >>> idx, off, clear = nearest_obstacles(np.array([[0.0, 0.0]]), 2, obs)
    >>> idx.tolist(), off.tolist(), clear.round(6).tolist()
    ([[1, 0]], [[[2.0, -1.0], [0.0, 3.0]]], [[1.986068, 2.5]])
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n, mc, ms = len(p), obstacles.n_circles, len(obstacles.shaped)
    m = mc + ms
    kk = min(k, m)
    if kk <= 0 or n == 0:
        return _padded(k, np.zeros((n, 0), dtype=np.intp), np.zeros((n, 0, 2)), np.zeros((n, 0)))
    grid = obstacles.candidate_grid(kk)
    if grid is not None:
        found = _nearest_circles_by_grid(p, kk, grid)
        if found is not None:
            ids, clear = found
            return _padded(k, ids, obstacles.centres[ids] - p[:, None, :], clear)
    parts_c, parts_i = [], []
    if mc:  # candidate circles: clearance and index (_IDENTITY: column j is circle j)
        c = obstacles.centres
        if n * mc <= OBSTACLE_DENSE_LIMIT or mc <= kk:
            dx, dy = c[:, 0][None, :] - p[:, 0:1], c[:, 1][None, :] - p[:, 1:2]  # (N, Mc) each
            ci = _IDENTITY if not ms else np.broadcast_to(np.arange(mc), (n, mc))
            radii = obstacles.radii
        else:  # a KD-tree over the centres: enough candidates that the kk best by clearance are among them
            if obstacles.tree is None:
                from scipy.spatial import cKDTree

                obstacles.tree = cKDTree(c)
            spread = float(obstacles.radii.max() - obstacles.radii.min())
            q = kk
            while True:
                d, ci = obstacles.tree.query(p, k=q)
                d, ci = d.reshape(n, q), ci.reshape(n, q)
                cl = d - obstacles.radii[ci]
                kth = np.partition(cl, kk - 1, axis=1)[:, kk - 1]
                if q == mc or (d[:, -1] >= kth + spread + obstacles.radii.min()).all():
                    break  # any farther centre has a clearance above the kk-th best
                q = min(mc, 2 * q)
            dx, dy = c[ci, 0] - p[:, 0:1], c[ci, 1] - p[:, 1:2]
            radii = obstacles.radii[ci]
        parts_i.append(ci)
        parts_c.append(np.sqrt(dx * dx + dy * dy) - radii)
    if ms:
        sc, so = obstacles.shaped_clearance(p)
        parts_c.append(sc)
        parts_i.append(np.broadcast_to(np.arange(mc, m), (n, ms)))
    cl = np.concatenate(parts_c, axis=1) if len(parts_c) > 1 else parts_c[0]
    ci = np.concatenate(parts_i, axis=1) if len(parts_i) > 1 else parts_i[0]
    sel = _smallest(cl, kk)
    rows = _rows(n)
    ids = sel if ci is _IDENTITY else ci[rows, sel]
    # offsets of the chosen ones only: to a circle's centre, or to a shape's nearest point
    off = np.zeros((n, kk, 2))
    if mc:
        off = c[np.minimum(ids, mc - 1)] - p[:, None, :]
    if ms:
        shaped = ids >= mc
        off[shaped] = so[np.broadcast_to(rows, ids.shape)[shaped], ids[shaped] - mc]
    return _padded(k, ids, off, cl[rows, sel])
