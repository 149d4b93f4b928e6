"""Compiled kernels for the free-space grid's per-step look-ups, with numba when it is installed.

A small team's control step is dominated by fixed per-call costs, not by arithmetic: the path
guide's line-of-sight test (:meth:`pfarena.navgrid.NavGrid.line_blocked`) is a few dozen numpy
calls per window of samples, for five robots as for five thousand. These kernels do the same
work in one call each, sample by sample in the same order and with the same floating-point
operations, so their answers are the numpy versions' bit for bit (``tests/test_kernels.py``
compares them on random cases). They return integers and booleans only; everything that
rounds differently between numba and numpy (``hypot``, ``exp``) stays in numpy.

numba is optional: without it (or with the environment variable ``PFARENA_NUMBA=0``) the numpy
versions run, with the same results. Compiled code is cached next to this module, so the
compilation (about a second) happens once per install.
"""

from __future__ import annotations

import math
import os

import numpy as np

_state: dict = {}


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


def kernel(name: str):
    """The compiled kernel ``name`` (``line_blocked``, ``best_cells``, ``guide_points``), or None without numba."""
    fn = _state.get(name)
    if fn is None:
        if not enabled():
            return None
        fn = _state[name] = _state["numba"].njit(cache=True, nogil=True)(globals()["_" + name])
    return fn


def _line_blocked(a, b, length, skip, h, blocked, out):  # pragma: no cover - compiled
    """:meth:`NavGrid.line_blocked` for segments ``a`` -> ``b`` ``(K, 2)`` of ``length`` ``(K,)``:
    ``out[k]`` True when a sample lands in a blocked cell."""
    ny, nx = blocked.shape
    ds = 0.5 * h
    for k in range(a.shape[0]):
        out[k] = False
        sp = length[k] - 2.0 * skip
        if not sp > 0:
            continue
        n = np.intp(np.floor(sp / ds)) + 1
        if n * ds <= sp:
            n += 1
        if (n - 1) * ds > sp:
            n -= 1
        ax, ay = a[k, 0], a[k, 1]
        dx, dy = b[k, 0] - ax, b[k, 1] - ay
        ln = length[k]
        for s in range(n):
            u = (skip + s * ds) / ln
            i = np.intp((ax + u * dx) / h)
            j = np.intp((ay + u * dy) / h)
            i = min(max(i, 0), nx - 1)
            j = min(max(j, 0), ny - 1)
            if blocked[j, i]:
                out[k] = True
                break


def _best_cells(p, rows, stack, h, reach, jj_out, ii_out, ok_out):  # pragma: no cover - compiled
    """For each point ``p[k]``, the cell within ``reach`` cells of its own (row-major order, first
    minimum) with the lowest value in ``stack[rows[k]]``: row ``jj_out``, column ``ii_out``, and
    ``ok_out`` whether that value is finite (:meth:`NavGrid.downhill`)."""
    ny, nx = stack.shape[1], stack.shape[2]
    for k in range(p.shape[0]):
        i0 = min(max(np.intp(p[k, 0] / h), 0), nx - 1)
        j0 = min(max(np.intp(p[k, 1] / h), 0), ny - 1)
        f = rows[k]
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
        jj_out[k] = bj
        ii_out[k] = bi
        ok_out[k] = np.isfinite(best)


def _guide_points(p, t, rows, stack, frows, h, reach, out):  # pragma: no cover - compiled
    """:meth:`NavGrid.guide_points`: for each robot ``rows[k]`` at ``p[k]`` with target ``t[k]``,
    write into ``out[rows[k]]`` the point as far away as the target along the heading to the best
    cell within ``reach`` (as :func:`_best_cells`), where there is one; return how many."""
    ny, nx = stack.shape[1], stack.shape[2]
    done = 0
    for k in range(p.shape[0]):
        px, py = p[k, 0], p[k, 1]
        i0 = min(max(np.intp(px / h), 0), nx - 1)
        j0 = min(max(np.intp(py / h), 0), ny - 1)
        f = frows[k]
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
            continue
        vx = (bi + 0.5) * h - px
        vy = (bj + 0.5) * h - py
        norm = math.hypot(vx, vy)
        if not norm > 1e-9:
            continue
        reach_len = math.hypot(t[k, 0] - px, t[k, 1] - py)
        out[rows[k], 0] = px + reach_len * (vx / norm)
        out[rows[k], 1] = py + reach_len * (vy / norm)
        done += 1
    return done
