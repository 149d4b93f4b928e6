"""Clearance to a shape: the one geometric idea behind obstacle repulsion, walls, the brake, the
free-space grid and drawing. Numpy only.

Three obstacle shapes (:class:`pfarena.level.Obstacle`):

* ``circle``: centre and radius;
* ``polygon``: a simple polygon (either orientation, concave allowed);
* ``segment``: a polyline wall of full width ``thickness`` (a chain of capsules).

:func:`clearance` gives, for discs of radius ``r`` centred at points ``(K, 2)``, the distance from
each disc's surface to the shape's surface ``(K,)`` (negative when they overlap) and the unit
outward normal ``(K, 2)``: the direction in which the clearance grows fastest, i.e. the gradient
of the clearance. :func:`convex_parts` splits a polygon into triangles (ear clipping) for pymunk,
which collides convex shapes only.
"""

from __future__ import annotations

import numpy as np


def _as_points(points) -> np.ndarray:
    return np.asarray(points, dtype=np.float64).reshape(-1, 2)


def segment_distance(points, a, b):
    """Distance ``(K, E)`` from points ``(K, 2)`` to segments ``a[e]``-``b[e]`` ``(E, 2)``, and the
    nearest points on them ``(K, E, 2)``."""
    p = _as_points(points)
    a = _as_points(a)
    b = _as_points(b)
    ab = b - a  # (E, 2)
    len2 = np.einsum("ej,ej->e", ab, ab)
    ap = p[:, None, :] - a[None, :, :]  # (K, E, 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(len2 > 0, np.einsum("kej,ej->ke", ap, ab) / len2, 0.0)
    np.clip(t, 0.0, 1.0, out=t)
    near = a[None, :, :] + t[..., None] * ab[None, :, :]
    diff = p[:, None, :] - near
    return np.sqrt(np.einsum("kej,kej->ke", diff, diff)), near


def inside_polygon(points, vertices) -> np.ndarray:
    """Whether each point ``(K, 2)`` lies inside the polygon ``(V, 2)`` (even-odd rule), ``(K,)``."""
    p = _as_points(points)
    v = _as_points(vertices)
    w = np.roll(v, -1, axis=0)
    py = p[:, 1:2]
    crosses = (v[None, :, 1] > py) != (w[None, :, 1] > py)  # (K, V)
    with np.errstate(invalid="ignore", divide="ignore"):
        x_at = v[None, :, 0] + (py - v[None, :, 1]) * (w[None, :, 0] - v[None, :, 0]) / (w[None, :, 1] - v[None, :, 1])
    hits = crosses & (p[:, 0:1] < x_at)
    return (np.count_nonzero(hits, axis=1) % 2) == 1


def _edges(obstacle):
    pts = np.asarray(obstacle.points, dtype=np.float64)
    if obstacle.shape == "polygon":
        return pts, np.roll(pts, -1, axis=0)
    return pts[:-1], pts[1:]


def clearance(obstacle, points, radius=0.0):
    """Clearance ``(K,)`` of discs of ``radius`` (scalar or ``(K,)``) at ``points`` ``(K, 2)`` from
    the obstacle's surface, and the unit outward normals ``(K, 2)``."""
    p = _as_points(points)
    r = np.asarray(radius, dtype=np.float64)
    if obstacle.shape == "circle":
        diff = p - np.array([obstacle.x, obstacle.y])
        d = np.hypot(diff[:, 0], diff[:, 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            n = np.where(d[:, None] > 0, diff / d[:, None], 0.0)
        return d - obstacle.radius - r, n
    a, b = _edges(obstacle)
    dist, near = segment_distance(p, a, b)
    k = np.argmin(dist, axis=1)
    rows = np.arange(len(p))
    d = dist[rows, k]
    diff = p - near[rows, k]
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where(d[:, None] > 0, diff / d[:, None], 0.0)
    if obstacle.shape == "polygon":
        inside = inside_polygon(p, obstacle.points)
        d = np.where(inside, -d, d)
        n = np.where(inside[:, None], -n, n)
        return d - r, n
    return d - 0.5 * obstacle.thickness - r, n


def polygon_area(vertices) -> float:
    """Signed area (positive counter-clockwise) of a polygon ``(V, 2)``."""
    v = _as_points(vertices)
    w = np.roll(v, -1, axis=0)
    return 0.5 * float(np.sum(v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]))


def convex_parts(vertices) -> list[list[tuple[float, float]]]:
    """Triangles covering a simple polygon (ear clipping), counter-clockwise, for pymunk."""
    v = [tuple(map(float, q)) for q in _as_points(vertices)]
    if polygon_area(v) < 0:
        v = v[::-1]
    idx = list(range(len(v)))
    tris = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    guard = 0
    while len(idx) > 3 and guard < 10 * len(v) ** 2:
        guard += 1
        for k in range(len(idx)):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            a, b, c = v[i0], v[i1], v[i2]
            if cross(a, b, c) <= 1e-12:
                continue  # reflex or degenerate corner: not an ear
            tri = np.array([a, b, c])
            others = [v[j] for j in idx if j not in (i0, i1, i2)]
            if others and np.any(inside_polygon(np.array(others), tri)):
                continue
            tris.append([a, b, c])
            del idx[k]
            break
        else:
            break  # no ear found (self-intersecting input): give up on the rest
    if len(idx) == 3 and cross(*(v[j] for j in idx)) > 1e-12:  # (three collinear corners cover nothing)
        tris.append([v[j] for j in idx])
    return tris


def is_simple(vertices) -> bool:
    """True if no two non-adjacent edges of the polygon ``(V, 2)`` cross or touch."""
    v = _as_points(vertices)
    n = len(v)
    a, b = v, np.roll(v, -1, axis=0)
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue
            if _segments_meet(a[i], b[i], a[j], b[j]):
                return False
    return True


def _segments_meet(p1, p2, q1, q2) -> bool:
    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    o1, o2, o3, o4 = orient(p1, p2, q1), orient(p1, p2, q2), orient(q1, q2, p1), orient(q1, q2, p2)
    if o1 != o2 and o3 != o4:
        return True

    def on(a, b, c):
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    return ((o1 == 0 and on(p1, p2, q1)) or (o2 == 0 and on(p1, p2, q2)) or (o3 == 0 and on(q1, q2, p1))
            or (o4 == 0 and on(q1, q2, p2)))


def thin_size(obstacle) -> float:
    """The obstacle's thinnest dimension's half (world units), for the substep rule: the radius of
    a circle, half a segment's thickness, or the smallest inradius of a polygon's triangles."""
    if obstacle.shape == "circle":
        return obstacle.radius
    if obstacle.shape == "segment":
        return 0.5 * obstacle.thickness
    best = np.inf
    for tri in convex_parts(obstacle.points):
        t = np.array(tri)
        sides = np.hypot(*(t - np.roll(t, -1, axis=0)).T).sum()
        area = abs(polygon_area(t))
        if sides > 0 and area > 0:
            best = min(best, 2.0 * area / sides)
    return float(best)
