"""Potentials and their analytic gradients, vectorised over points ``(K, 2)``.

Pure numpy (plus scipy's KD-tree for neighbour search); nothing here knows about robots,
batteries or pymunk. The controller calls these with N robot positions and the renderer with
every pixel of a frame.

The terms, with ``d = |p - c|``:

* obstacle Gaussian (eq. 1):   ``A * exp(-d^2 / (2 sigma^2))``
* robot Gaussian (eq. 17):     ``(A/5) * exp(-d^2 / (sigma^2/16))`` -- the same function with
  another amplitude and denominator, see :func:`gaussian_potential`
* attractor (eqs. 2 and 3):    ``k * d^2 - w / (d^2 + eps^2)``, with ``k = alpha`` for a goal and
  ``k = gamma_i = beta / B_i`` for a charger, see :func:`attractor_potential`.

Two corrections to the paper (see docs/paper-notes.md):

* The gradient of ``-w/d^2`` is ``+2 w (p - c) / d^4``; the paper's eqs. 7-8 print ``/d^3``.
* ``-w/d^2`` is singular at the target. We soften it to ``-w/(d^2 + eps^2)``, whose gradient
  ``2 w (p - c) / (d^2 + eps^2)^2`` is zero (finite) exactly on the target and is bounded by
  ``w * 3*sqrt(3) / (8 eps^3)`` everywhere.

Gaussians are cut off at the radius where they fall below ``tol`` of their peak
(:func:`gaussian_cutoff`). Small problems are evaluated densely; large ones find the centre
within the cutoff of each point with a KD-tree, so cost grows with the number of close pairs,
not with K*M.
"""

from __future__ import annotations

import math

import numpy as np

from . import shapes

#: Above this many point-centre pairs the neighbour search uses a KD-tree instead of dense arrays.
DENSE_PAIR_LIMIT = 1 << 14


def gaussian_cutoff(denom: float, tol: float) -> float:
    """Distance beyond which ``exp(-d^2/denom) < tol``: ``sqrt(denom * ln(1/tol))``."""
    return math.sqrt(denom * math.log(1.0 / tol))


def _as_points(points) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1:
        p = p.reshape(1, 2)
    return p


def close_pairs(points: np.ndarray, centres: np.ndarray, cutoff: float):
    """Indices ``(i, j)`` with ``|points[i] - centres[j]| <= cutoff``, and the offsets
    ``points[i] - centres[j]`` as ``(P, 2)``. Deterministic order (sorted by i, then j)."""
    k, m = len(points), len(centres)
    if k == 0 or m == 0:
        return np.empty(0, np.intp), np.empty(0, np.intp), np.empty((0, 2))
    if k * m <= DENSE_PAIR_LIMIT or not math.isfinite(cutoff):
        diff = points[:, None, :] - centres[None, :, :]
        d2 = np.einsum("kmj,kmj->km", diff, diff)
        i, j = np.nonzero(d2 <= cutoff * cutoff)
        return i, j, diff[i, j]
    from scipy.spatial import cKDTree

    sdm = cKDTree(points).sparse_distance_matrix(cKDTree(centres), cutoff, output_type="ndarray")
    order = np.lexsort((sdm["j"], sdm["i"]))
    i = sdm["i"][order].astype(np.intp)
    j = sdm["j"][order].astype(np.intp)
    return i, j, points[i] - centres[j]


def gaussian_potential(points, centres, amplitude: float, denom: float, tol: float = 0.0) -> np.ndarray:
    """``sum_j amplitude * exp(-|p - c_j|^2 / denom)`` at points ``(K, 2)`` -> ``(K,)``.

    ``denom`` is ``2 sigma^2`` for obstacles (eq. 1) and ``sigma^2/16`` for robots (eq. 17).
    With ``tol > 0`` terms below ``tol * amplitude`` are dropped (see :func:`gaussian_cutoff`).

    >>> float(gaussian_potential([[0.0, 0.0]], [[0.0, 0.0]], 10.0, 2.0)[0])
    10.0
    """
    p = _as_points(points)
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    cut = gaussian_cutoff(denom, tol) if tol > 0 else math.inf
    i, j, diff = close_pairs(p, c, cut)
    vals = amplitude * np.exp(-np.einsum("pj,pj->p", diff, diff) / denom)
    # astype: with no pair at all, bincount returns int64 zeros; the field is always float64.
    return np.bincount(i, weights=vals, minlength=len(p)).astype(np.float64, copy=False)


def gaussian_gradient(points, centres, amplitude: float, denom: float, tol: float = 0.0) -> np.ndarray:
    """Gradient of :func:`gaussian_potential` at points ``(K, 2)`` -> ``(K, 2)``:
    ``sum_j -(2/denom) (p - c_j) * amplitude * exp(-|p - c_j|^2 / denom)``."""
    p = _as_points(points)
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    cut = gaussian_cutoff(denom, tol) if tol > 0 else math.inf
    if len(p) * len(c) <= DENSE_PAIR_LIMIT:
        # Dense fast path (small teams): a handful of whole-array operations, no index lists.
        diff = p[:, None, :] - c[None, :, :]
        d2 = np.einsum("kmj,kmj->km", diff, diff)
        w = np.exp(d2 * (-1.0 / denom))
        w *= -2.0 * amplitude / denom
        if math.isfinite(cut):
            w[d2 > cut * cut] = 0.0
        return np.einsum("km,kmj->kj", w, diff)
    i, j, diff = close_pairs(p, c, cut)
    w = (-2.0 * amplitude / denom) * np.exp(-np.einsum("pj,pj->p", diff, diff) / denom)
    out = np.empty((len(p), 2))
    out[:, 0] = np.bincount(i, weights=w * diff[:, 0], minlength=len(p))
    out[:, 1] = np.bincount(i, weights=w * diff[:, 1], minlength=len(p))
    return out


def gaussian_mix_gradient(points: np.ndarray, centres: np.ndarray, coef: np.ndarray, inv_denom: np.ndarray,
                          cut2: np.ndarray) -> np.ndarray:
    """Dense gradient of a sum of Gaussians with per-centre parameters, ``(K, 2)``.

    Centre j contributes ``coef_j * (p - c_j) * exp(-|p - c_j|^2 * inv_denom_j)`` where
    ``coef_j = -2 A_j / denom_j``, and nothing beyond ``|p - c_j|^2 > cut2_j``. Used by the
    controller to evaluate obstacles (eq. 1) and robots (eq. 17) in one pass for small teams.
    """
    if points.shape[0] * centres.shape[0] <= 256:
        # Tiny problems: fewest numpy calls wins.
        diff = points[:, None, :] - centres[None, :, :]
        d2 = np.einsum("kmj,kmj->km", diff, diff)
        w = np.exp(d2 * -inv_denom)
        w *= coef
        w[d2 > cut2] = 0.0
        return np.einsum("km,kmj->kj", w, diff)
    # Larger ones: x and y kept apart; numpy is several times faster on (K, M) planes than on
    # (K, M, 2) stacks.
    dx = points[:, 0:1] - centres[:, 0]
    dy = points[:, 1:2] - centres[:, 1]
    d2 = dx * dx + dy * dy
    w = np.exp(d2 * -inv_denom)
    w *= coef
    w[d2 > cut2] = 0.0
    out = np.empty((len(points), 2))
    out[:, 0] = (w * dx).sum(1)
    out[:, 1] = (w * dy).sum(1)
    return out


def neighbour_pairs(points: np.ndarray, cutoff: float, tree=None, pairs=None):
    """Pairs ``(i, j)``, both orders, ``i != j``, of points within ``cutoff`` (KD-tree).
    ``pairs``: the tree's ``query_pairs(cutoff, output_type="ndarray")``, when found already.

    The order is deterministic for the same input (the tree is), which keeps sums bit-identical."""
    from scipy.spatial import cKDTree

    if pairs is None:
        tree = cKDTree(points) if tree is None else tree
        pairs = tree.query_pairs(cutoff, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]]).astype(np.intp, copy=False)
    j = np.concatenate([pairs[:, 1], pairs[:, 0]]).astype(np.intp, copy=False)
    return i, j


def attractor_potential(points, targets, strength, well: float = 1.0, eps: float = 0.5) -> np.ndarray:
    """``k * d^2 - w / (d^2 + eps^2)`` with ``d = |p - t|``; -> ``(K,)``.

    ``targets`` is one point ``(2,)`` or one per point ``(K, 2)``; ``strength`` ``k`` is a scalar
    or ``(K,)``. ``eps > 0`` keeps the value finite at ``d = 0`` (the paper's eps is 0).

    >>> float(attractor_potential([[3.0, 4.0]], [0.0, 0.0], 0.05, eps=0.0)[0])
    1.21
    """
    p = _as_points(points)
    diff = p - np.asarray(targets, dtype=np.float64)
    d2 = np.einsum("kj,kj->k", diff, diff)
    return np.asarray(strength) * d2 - well / (d2 + eps * eps)


def attractor_gradient(points, targets, strength, well: float = 1.0, eps: float = 0.5) -> np.ndarray:
    """Gradient of :func:`attractor_potential`: ``2 k (p - t) + 2 w (p - t) / (d^2 + eps^2)^2``.

    The second term is the corrected eq. 7/8 (``d^4``, not ``d^3``, in the unsoftened limit).
    Exactly on the target it is zero, so the force there is finite.

    >>> attractor_gradient([[0.0, 0.0]], [0.0, 0.0], 0.05).tolist()
    [[0.0, 0.0]]
    """
    p = _as_points(points)
    diff = p - np.asarray(targets, dtype=np.float64)
    s = (diff * diff).sum(1)
    s += eps * eps
    s *= s
    coef = np.divide(well, s)
    coef += strength
    coef *= 2.0
    return diff * coef[:, None]


def paper_attractor_gradient(points, targets, strength, well: float = 1.0) -> np.ndarray:
    """The gradient exactly as printed in eqs. 7-8 (``/d^3``) -- wrong; kept to show the typo.

    Not used by the simulator. ``tests/test_field.py`` shows it disagrees with finite differences.
    """
    p = _as_points(points)
    diff = p - np.asarray(targets, dtype=np.float64)
    d = np.sqrt(np.einsum("kj,kj->k", diff, diff))
    with np.errstate(divide="ignore", invalid="ignore"):
        coef = 2.0 * np.asarray(strength) + 2.0 * well / d**3
    return diff * coef[:, None]


def well_gradient_bound(well: float, eps: float) -> float:
    """Largest magnitude of the softened well's gradient, reached at ``d = eps/sqrt(3)``."""
    return well * 3.0 * math.sqrt(3.0) / (8.0 * eps**3)


def nearest(points, centres) -> np.ndarray:
    """Index of the nearest centre ``(M, 2)`` to each point ``(K, 2)`` -> ``(K,)`` (ties: lowest index)."""
    p = _as_points(points)
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    diff = p[:, None, :] - c[None, :, :]
    return np.argmin(np.einsum("kmj,kmj->km", diff, diff), axis=1)


# --------------------------------------------------------------------------------------------
# Clearance-based repulsion (obstacles and walls as functions of the distance to their surface)
# --------------------------------------------------------------------------------------------


def clearance_profile(c, amplitude: float, sigma: float):
    """Value and slope ``dU/dc`` of the clearance repulsion at clearance ``c`` (any shape).

    For ``c >= 0``: ``U = A * exp(-(c + sigma)^2 / (2 sigma^2))``, a Gaussian whose inflection
    point (its steepest place, slope ``-A e^(-1/2) / sigma``) sits on the surface, whatever the
    shape's size. For ``c < 0`` (overlap, which contact physics keeps small) the value continues
    linearly with that steepest slope, so the push out never weakens. ``U`` is C1 everywhere.

    >>> [round(float(x), 6) for x in clearance_profile(np.array([0.0]), 10.0, 1.0)[0]]
    [6.065307]
    """
    c = np.asarray(c, dtype=np.float64)
    u = np.maximum(c, 0.0) + sigma
    e = amplitude * np.exp(u * u * (-0.5 / (sigma * sigma)))
    slope = e * (-u / (sigma * sigma))
    inside = c < 0.0
    if np.any(inside):
        u0 = amplitude * math.exp(-0.5)
        s0 = -u0 / sigma
        e = np.where(inside, u0 + s0 * c, e)
        slope = np.where(inside, s0, slope)
    return e, slope


def clearance_cutoff(sigma: float, tol: float) -> float:
    """Clearance beyond which :func:`clearance_profile` is below ``tol`` of its amplitude."""
    return max(0.0, sigma * math.sqrt(2.0 * math.log(1.0 / tol)) - sigma)


def circle_clearance(points, centres, radii, point_radii=0.0):
    """Clearance of discs of radius ``point_radii`` at ``points`` ``(K, 2)`` from circles
    ``(M, 2)`` of ``radii`` ``(M,)``: ``(K, M)`` surface-to-surface distances (negative when they
    overlap) and the unit outward normals ``(K, M, 2)`` (zero at a circle's exact centre)."""
    p = _as_points(points)
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    diff = p[:, None, :] - c[None, :, :]
    d = np.sqrt(np.einsum("kmj,kmj->km", diff, diff))
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where(d[..., None] > 0, diff / d[..., None], 0.0)
    pr = np.asarray(point_radii, dtype=np.float64)
    clear = d - np.asarray(radii, dtype=np.float64)[None, :] - (pr[:, None] if pr.ndim else pr)
    return clear, n


#: Unit normals of the world's four walls, pointing into the world: left, right, bottom, top.
WALL_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
_WALL_PICK = WALL_NORMALS.T.copy()  # (2, 4): p @ _WALL_PICK = [x, -x, y, -y]


def wall_clearance(points, width: float, height: float, point_radii=0.0):
    """Clearance ``(K, 4)`` of discs at ``points`` from the left, right, bottom and top walls of a
    ``width`` x ``height`` world (negative outside it); the normals are :data:`WALL_NORMALS`."""
    p = _as_points(points)
    pr = np.asarray(point_radii, dtype=np.float64)
    pr = pr[:, None] if pr.ndim else pr
    # [x, -x, y, -y] by a matrix of 0 and +-1 (every product exact, so no rounding), plus the far
    # walls: the same values as [x, width - x, y, height - y] bit for bit, in three array operations
    return (p @ _WALL_PICK + np.array([0.0, width, 0.0, height])) - pr


def circle_repulsion(points, centres, radii, amplitude: float, sigma: float, point_radii=0.0,
                     tol: float = 0.0):
    """Potential ``(K,)`` and gradient ``(K, 2)`` of the clearance repulsion of circles (dense).

    Each circle adds :func:`clearance_profile` of the clearance between it and a disc of radius
    ``point_radii`` at each point; terms beyond :func:`clearance_cutoff` are dropped."""
    p = _as_points(points)
    if len(np.asarray(radii).reshape(-1)) == 0:
        return np.zeros(len(p)), np.zeros((len(p), 2))
    clear, n = circle_clearance(p, centres, radii, point_radii)
    u, slope = clearance_profile(clear, amplitude, sigma)
    if tol > 0:
        far = clear > clearance_cutoff(sigma, tol)
        u = np.where(far, 0.0, u)
        slope = np.where(far, 0.0, slope)
    return u.sum(1), np.einsum("km,kmj->kj", slope, n)


def wall_repulsion(points, width: float, height: float, amplitude: float, sigma: float, point_radii=0.0,
                   tol: float = 0.0):
    """Potential ``(K,)`` and gradient ``(K, 2)`` of the four walls' clearance repulsion."""
    p = _as_points(points)
    if amplitude == 0:
        return np.zeros(len(p)), np.zeros((len(p), 2))
    clear = wall_clearance(p, width, height, point_radii)
    u, slope = clearance_profile(clear, amplitude, sigma)
    if tol > 0:
        far = clear > clearance_cutoff(sigma, tol)
        u = np.where(far, 0.0, u)
        slope = np.where(far, 0.0, slope)
    return u.sum(1), slope @ WALL_NORMALS


def pair_repulsion_gradient(n_points: int, i, normals, clear, amplitude: float, sigma: float) -> np.ndarray:
    """Gradient ``(n_points, 2)`` of the clearance repulsion summed over a pair list: point ``i[p]``
    at clearance ``clear[p]`` along outward normal ``normals[p]`` (the sparse path for large teams)."""
    _, slope = clearance_profile(clear, amplitude, sigma)
    g = np.empty((n_points, 2))
    g[:, 0] = np.bincount(i, weights=slope * normals[:, 0], minlength=n_points)
    g[:, 1] = np.bincount(i, weights=slope * normals[:, 1], minlength=n_points)
    return g


def rotate(vectors: np.ndarray, degrees: float) -> np.ndarray:
    """Vectors ``(K, 2)`` rotated counter-clockwise by ``degrees``."""
    if degrees == 0:
        return vectors
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    out = np.empty_like(vectors)
    out[:, 0] = c * vectors[:, 0] - s * vectors[:, 1]
    out[:, 1] = s * vectors[:, 0] + c * vectors[:, 1]
    return out


def static_field(points, centres, radii, form: str, amplitude: float, sigma: float, tol: float,
                 wall_amplitude: float, width: float, height: float, robot_radius: float = 0.0, shaped=()):
    """Potential ``(K,)`` and gradient ``(K, 2)`` of the obstacles and walls, as a robot of
    ``robot_radius`` centred at each point feels them. ``centres``/``radii``: the circle obstacles,
    with ``form`` ``clearance`` or ``centre`` (eq. 1); ``shaped``: polygon and segment obstacles
    (:class:`pfarena.level.Obstacle`), always in the clearance form. Dense over points x
    obstacles, in chunks of points (renderers pass every pixel)."""
    p = _as_points(points)
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    pot = np.zeros(len(p))
    grad = np.zeros((len(p), 2))
    chunk = max(1, (1 << 20) // max(1, len(c)))
    for a in range(0, len(p), chunk):
        q = p[a:a + chunk]
        if len(c) and amplitude != 0.0:
            if form == "centre":
                denom = 2.0 * sigma * sigma
                pot[a:a + chunk] += gaussian_potential(q, c, amplitude, denom, tol)
                grad[a:a + chunk] += gaussian_gradient(q, c, amplitude, denom, tol)
            else:
                u, g = circle_repulsion(q, c, radii, amplitude, sigma, robot_radius, tol)
                pot[a:a + chunk] += u
                grad[a:a + chunk] += g
        if wall_amplitude != 0.0:
            u, g = wall_repulsion(q, width, height, wall_amplitude, sigma, robot_radius, tol)
            pot[a:a + chunk] += u
            grad[a:a + chunk] += g
        if amplitude != 0.0:
            for o in shaped:
                clear, n = shapes.clearance(o, q, robot_radius)
                u, slope = clearance_profile(clear, amplitude, sigma)
                if tol > 0:
                    far = clear > clearance_cutoff(sigma, tol)
                    u[far] = 0.0
                    slope[far] = 0.0
                pot[a:a + chunk] += u
                grad[a:a + chunk] += slope[:, None] * n
    return pot, grad


def level_static_potential(level, points, robot_radius: float | None = None) -> np.ndarray:
    """The obstacles' and walls' potential ``(K,)`` of a level at ``points`` ``(K, 2)``, for a robot
    of ``robot_radius`` (default: the level's smallest robot, 0 if it has none). Renderers draw it."""
    fp = level.field
    circles = [o for o in level.obstacles if o.shape == "circle"]
    obs = np.array([[o.x, o.y] for o in circles], dtype=np.float64).reshape(-1, 2)
    radii = np.array([o.radius for o in circles], dtype=np.float64)
    if robot_radius is None:
        robot_radius = min((r.radius for r in level.robots), default=0.0)
    return static_field(points, obs, radii, fp.obstacle_form, fp.obstacle_amplitude, fp.obstacle_sigma,
                        fp.cutoff_tolerance, fp.wall_factor * fp.obstacle_amplitude, level.width, level.height,
                        robot_radius, [o for o in level.obstacles if o.shape != "circle"])[0]


def target_fade(points, targets, zone: float):
    """The fade ``s = min(1, (d/zone)^2)`` of the static repulsion near the active target
    (``d = |p - t|``), ``(K,)``, and its gradient ``(K, 2)``. A robot feels ``s * (O + W)``: the
    target stays the minimum of its field even right next to an obstacle or a wall (the
    "goal non-reachable with obstacles nearby" problem of potential fields).

    >>> [float(x) for x in target_fade([[1.0, 0.0], [3.0, 0.0]], [0.0, 0.0], 2.0)[0]]
    [0.25, 1.0]
    """
    p = _as_points(points)
    diff = p - np.asarray(targets, dtype=np.float64)
    d2 = np.einsum("kj,kj->k", diff, diff)
    z2 = zone * zone
    inside = d2 < z2
    fade = np.minimum(d2 / z2, 1.0)  # = d2 / z2 inside (at most 1 there), 1 outside
    dfade = np.where(inside[:, None], diff * (2.0 / z2), 0.0)
    return fade, dfade
