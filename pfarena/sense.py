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


def nearest(points: np.ndarray, k: int, others: np.ndarray | None = None, exclude_self: bool = False,
            tree=None):
    """The ``k`` nearest of ``others`` ``(M, 2)`` (default: ``points`` themselves) to each of
    ``points`` ``(N, 2)``, by centre distance, nearest first.

    Returns ``(index (N, k) intp, offset (N, k, 2) = other - point, distance (N, k))``. With
    ``exclude_self`` (``others`` is ``points``) a point is never its own neighbour. ``tree`` is a
    prebuilt ``cKDTree`` over ``others`` (static obstacles), used when the sets are large.
    """
    points = np.asarray(points, dtype=np.float64)
    if others is None:
        others = points
    n, m = len(points), len(others)
    idx = np.full((n, k), -1, dtype=np.intp)
    dist = np.full((n, k), np.inf)
    off = np.zeros((n, k, 2))
    avail = m - (1 if exclude_self else 0)
    kk = min(k, avail)
    if kk <= 0 or n == 0:
        return idx, off, dist
    if n * m <= DENSE_LIMIT:
        # squared distances by one matrix product (|p|^2 + |q|^2 - 2 p.q): they only rank the
        # neighbours; the offsets and distances returned are computed exactly from the centres
        d2 = np.einsum("ij,ij->i", points, points)[:, None] + np.einsum("ij,ij->i", others, others)[None, :]
        d2 -= 2.0 * (points @ others.T)
        if exclude_self:
            np.fill_diagonal(d2, np.inf)
        if kk < m:
            part = np.argpartition(d2, kk - 1, axis=1)[:, :kk]
            dp = np.take_along_axis(d2, part, axis=1)
            sel = np.take_along_axis(part, np.argsort(dp, axis=1, kind="stable"), axis=1)
        else:
            sel = np.argsort(d2, axis=1, kind="stable")[:, :kk]
        o = others[sel] - points[:, None, :]
        idx[:, :kk] = sel
        off[:, :kk] = o
        dist[:, :kk] = np.sqrt(np.einsum("nkj,nkj->nk", o, o))
        return idx, off, dist
    if tree is None:
        from scipy.spatial import cKDTree

        tree = cKDTree(others)
    q = kk + (1 if exclude_self else 0)
    d, j = tree.query(points, k=q)
    d, j = d.reshape(n, q), j.reshape(n, q)
    if exclude_self:  # drop each point's own entry (or the last one, for coincident points)
        me = j == np.arange(n)[:, None]
        me[~me.any(axis=1), -1] = True
        d, j = d[~me].reshape(n, kk), j[~me].reshape(n, kk)
    idx[:, :kk] = j
    dist[:, :kk] = d
    off[:, :kk] = others[j] - points[:, None, :]
    return idx, off, dist


class StaticNeighbours:
    """The ``k`` nearest of fixed ``centres`` ``(M, 2)`` (obstacles) to points that move a little
    each step: exact, and cheaper per step than a KD-tree query.

    Each point keeps candidates: its ``K = k + spare`` nearest centres at its last refresh, and the
    refresh position. While it is less than half the gap between its k-th and (K+1)-th distance
    away from there, its k nearest are among the candidates (triangle inequality), so only the
    candidates are measured; a point that moved further is refreshed with the tree.
    """

    def __init__(self, centres: np.ndarray, k: int, spare: int = 4):
        self.source = centres
        self.centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
        m = len(self.centres)
        self.k = k
        self.kk = min(k, m)
        self.big = min(self.kk + spare, m)
        self.tree = None
        if m:
            from scipy.spatial import cKDTree

            self.tree = cKDTree(self.centres)
        self.ref = None
        self.cand = None
        self.slack2 = None

    def _refresh(self, rows: np.ndarray, points: np.ndarray) -> None:
        pts = points[rows]
        r = len(pts)
        m = len(self.centres)
        q = self.big + 1 if self.big < m else self.big
        d, j = self.tree.query(pts, k=q)
        d, j = d.reshape(r, q), j.reshape(r, q)
        self.cand[rows] = j[:, :self.big]
        if self.big < m:
            slack = 0.5 * (d[:, self.big] - d[:, self.kk - 1])
            self.slack2[rows] = np.where(slack > 0, slack * slack, -1.0)  # a tie: refresh every time
        else:
            self.slack2[rows] = np.inf
        self.ref[rows] = pts

    def query(self, points: np.ndarray):
        """As :func:`nearest` ``(points, k, centres)``: ``(index, offset, distance)``."""
        points = np.asarray(points, dtype=np.float64)
        n, k, kk = len(points), self.k, self.kk
        idx = np.full((n, k), -1, dtype=np.intp)
        dist = np.full((n, k), np.inf)
        off = np.zeros((n, k, 2))
        if kk == 0 or n == 0:
            return idx, off, dist
        if self.ref is None or len(self.ref) != n:
            self.ref = np.empty((n, 2))
            self.cand = np.empty((n, self.big), dtype=np.intp)
            self.slack2 = np.empty(n)
            self._refresh(np.arange(n), points)
        else:
            moved = points - self.ref
            stale = np.einsum("ij,ij->i", moved, moved) >= self.slack2
            if np.count_nonzero(stale):
                self._refresh(np.flatnonzero(stale), points)
        o = self.centres[self.cand] - points[:, None, :]
        d2 = np.einsum("nkj,nkj->nk", o, o)
        if kk < self.big:
            part = np.argpartition(d2, kk - 1, axis=1)[:, :kk]
            order = np.take_along_axis(part, np.argsort(np.take_along_axis(d2, part, axis=1), axis=1,
                                                        kind="stable"), axis=1)
        else:
            order = np.argsort(d2, axis=1, kind="stable")[:, :kk]
        idx[:, :kk] = np.take_along_axis(self.cand, order, axis=1)
        off[:, :kk] = np.take_along_axis(o, order[..., None], axis=1)
        dist[:, :kk] = np.sqrt(np.take_along_axis(d2, order, axis=1))
        return idx, off, dist
