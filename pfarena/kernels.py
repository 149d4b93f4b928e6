"""Compiled kernels for a control step's many small array passes, with numba when it is installed:
the path guide's grid look-ups, the small-team field, the safety brake, the step's clip and
smoothing, the drive's lead, what a step's motion does to each robot (odometer, battery, arrival
and stall tests) and the check of the cached modes and targets.

A small team's control step is dominated by fixed per-call costs, not by arithmetic: the path
guide's line-of-sight test (:meth:`pfarena.navgrid.NavGrid.line_blocked`) is a few dozen numpy
calls per window of samples, for five robots as for five thousand, and the bookkeeping after the
physics was some forty numpy calls on arrays of five. These kernels do the same work in one call
each, element by element in the same order and with the same floating-point operations, so their
answers are the numpy versions' bit for bit (``tests/test_kernels.py`` compares each with its
numpy version on random cases, and a run is the same with ``PFARENA_NUMBA=0``). ``exp``, which
numba does not round as numpy does, stays in numpy: the small-team field is three compiled calls
around numpy's ``exp``.

numba is optional: without it (or with the environment variable ``PFARENA_NUMBA=0``) the numpy
versions run, with the same results. Compiled code is cached next to this module, so the
compilation (about a second) happens once per install.
"""

from __future__ import annotations

import math
import os

import numpy as np

_state: dict = {}

#: The empty mask the kernels take for "no robot" where a bool ``(N,)`` mask is optional (no robot
#: escaping, busy or held; for the guide, every robot moving). Never written; left writeable so the
#: kernels keep one compiled signature for it and for the masks it stands in for.
NO_MASK = np.zeros(0, dtype=bool)


def enabled() -> bool:
    """Whether the compiled kernels are in use: numba imports, and ``PFARENA_NUMBA`` is not ``0``.
    numba is imported on the first call only, so commands that never step a run do not pay for it."""
    if "numba" not in _state:
        nb = None
        if os.environ.get("PFARENA_NUMBA", "1").strip().lower() not in ("0", "no", "off", "false"):
            try:
                import numba as nb
            except ImportError:  # pragma: no cover - depends on the environment
                nb = None
        _state["numba"] = nb
    return _state["numba"] is not None


def _deferring(compile_for_args):
    """numba's compile-on-first-call (and its cache load) with Ctrl-C and SIGTERM held until it is
    done: a signal raised inside numba's compiler leaves the kernel half-built ("no compiled object
    yet"), so the command would fail instead of stopping cleanly. The dispatcher calls this only
    when no compiled version fits the arguments, so a step pays nothing for it."""
    from .output import signals_deferred

    def deferred(*args, **kws):
        with signals_deferred():
            return compile_for_args(*args, **kws)

    return deferred


def kernel(name: str):
    """The compiled kernel ``name`` (a function ``_name`` of this module), or None without numba."""
    fn = _state.get(name)
    if fn is None:
        if not enabled():
            return None
        njit = _state["numba"].njit
        if "helpers" not in _state:  # the kernels' own helpers, compiled once (numba calls them inline)
            for helper in _HELPERS:
                if not hasattr(globals()[helper], "py_func"):  # not compiled yet
                    globals()[helper] = _compiled(njit, globals()[helper])
            _state["helpers"] = True
        py = globals()["_" + name]
        fn = _state[name] = _compiled(njit, py)
    return fn


def _compiled(njit, py):
    """``py`` compiled by numba, cached on disk where it can be, its compilation signal-safe."""
    try:
        fn = njit(cache=True, nogil=True)(py)
    except RuntimeError:  # no writable place for numba's cache: compile in each process instead
        fn = njit(nogil=True)(py)
    fn._compile_for_args = _deferring(fn._compile_for_args)
    return fn


def _segment_blocked(ax, ay, dx, dy, ln, skip, h, blocked):  # pragma: no cover - compiled
    """Whether the segment from ``(ax, ay)`` along ``(dx, dy)`` (of length ``ln``) crosses a
    blocked cell: samples every half cell from ``skip`` to ``ln - skip``
    (:meth:`NavGrid.line_blocked`)."""
    ny, nx = blocked.shape
    ds = 0.5 * h
    sp = ln - 2.0 * skip
    if not sp > 0:
        return False
    n = np.intp(np.floor(sp / ds)) + 1
    if n * ds <= sp:
        n += 1
    if (n - 1) * ds > sp:
        n -= 1
    for s in range(n):
        u = (skip + s * ds) / ln
        i = np.intp((ax + u * dx) / h)
        j = np.intp((ay + u * dy) / h)
        i = min(max(i, 0), nx - 1)
        j = min(max(j, 0), ny - 1)
        if blocked[j, i]:
            return True
    return False


def _downhill_at(px, py, stack, f, h, reach):  # pragma: no cover - compiled
    """From ``(px, py)`` on field ``f`` of ``stack``: the cell within ``reach`` cells of its own
    (row-major order, first minimum) with the lowest value, as ``(ok, hx, hy)``, the unit vector to
    its centre; ``ok`` False where that value is not finite or the centre is the point itself."""
    ny, nx = stack.shape[1], stack.shape[2]
    i0 = min(max(np.intp(px / h), 0), nx - 1)
    j0 = min(max(np.intp(py / h), 0), ny - 1)
    bj = min(max(j0 - reach, 0), ny - 1)
    bi = min(max(i0 - reach, 0), nx - 1)
    best = stack[f, bj, bi]
    for dj in range(-reach, reach + 1):
        j = min(max(j0 + dj, 0), ny - 1)
        for di in range(-reach, reach + 1):
            i = min(max(i0 + di, 0), nx - 1)
            v = stack[f, j, i]
            if v < best:
                best, bj, bi = v, j, i
    if not np.isfinite(best):
        return False, 0.0, 0.0
    vx = (bi + 0.5) * h - px
    vy = (bj + 0.5) * h - py
    norm = math.hypot(vx, vy)
    if not norm > 1e-9:
        return False, 0.0, 0.0
    return True, vx / norm, vy / norm


#: Plain functions the kernels call; compiled before the first kernel is.
_HELPERS = ("_segment_blocked", "_downhill_at", "_settle_row")


def _line_blocked(a, b, length, skip, h, blocked, out):  # pragma: no cover - compiled
    """:meth:`NavGrid.line_blocked` for segments ``a`` -> ``b`` ``(K, 2)`` of ``length`` ``(K,)``:
    ``out[k]`` True when a sample lands in a blocked cell."""
    for k in range(a.shape[0]):
        out[k] = _segment_blocked(a[k, 0], a[k, 1], b[k, 0] - a[k, 0], b[k, 1] - a[k, 1], length[k], skip, h,
                                  blocked)


def _headings(p, t, sel, stack, frows, h, reach, heading, point):  # pragma: no cover - compiled
    """:meth:`NavGrid.downhill` and :meth:`NavGrid.guide_points`: for each robot ``r`` of ``sel``
    at ``p[r]`` (field ``frows[r]`` of ``stack``), ``heading[r]`` the unit vector toward the lowest
    cell near it (:func:`_downhill_at`) where there is one (else left as it is), and, when
    ``point`` has rows, ``point[r]`` the point as far from ``p[r]`` as its target ``t[r]`` along
    that heading. Returns how many robots got a heading."""
    done = 0
    for r in sel:
        px, py = p[r, 0], p[r, 1]
        ok, hx, hy = _downhill_at(px, py, stack, frows[r], h, reach)
        if not ok:
            continue
        heading[r, 0] = hx
        heading[r, 1] = hy
        if point.shape[0]:
            reach_len = math.hypot(t[r, 0] - px, t[r, 1] - py)
            point[r, 0] = px + reach_len * hx
            point[r, 1] = py + reach_len * hy
        done += 1
    return done


def _guide(p, t, moving, skip, h, blocked, stack, frows, reach, point):  # pragma: no cover - compiled
    """:meth:`pfarena.escape.Escape.guide` in one call: for each robot ``r`` (of those ``moving``,
    bool ``(N,)``, or every one when it is empty) whose segment to its target ``t[r]`` is blocked
    (:meth:`NavGrid.line_blocked`), ``point[r]`` the point as far away as the target along the
    shortest path's heading (:meth:`NavGrid.guide_points`). Returns how many points were written."""
    some = moving.shape[0] > 0
    done = 0
    for r in range(p.shape[0]):
        if some and not moving[r]:
            continue
        px, py = p[r, 0], p[r, 1]
        dx, dy = t[r, 0] - px, t[r, 1] - py
        ln = math.hypot(dx, dy)
        if not _segment_blocked(px, py, dx, dy, ln, skip, h, blocked):
            continue
        ok, hx, hy = _downhill_at(px, py, stack, frows[r], h, reach)
        if not ok:
            continue
        point[r, 0] = px + ln * hx
        point[r, 1] = py + ln * hy
        done += 1
    return done


# -- the small-team field (Controller._gradients_matrix) -------------------------------------------
# Three kernels around numpy's exp (which rounds differently from the C library's, so it stays in
# numpy): geometry and the exponents, then the field from the exponentials, then the brake. Every
# sum is taken in numpy's order for the same expression: einsum's contractions add their terms in
# order, and a row sum (``.sum(1)``) is numpy's pairwise summation, which below 8 terms adds in
# order and up to 128 keeps 8 running sums (MATRIX_ROW_MAX: longer rows stay in numpy).

#: Longest row the compiled field sums (numpy's pairwise summation splits longer ones).
MATRIX_ROW_MAX = 128


def _matrix_geometry(p, obstacles, radii, r, width, height, sigma, c_static, c_centre, c_robot,
                     out, clear, arg_s, arg_c, arg_r):  # pragma: no cover - compiled
    """Unit normals ``out`` ``(N, M+4+N, 2)`` and clearances ``clear`` from each circle obstacle,
    wall and robot toward each robot (columns: obstacles, walls, robots), and the exponents of the
    static columns' clearance profile ``arg_s`` ``(N, M+4)``, of the centre form ``arg_c`` ``(N, M)``
    and of the robots' Gaussians ``arg_r`` ``(N, N)``."""
    n, m = p.shape[0], obstacles.shape[0]
    rb = m + 4
    for a in range(n):
        px, py = p[a, 0], p[a, 1]
        ra = r[a]
        for k in range(m + n):
            if k < m:
                cx, cy = obstacles[k, 0], obstacles[k, 1]
                col = k
            else:
                cx, cy = p[k - m, 0], p[k - m, 1]
                col = rb + k - m
            dx, dy = px - cx, py - cy
            d2 = dx * dx + dy * dy
            d = math.sqrt(d2)
            if d == 0.0:
                out[a, col, 0] = 0.0
                out[a, col, 1] = 0.0
            else:
                out[a, col, 0] = dx / d
                out[a, col, 1] = dy / d
            clear[a, col] = (d - radii[k]) - ra
            if k < m:
                arg_c[a, k] = d2 * c_centre
            else:
                arg_r[a, k - m] = d2 * c_robot
        clear[a, m] = px - ra
        clear[a, m + 1] = (width - px) - ra
        clear[a, m + 2] = py - ra
        clear[a, m + 3] = (height - py) - ra
        clear[a, rb + a] = np.inf
        for k in range(rb):
            u = max(clear[a, k], 0.0) + sigma
            arg_s[a, k] = u * u * c_static


def _matrix_field(p, obstacles, clear, out, e_s, e_c, e_r, amp, u0, sigma, clear_cut, c_slope, inside_slope,
                  centre, obs_amp, obs_cut2, c_centre_grad, zone2, fade_to, robots, c_w, rob_cut2, rot, rot_c, rot_s,
                  att_pos, att_k, att_w, eps2, brake, margin, c_brake, accel2, share, grad, rep, allowed,
                  row):  # pragma: no cover - compiled
    """The field of :meth:`Controller._gradients_matrix` from the exponentials ``e_*`` of
    :func:`_matrix_geometry`'s exponents: ``grad`` and ``rep`` ``(N, 2)``, and with ``brake`` the
    approach speeds ``allowed`` ``(N, M+4+N)``. ``row`` is scratch ``(M+4,)``."""
    def pairwise(a, n):
        """numpy's pairwise sum of ``a[:n]`` (float64, ``n <= 128``)."""
        if n < 8:
            res = 0.0
            for i in range(n):
                res += a[i]
            return res
        r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
        i = 8
        top = n - n % 8
        while i < top:
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[i]
            i += 1
        return res

    n, m = p.shape[0], obstacles.shape[0]
    rb = m + 4
    for a in range(n):
        px, py = p[a, 0], p[a, 1]
        sx = 0.0
        sy = 0.0
        for k in range(rb):
            cs = clear[a, k]
            u = max(cs, 0.0) + sigma
            e = e_s[a, k] * amp[k]
            slope = e * u * c_slope
            if cs < 0.0:
                e = u0[k] - (u0[k] / sigma) * cs
                slope = inside_slope[k]
            if cs > clear_cut:
                e = 0.0
                slope = 0.0
            row[k] = e
            sx += slope * out[a, k, 0]
            sy += slope * out[a, k, 1]
        su = 0.0 + pairwise(row, rb)
        if centre:
            ex = 0.0
            ey = 0.0
            for k in range(m):
                dx, dy = px - obstacles[k, 0], py - obstacles[k, 1]
                uo = obs_amp * e_c[a, k]
                if dx * dx + dy * dy > obs_cut2:
                    uo = 0.0
                row[k] = uo
                w = uo * c_centre_grad
                ex += w * dx
                ey += w * dy
            sx = sx + ex
            sy = sy + ey
            su = su + (0.0 + pairwise(row, m))
        if zone2 > 0.0:
            tx, ty = px - fade_to[a, 0], py - fade_to[a, 1]
            t2 = tx * tx + ty * ty
            fade = min(t2 / zone2, 1.0)
            if t2 < zone2:
                gx, gy = tx * (2.0 / zone2), ty * (2.0 / zone2)
            else:
                gx, gy = 0.0, 0.0
            rx = sx * fade + su * gx
            ry = sy * fade + su * gy
        else:
            rx, ry = sx, sy
        if robots:
            ex = 0.0
            ey = 0.0
            for j in range(n):
                dx, dy = px - p[j, 0], py - p[j, 1]
                w = e_r[a, j] * c_w
                if dx * dx + dy * dy > rob_cut2:
                    w = 0.0
                ex += w * dx
                ey += w * dy
            if rot:
                ex, ey = rot_c * ex - rot_s * ey, rot_s * ex + rot_c * ey
            rx += ex
            ry += ey
        rep[a, 0] = rx
        rep[a, 1] = ry
        gx, gy = rx, ry
        for t in range(att_pos.shape[1]):
            dx, dy = px - att_pos[a, t, 0], py - att_pos[a, t, 1]
            s = dx * dx + dy * dy
            s += eps2
            s *= s
            coef = att_w[a, t] / s
            coef += att_k[a, t]
            coef *= 2.0
            gx += dx * coef
            gy += dy * coef
        grad[a, 0] = gx
        grad[a, 1] = gy
        if brake:
            for k in range(clear.shape[1]):
                c = max(clear[a, k] - margin, 0.0)
                al = c * c_brake
                if accel2 >= 0.0:
                    al = min(al, math.sqrt(c * share[k] * accel2))
                allowed[a, k] = al * share[k]


def _brake_matrix(v, out, allowed, res):  # pragma: no cover - compiled
    """:meth:`Controller._brake_matrix`: ``res`` the braked velocities ``(N, 2)``; returns False
    (``res`` untouched) when no approach exceeds its allowed speed."""
    n, kk = out.shape[0], out.shape[1]
    excess_any = False
    for a in range(n):
        for k in range(kk):
            ap = -(v[a, 0] * out[a, k, 0] + v[a, 1] * out[a, k, 1])
            if ap - allowed[a, k] > 0:
                excess_any = True
                break
        if excess_any:
            break
    if not excess_any:
        return False
    for a in range(n):
        ex = 0.0
        ey = 0.0
        for k in range(kk):
            ap = -(v[a, 0] * out[a, k, 0] + v[a, 1] * out[a, k, 1])
            x = max(ap - allowed[a, k], 0.0)
            ex += x * out[a, k, 0]
            ey += x * out[a, k, 1]
        res[a, 0] = v[a, 0] + ex
        res[a, 1] = v[a, 1] + ey
    over_any = False
    for a in range(n):
        for k in range(kk):
            ap = -(res[a, 0] * out[a, k, 0] + res[a, 1] * out[a, k, 1])
            if ap > allowed[a, k] * (1.0 + 1e-9):
                over_any = True
    if over_any:
        for a in range(n):
            ratio = np.inf
            for k in range(kk):
                ap = -(res[a, 0] * out[a, k, 0] + res[a, 1] * out[a, k, 1])
                q = allowed[a, k] / ap if ap > allowed[a, k] * (1.0 + 1e-9) else 1.0
                ratio = min(ratio, q)
            res[a, 0] *= ratio
            res[a, 1] *= ratio
    return True


def _path_lengths(p, rows, stack, h, reach, out):  # pragma: no cover - compiled
    """:meth:`NavGrid.path_lengths_to_each`: ``out[k, t]`` the least of ``stack[rows[t]]`` plus the
    straight line to the cell's centre, over the cells within ``reach`` of point ``p[k]``'s cell.
    (:meth:`NavGrid.path_lengths` is the case of one row per point.)"""
    ny, nx = stack.shape[1], stack.shape[2]
    for k in range(p.shape[0]):
        px, py = p[k, 0], p[k, 1]
        if px != px or py != py:  # NaN, as numpy's sum with the NaN line gives
            for t in range(out.shape[1]):
                out[k, t] = np.nan
            continue
        i0 = min(max(np.intp(px / h), 0), nx - 1)
        j0 = min(max(np.intp(py / h), 0), ny - 1)
        for t in range(out.shape[1]):
            f = rows[k, t]
            best = np.inf
            for dj in range(-reach, reach + 1):
                j = min(max(j0 + dj, 0), ny - 1)
                cy = (j + 0.5) * h - py
                for di in range(-reach, reach + 1):
                    i = min(max(i0 + di, 0), nx - 1)
                    v = stack[f, j, i]
                    cx = (i + 0.5) * h - px
                    # the line to the cell is at least as long as either side (hypot(x, y) >= |x|,
                    # |y|, and + rounds monotonically): a cell that cannot win is not measured
                    if not v + max(abs(cx), abs(cy)) < best:
                        continue
                    v = v + math.hypot(cx, cy)
                    if v < best:
                        best = v
            out[k, t] = best


def _max_sq(a, b):  # pragma: no cover - compiled
    """The largest squared row norm ``x*x + y*y`` over two float64 arrays ``(N, 2)`` (as
    ``np.einsum("ij,ij->i", v, v).max()`` of each), NaN if either holds one."""
    m = 0.0
    for arr in (a, b):
        for k in range(arr.shape[0]):
            s = arr[k, 0] * arr[k, 0] + arr[k, 1] * arr[k, 1]
            if s != s:
                return np.nan
            if s > m:
                m = s
    return m


def _brake_pairs(v, oi, onorm, oclear, wclear, toward_walls, ri, rj, rdiff, rd, robot_r, reach, reach_rr, margin,
                 c_brake, accel2, walls, out):  # pragma: no cover - compiled
    """:meth:`Controller.safe_velocity` on the pair lists of the last field (big teams): the
    constraints in the same order (obstacle pairs, walls row by row, robot pairs), each robot's
    corrections summed in that order (as ``bincount``); ``toward_walls`` ``(4, 2)`` are the unit
    normals toward the walls. Writes ``out`` ``(N, 2)`` and returns True, or False when there is
    no constraint at all (``out`` untouched)."""
    n = v.shape[0]
    sx = np.zeros(n)
    sy = np.zeros(n)
    ratio = np.ones(n)
    count = 0
    any_excess = False
    for rnd in range(2):  # 0: the excess along each normal; 1: the scale-down where several interact
        for q in range(3):
            m = oi.shape[0] if q == 0 else (n * 4 if q == 1 else ri.shape[0])
            if q == 1 and not walls:
                m = 0
            for e in range(m):
                if q == 0:
                    c = oclear[e]
                    if not c <= reach:
                        continue
                    a = oi[e]
                    nx, ny = -onorm[e, 0], -onorm[e, 1]
                    share = 1.0
                elif q == 1:
                    a, k = e // 4, e % 4
                    c = wclear[a, k]
                    if not c <= reach:
                        continue
                    nx, ny = toward_walls[k, 0], toward_walls[k, 1]
                    share = 1.0
                else:
                    a = ri[e]
                    c = (rd[e] - robot_r[a]) - robot_r[rj[e]]
                    if not c <= reach_rr:
                        continue
                    if rd[e] > 0:
                        nx, ny = -rdiff[e, 0] / rd[e], -rdiff[e, 1] / rd[e]
                    else:
                        nx, ny = 0.0, 0.0
                    share = 0.5
                cm = max(c - margin, 0.0)
                allowed = cm * c_brake
                if accel2 >= 0.0:
                    allowed = min(allowed, math.sqrt(cm * share * accel2))
                allowed *= share
                if rnd == 0:
                    count += 1
                    ap = v[a, 0] * nx + v[a, 1] * ny
                    x = max(ap - allowed, 0.0)
                    if x != 0.0:
                        any_excess = True
                    sx[a] += x * nx
                    sy[a] += x * ny
                else:
                    ap = out[a, 0] * nx + out[a, 1] * ny
                    if ap > allowed * (1.0 + 1e-9):
                        ratio[a] = min(ratio[a], allowed / ap)
        if rnd == 0:
            if count == 0:
                return False
            for a in range(n):
                out[a, 0] = v[a, 0]
                out[a, 1] = v[a, 1]
            if not any_excess:
                return True
            for a in range(n):
                out[a, 0] = out[a, 0] - sx[a]
                out[a, 1] = out[a, 1] - sy[a]
    for a in range(n):
        out[a, 0] *= ratio[a]
        out[a, 1] *= ratio[a]
    return True


def _settle_row(sx, sy, px, py, tx, ty, max_step, gain):  # pragma: no cover - compiled
    """One row of :meth:`pfarena.controller.Controller.settle` with positions and targets: the
    step ``(sx, sy)`` scaled by ``min(1, limit / max(|step|, 1e-300))``, ``limit`` the smaller of
    ``max_step`` and ``gain`` times the distance left; NaN-propagating like ``np.minimum`` and
    ``np.maximum``."""
    norm = math.hypot(sx, sy)
    g = gain * math.hypot(tx - px, ty - py)
    limit = max_step if max_step < g or max_step != max_step else g
    if g != g:
        limit = g
    den = norm if norm > 1e-300 or norm != norm else 1e-300
    q = limit / den
    scale = 1.0 if 1.0 < q else q  # np.minimum(1.0, q): NaN when q is
    if q != q:
        scale = q
    return sx * scale, sy * scale


def _settle(step, positions, targets, max_step, gain, out):  # pragma: no cover - compiled
    """:meth:`pfarena.controller.Controller.settle` with positions and targets, into ``out``."""
    for k in range(step.shape[0]):
        out[k, 0], out[k, 1] = _settle_row(step[k, 0], step[k, 1], positions[k, 0], positions[k, 1],
                                           targets[k, 0], targets[k, 1], max_step, gain)


def _command_tail(step, settle_first, positions, target, last, before, s, use, escaping, busy, inv_dt, max_step,
                  gain, out_last, out):  # pragma: no cover - compiled
    """:meth:`pfarena.controllers.field.FieldController.command` after the field: each row of the
    step settled first (:func:`_settle_row`) when ``settle_first``; with ``use``, smoothed with
    ``last`` (where the target is still ``before``) and settled again, except for ``escaping``
    robots (bool, or empty for none), whose escape moves at full length
    (:meth:`~pfarena.controllers.field.FieldController._smooth`); zero for ``busy`` robots (bool, or
    empty for none). ``out_last`` gets the step (world units), ``out`` the command, ``inv_dt``
    times it."""
    r = 1.0 - s
    some_busy = busy.shape[0] > 0
    some_esc = escaping.shape[0] > 0
    for k in range(step.shape[0]):
        px, py, tx, ty = positions[k, 0], positions[k, 1], target[k, 0], target[k, 1]
        sx, sy = step[k, 0], step[k, 1]
        if settle_first:
            sx, sy = _settle_row(sx, sy, px, py, tx, ty, max_step, gain)
        if use:
            if not (tx != before[k, 0] or ty != before[k, 1]):
                sx, sy = s * last[k, 0] + r * sx, s * last[k, 1] + r * sy
            if not (some_esc and escaping[k]):
                sx, sy = _settle_row(sx, sy, px, py, tx, ty, max_step, gain)
        if some_busy and busy[k]:
            sx, sy = 0.0, 0.0
        out_last[k, 0], out_last[k, 1] = sx, sy
        out[k, 0], out[k, 1] = sx * inv_dt, sy * inv_dt


def _lead(v, cmd, lead_dv, held, out):  # pragma: no cover - compiled
    """:meth:`pfarena.physics.World._lead`'s arithmetic: ``out = v + (cmd - v) * scale``, ``scale``
    ``lead_dv / |cmd - v|`` where that gap exceeds ``lead_dv``, 0 for ``held`` robots (bool, or
    empty when none is held), else 1. Returns False, with ``out`` untouched, when no robot is far
    and none is held: the step then takes ``cmd`` itself."""
    n = v.shape[0]
    any_held = held.shape[0] > 0
    far_any = any_held
    if not far_any:
        for k in range(n):
            dx, dy = cmd[k, 0] - v[k, 0], cmd[k, 1] - v[k, 1]
            if math.hypot(dx, dy) > lead_dv[k]:
                far_any = True
                break
    if not far_any:
        return False
    for k in range(n):
        dx, dy = cmd[k, 0] - v[k, 0], cmd[k, 1] - v[k, 1]
        gap = math.hypot(dx, dy)
        scale = 1.0
        if gap > lead_dv[k]:
            scale = lead_dv[k] / gap
        if any_held and held[k]:
            scale = 0.0
        out[k, 0] = dx * scale + v[k, 0]
        out[k, 1] = dy * scale + v[k, 1]
    return True


def _step_motion(new, old, place_pos, charger_of, task_pos, hist, per_unit, per_second, idle, queued, busy, dt,
                 battery, odometer, energy, reach2, stalled, stall2, unstall2, near, arrived, still, after,
                 counts):  # pragma: no cover - compiled
    """What a step's motion does to each robot, for positions ``new`` ``(N, 2)`` after it and ``old``
    before (:meth:`pfarena.sim.Simulation._motion`): the distance moved (``np.hypot``) is added to
    ``odometer``; the battery drain (``per_unit`` per unit moved, plus ``per_second`` or ``idle``
    while ``queued``, none while ``busy``, times ``dt``, as :meth:`pfarena.energy.Batteries.drain`)
    gives the battery ``after`` and adds ``min(drain, battery)`` to ``energy``; ``near`` its
    charger and ``arrived`` at its task target are squared distances (``x*x + y*y``, as
    ``(d * d).sum(1)``) within ``reach2`` (``near`` skipped when ``charger_of`` is empty), and
    ``still`` is its squared net motion since ``hist`` under ``unstall2`` if ``stalled`` else
    ``stall2``. ``counts`` gets how many batteries are at or below 0, near, arrived, still, and
    ``stalled``."""
    docks = charger_of.shape[0] > 0
    for i in range(5):
        counts[i] = 0
    for k in range(new.shape[0]):
        x, y = new[k, 0], new[k, 1]
        moved = math.hypot(x - old[k, 0], y - old[k, 1])
        odometer[k] += moved
        if docks:
            c = charger_of[k]
            dx, dy = x - place_pos[c, 0], y - place_pos[c, 1]
            near[k] = dx * dx + dy * dy <= reach2
            counts[1] += near[k]
        dx, dy = x - task_pos[k, 0], y - task_pos[k, 1]
        arrived[k] = dx * dx + dy * dy <= reach2
        counts[2] += arrived[k]
        dx, dy = x - hist[k, 0], y - hist[k, 1]
        still[k] = dx * dx + dy * dy < (unstall2 if stalled[k] else stall2)
        counts[3] += still[k]
        counts[4] += stalled[k]
        rate = per_second[k]
        if queued[k]:
            rate = idle[k]
        if busy[k]:
            rate = 0.0
        d = per_unit[k] * moved + rate * dt
        b = battery[k]
        after[k] = b - d
        if after[k] <= 0.0:
            counts[0] += 1
        used = d if d <= b else b  # np.minimum(d, b): NaN when either is
        if d != d or b != b:
            used = d + b
        energy[k] += used


def _labels_same(home, to_charger, stalled, queued, charging, depleted, charger_of, home_idx, goal_idx, codes,
                 modes, targets):  # pragma: no cover - compiled
    """Whether each robot's mode and target (:meth:`pfarena.sim.Simulation._labels`) are still
    ``modes`` and ``targets``: the mode is to_home or to_goal by ``home``, overridden in turn by
    ``codes`` ``(5,)`` (to_charger, stalled, queued, charging, depleted) where those flags are set;
    the target is ``charger_of`` heading for or at a charger, else the home or goal place."""
    if modes.shape[0] != home.shape[0]:
        return False
    for k in range(home.shape[0]):
        m = 1 if home[k] else 0
        if to_charger[k]:
            m = codes[0]
        if stalled[k]:
            m = codes[1]
        if queued[k]:
            m = codes[2]
        if charging[k]:
            m = codes[3]
        if depleted[k]:
            m = codes[4]
        t = home_idx[k] if home[k] else goal_idx[k]
        if to_charger[k] or charging[k]:
            t = charger_of[k]
        if m != modes[k] or t != targets[k]:
            return False
    return True


def _pair_exponents(diff, near, denom, sel, arg):  # pragma: no cover - compiled
    """The exponents of the pair Gaussians (:meth:`pfarena.controller.Controller._accumulate`):
    for each pair ``p`` that is ``near``, in order, ``sel`` gets ``p`` and ``arg``
    ``-|diff[p]|^2 / denom`` (``|d|^2`` as ``np.einsum("pj,pj->p")``). Returns how many."""
    m = 0
    for p in range(diff.shape[0]):
        if near[p]:
            dx, dy = diff[p, 0], diff[p, 1]
            sel[m] = p
            arg[m] = -(dx * dx + dy * dy) / denom
            m += 1
    return m


def _pair_scatter(i, diff, sel, e, c, g, acc):  # pragma: no cover - compiled
    """Add ``c * e[q] * diff[sel[q]]`` to robot ``i[sel[q]]``'s row of ``g`` ``(N, 2)``: the sums
    gathered in pair order in ``acc`` (zeroed here), as ``np.bincount`` adds them, then added to
    ``g`` column by column."""
    for k in range(acc.shape[0]):
        acc[k, 0] = 0.0
        acc[k, 1] = 0.0
    for q in range(sel.shape[0]):
        p = sel[q]
        w = c * e[q]
        r = i[p]
        acc[r, 0] += w * diff[p, 0]
        acc[r, 1] += w * diff[p, 1]
    for k in range(acc.shape[0]):
        g[k, 0] = g[k, 0] + acc[k, 0]
        g[k, 1] = g[k, 1] + acc[k, 1]


def _clearance_exponents(clear, cut, sigma, c_exp, sel, arg):  # pragma: no cover - compiled
    """The exponents of :func:`pfarena.field.clearance_profile` for the pairs whose clearance is at
    most ``cut``, in order: ``sel`` gets each such pair ``p`` and ``arg`` ``u * u * c_exp`` with
    ``u = max(clear[p], 0) + sigma``. Returns how many."""
    m = 0
    for p in range(clear.shape[0]):
        c = clear[p]
        if c <= cut:
            u = (c if c >= 0.0 else 0.0) + sigma
            sel[m] = p
            arg[m] = u * u * c_exp
            m += 1
    return m


def _clearance_scatter(i, norm, clear, sel, ex, amp, sigma, s2, u0, s0, g, gu, acc):  # pragma: no cover - compiled
    """:func:`pfarena.field.clearance_profile` from the exponentials ``ex`` of
    :func:`_clearance_exponents` (value ``amp * ex``, slope ``value * (-u / s2)``; inside an
    obstacle ``u0 + s0 * c`` and ``s0``), summed per robot ``i[p]`` in pair order as
    ``np.bincount`` does: the slope along ``norm[p]`` added to ``g`` ``(N, 2)``, the value to ``gu``
    ``(N,)``. ``acc`` ``(N, 3)`` is scratch."""
    for k in range(acc.shape[0]):
        acc[k, 0] = 0.0
        acc[k, 1] = 0.0
        acc[k, 2] = 0.0
    for q in range(sel.shape[0]):
        p = sel[q]
        c = clear[p]
        u = (c if c >= 0.0 else 0.0) + sigma
        e = amp * ex[q]
        slope = e * (-u / s2)
        if c < 0.0:
            e = u0 + s0 * c
            slope = s0
        r = i[p]
        acc[r, 0] += slope * norm[p, 0]
        acc[r, 1] += slope * norm[p, 1]
        acc[r, 2] += e
    for k in range(acc.shape[0]):
        g[k, 0] = g[k, 0] + acc[k, 0]
        g[k, 1] = g[k, 1] + acc[k, 1]
        gu[k] = gu[k] + acc[k, 2]


def _pair_lists(positions, pairs, i, j, diff, d):  # pragma: no cover - compiled
    """The robot pairs of :meth:`pfarena.controller.Controller._robot_pairs` from the KD-tree's
    ``pairs`` ``(P, 2)``: both orders, first ``(a, b)`` for every pair, then ``(b, a)``, with
    ``diff = p_i - p_j`` and ``d = sqrt(diff . diff)`` (as ``np.sqrt(np.einsum("pj,pj->p"))``)."""
    m = pairs.shape[0]
    for q in range(m):
        a, b = pairs[q, 0], pairs[q, 1]
        dx, dy = positions[a, 0] - positions[b, 0], positions[a, 1] - positions[b, 1]
        r = math.sqrt(dx * dx + dy * dy)
        i[q], j[q], diff[q, 0], diff[q, 1], d[q] = a, b, dx, dy, r
        ex, ey = positions[b, 0] - positions[a, 0], positions[b, 1] - positions[a, 1]
        i[m + q], j[m + q], diff[m + q, 0], diff[m + q, 1] = b, a, ex, ey
        d[m + q] = math.sqrt(ex * ex + ey * ey)
