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
    if exclude_self:
        if (j[:, 0] == np.arange(n)).all():  # each point first in its own list: drop that column
            d, j = d[:, 1:], j[:, 1:]
        else:  # coincident points: drop each point's own entry (or the last one)
            me = j == np.arange(n)[:, None]
            me[~me.any(axis=1), -1] = True
            d, j = d[~me].reshape(n, kk), j[~me].reshape(n, kk)
    o = others[j] - points[:, None, :]
    if kk == k:
        return j.astype(np.intp, copy=False), o, d
    idx[:, :kk] = j
    dist[:, :kk] = d
    off[:, :kk] = o
    return idx, off, dist
