"""The potential-field controller: which terms each robot sees, their gradient, and the
commanded velocity (gradient descent, at most ``max_step`` per step, made safe).

Every robot i sees

    U_i(p) = O_i(p) + W_i(p) + sum_t [ k_t |p - a_t|^2 - w_t / (|p - a_t|^2 + eps^2) ] + R_i(p)

with O_i the obstacles, W_i the walls, R_i the other robots' Gaussians (eq. 17) and up to two
attractor terms ``(a_t, k_t, w_t)`` chosen by the mode:

* ``sum`` (eq. 9, literal): the task target (goal or home) with ``k = alpha``, plus the nearest
  charger with ``k = gamma_i = beta / B_i``. Both are always on.
* ``switch`` (eqs. 15/16, the paper's stated intent): one attractor. While ``B_i > beta/alpha``
  it is the task target with ``k = alpha``; once the battery falls below, the nearest charger with
  ``k = gamma_i``, held (the sim latches it) until the robot is charged.

Obstacles repel by ``field.obstacle_form``: ``clearance`` (a function of the distance c from the
robot's surface to the obstacle's, :func:`pfarena.field.clearance_profile`, so every size repels
alike at its surface) or ``centre`` (eq. 1, a Gaussian of the centre distance). Walls repel with the
clearance form at ``wall_factor * A``. Within ``field.target_zone`` of its active target, a robot's
obstacle and wall terms fade to zero at the target (:func:`pfarena.field.target_fade`), so a target
next to an obstacle or a wall is still the bottom of the robot's field.

The command, in stages (:meth:`Controller.command`; all numpy over robots, no Python loop):

1. the step ``-grad U`` (plus seeded noise), clipped to ``max_step``; the robot-robot part of the
   gradient is turned by ``keep_right`` degrees, so robots meeting head-on both pass on the right;
2. arrival: at most ``arrival_gain`` times the distance to the active target, so a robot settles;
3. (the sim's escape, :mod:`pfarena.escape`, replaces the step of a stalled robot);
4. ``safety = brake``: the velocity component toward each obstacle, wall or robot within reach is
   limited to ``min(sqrt(2 a c'), BRAKE_FRACTION c' / dt)`` (shared half-and-half between two
   robots), with ``c' = c - margin`` the clearance left and ``a`` the drive's acceleration: a
   robot can always stop before contact, and never closes more than half the gap in one step.

Arrays are ``(N, ...)`` over robots.
"""

from __future__ import annotations

import inspect
import math
import os

import numpy as np

from . import background, kernels, shapes
from . import field as F
from .level import Level

#: The compiled small-team field's parameters, in order (pfarena.kernels), and where each call puts
#: the arguments that change from call to call.
_GEO_PARAMS = tuple(inspect.signature(kernels._matrix_geometry).parameters)
_FLD_PARAMS = tuple(inspect.signature(kernels._matrix_field).parameters)
_GEO_P = _GEO_PARAMS.index("p")
_FLD_PER_CALL = tuple(_FLD_PARAMS.index(k) for k in ("p", "e_s", "e_c", "e_r", "fade_to", "att_pos", "att_k", "att_w",
                                                      "brake", "grad", "rep"))

MODES = ("sum", "switch")
#: The brake lets a robot close at most this fraction of a clearance in one control step.
BRAKE_FRACTION = 0.5
#: Clearance the brake keeps, as a fraction of the robot's radius.
BRAKE_MARGIN = 0.25
#: The brake looks no further than this (world units), however weak the drive.
BRAKE_REACH_MAX = 50.0
#: Up to this many robot x (obstacle + wall + robot) pairs, the field and the brake use dense matrices.
MATRIX_LIMIT = 4096
#: Teams of at least this many robots (on pair lists) search their neighbours on the background
#: thread while the step's modes, energy rule and path guide run (:meth:`Controller.prefetch`).
PREFETCH_MIN = 2000
#: Unit normals from a robot toward the four walls (the brake's constraints).
_TOWARD_WALLS = -F.WALL_NORMALS


class Controller:
    """Field evaluation and commands for one level. ``accel`` is the drive's largest acceleration
    (force limit over mass, units/s^2), which the brake needs; the simulation passes it."""

    def __init__(self, level: Level, accel: float | None = None):
        fp, c = level.field, level.controller
        self.mode = c.mode
        self.max_step = c.max_step
        self.noise = c.noise
        self.dt = level.run.dt
        self.alpha = fp.alpha
        self.beta = fp.beta
        self.well = fp.well_strength
        self.eps = fp.epsilon
        self.tol = fp.cutoff_tolerance
        self.form = fp.obstacle_form
        self.sigma = fp.obstacle_sigma
        self.obs_amp = fp.obstacle_amplitude
        self.obs_denom = 2.0 * fp.obstacle_sigma**2
        self.wall_amp = fp.wall_factor * fp.obstacle_amplitude
        self.width, self.height = level.width, level.height
        self.rob_amp = fp.robot_amplitude_factor * fp.obstacle_amplitude
        self.rob_denom = fp.robot_sigma_factor * fp.obstacle_sigma**2
        self.keep_right = c.keep_right
        self.zone = fp.target_zone
        self.arrival_gain = c.arrival_gain
        self.brake = c.safety == "brake"
        circles = [o for o in level.obstacles if o.shape == "circle"]
        #: Polygon and segment obstacles: clearance by :func:`pfarena.shapes.clearance`, one pass each.
        self.shaped = [o for o in level.obstacles if o.shape != "circle"]
        self.obstacles = np.array([[o.x, o.y] for o in circles], dtype=np.float64).reshape(-1, 2)
        self.obs_r = np.array([o.radius for o in circles], dtype=np.float64)
        self.robot_r = np.array([r.radius for r in level.robots], dtype=np.float64)
        self.rob_cut = F.gaussian_cutoff(self.rob_denom, self.tol)
        self.obs_cut = F.gaussian_cutoff(self.obs_denom, self.tol)  # centre form: centre distance
        self.clear_cut = F.clearance_cutoff(self.sigma, self.tol)  # clearance form: clearance
        v_top = self.max_step / self.dt
        self.accel = math.inf if accel is None else float(accel)
        self.margin = BRAKE_MARGIN * (float(self.robot_r.min()) if len(self.robot_r) else 0.0)

        def reach(share: float) -> float:
            stop = v_top * v_top / (2.0 * self.accel * share) if math.isfinite(self.accel) else 0.0
            return min(BRAKE_REACH_MAX, self.margin + max(self.max_step / (BRAKE_FRACTION * share), stop))

        self.brake_reach = reach(1.0)  # clearance to a static shape within which the brake may act
        self.brake_reach_rr = reach(0.5)  # ... to another robot
        n, m = len(level.robots), len(self.obstacles)
        r_max = float(self.robot_r.max()) if n else 0.0
        o_max = float(self.obs_r.max()) if m else 0.0
        obs_field = (o_max + r_max + self.clear_cut) if self.form == "clearance" else self.obs_cut
        self.obs_search = max(obs_field, (o_max + r_max + self.brake_reach) if self.brake else 0.0)
        self.rob_search = max(self.rob_cut, (2 * r_max + self.brake_reach_rr) if self.brake else 0.0)
        self.dense_obs = n * m <= F.DENSE_PAIR_LIMIT
        self.dense_rob = n * n <= F.DENSE_PAIR_LIMIT
        #: Small teams: every robot against every obstacle, wall and robot as (N, K) matrices, in
        #: fewer numpy calls than pair lists (the same field; sums in another order).
        self.shaped_search = r_max + max(self.clear_cut, self.brake_reach if self.brake else 0.0)
        # The brake constrains every edge of a polygon or segment obstacle on its own (one clearance
        # per obstacle would leave a concave corner's second edge unguarded).
        ea, eb, eh = [], [], []
        for o in self.shaped:
            pts = np.asarray(o.points, dtype=np.float64)
            a, b = (pts, np.roll(pts, -1, axis=0)) if o.shape == "polygon" else (pts[:-1], pts[1:])
            ea.append(a)
            eb.append(b)
            eh.append(np.full(len(a), 0.5 * o.thickness))
        self._edge_a = np.concatenate(ea) if ea else np.empty((0, 2))
        self._edge_b = np.concatenate(eb) if eb else np.empty((0, 2))
        self._edge_half = np.concatenate(eh) if eh else np.empty(0)
        self.matrix = n * (n + m + len(self._edge_half) + 4) <= MATRIX_LIMIT
        self._obs_tree = None
        self._alpha_col = None
        self._well_cache: dict[tuple[int, int], np.ndarray] = {}
        self._pairs = None
        self._matrix = None
        self._kernels = None  # the compiled matrix path (_matrix_setup)
        self._tree = self._tree_of = None  # the KD-tree of the positions, and a copy of them
        self._found: dict = {}  # what prefetch's thread found for those positions ("sdm", "pairs")
        self._pending = None  # (positions, future, process id) of a prefetch not yet taken

    # -- the terms -----------------------------------------------------------------------------

    def gamma(self, battery: np.ndarray) -> np.ndarray:
        """gamma_i = beta / B_i (eq. 3); a flat battery gives a large finite value."""
        return self.beta / np.maximum(battery, 1e-9)

    def attractors(self, task_pos: np.ndarray, charger_pos: np.ndarray | None, battery: np.ndarray,
                   to_charger: np.ndarray):
        """Attractor terms for every robot: positions ``(N, T, 2)``, strengths and well weights ``(N, T)``.

        ``task_pos`` (N, 2): each robot's goal or home. ``charger_pos`` (N, 2): its charger (nearest,
        or latched), or None when the level has none. ``to_charger`` (N,) bool: switch-mode latch.
        The first term is the active target (the one arrival and the brake's settling refer to).
        """
        n = len(task_pos)
        if charger_pos is not None and self.mode == "sum":
            pos = np.stack([task_pos, charger_pos], axis=1)
            k = np.stack([np.full(n, self.alpha), self.gamma(battery)], axis=1)
            return pos, k, self._wells(n, 2)
        if charger_pos is None or not np.count_nonzero(to_charger):
            return task_pos[:, None, :], self._alphas(n), self._wells(n, 1)
        pos = np.where(to_charger[:, None], charger_pos, task_pos)[:, None, :]
        k = np.where(to_charger, self.gamma(battery), self.alpha)[:, None]
        return pos, k, self._wells(n, 1)

    def _alphas(self, n: int) -> np.ndarray:
        if self._alpha_col is None or len(self._alpha_col) != n:
            self._alpha_col = np.full((n, 1), self.alpha)
        return self._alpha_col

    def _wells(self, n: int, t: int) -> np.ndarray:
        key = (n, t)
        if key not in self._well_cache:
            self._well_cache[key] = np.full((n, t), self.well)
        return self._well_cache[key]

    # -- neighbours ------------------------------------------------------------------------------

    def prefetch(self, positions: np.ndarray) -> None:
        """Start the step's neighbour searches at ``positions`` on the background thread
        (:mod:`pfarena.background`) for a team on pair lists of at least :data:`PREFETCH_MIN`
        robots: the KD-tree of the robots, its obstacle pairs and its robot pairs, the same calls
        :meth:`gradients` would make. :meth:`gradients` takes them when it is called at the same
        positions (otherwise it searches itself), so the results are the same either way."""
        n = len(positions)
        if n < PREFETCH_MIN or self.matrix or (self.dense_obs and self.dense_rob) or not background.available():
            return
        if self._tree_is_for(positions):
            return  # found already
        pos = np.array(positions, dtype=np.float64)  # the thread's own copy
        obs_tree = self._obstacle_tree() if len(self.obstacles) and not self.dense_obs else None
        self._pending = (pos, background.submit(self._search, pos, obs_tree), os.getpid())

    def _search(self, pos: np.ndarray, obs_tree) -> tuple:
        """prefetch's work (on the background thread): the tree, and its pair searches."""
        from scipy.spatial import cKDTree

        tree = cKDTree(pos)
        found = {}
        if obs_tree is not None:
            found["sdm"] = tree.sparse_distance_matrix(obs_tree, self.obs_search, output_type="ndarray")
        if len(pos) >= 2 and not self.dense_rob:
            found["pairs"] = tree.query_pairs(self.rob_search, output_type="ndarray")
        return tree, found

    def _obstacle_tree(self):
        if self._obs_tree is None:
            from scipy.spatial import cKDTree

            self._obs_tree = cKDTree(self.obstacles)
        return self._obs_tree

    def _tree_is_for(self, positions: np.ndarray) -> bool:
        """Whether the kept KD-tree (and what was found with it) is of exactly ``positions``."""
        t = self._tree_of
        return t is not None and t.shape == positions.shape and np.array_equal(t, positions)

    def _positions_tree(self, positions: np.ndarray):
        """One KD-tree of this step's robot positions, for both pair searches (built on first use,
        or taken from :meth:`prefetch`)."""
        pending, self._pending = self._pending, None
        if pending is not None and pending[2] == os.getpid():  # (a forked child has no thread to finish it)
            (self._tree, self._found), self._tree_of = pending[1].result(), pending[0]  # kept if the positions match
        if not self._tree_is_for(positions):
            from scipy.spatial import cKDTree

            self._tree, self._tree_of = cKDTree(positions), np.array(positions, dtype=np.float64)
            self._found = {}
        return self._tree

    def _obstacle_pairs(self, positions: np.ndarray):
        """Robot-obstacle pairs within ``obs_search`` of each other's centres: ``(i, j, diff, d)``."""
        m = len(self.obstacles)
        if m == 0:
            e = np.empty(0, np.intp)
            return e, e, np.empty((0, 2)), np.empty(0)
        if self.dense_obs:
            diff = positions[:, None, :] - self.obstacles[None, :, :]
            d2 = np.einsum("kmj,kmj->km", diff, diff)
            i, j = np.nonzero(d2 <= self.obs_search * self.obs_search)
            diff = diff[i, j]
            return i, j, diff, np.sqrt(d2[i, j])
        tree = self._positions_tree(positions)
        sdm = self._found.get("sdm")
        if sdm is None:
            sdm = tree.sparse_distance_matrix(self._obstacle_tree(), self.obs_search, output_type="ndarray")
        i = sdm["i"].astype(np.intp)
        j = sdm["j"].astype(np.intp)
        diff = np.take(positions, i, axis=0) - np.take(self.obstacles, j, axis=0)
        return i, j, diff, sdm["v"]

    def _shaped_pairs(self, positions: np.ndarray):
        """Robots near each polygon or segment obstacle (inside its bounding circle plus the field's
        and the brake's reach): robot index, clearance and outward normal, ``(P,)``, ``(P,)``, ``(P, 2)``.
        One pass per shaped obstacle, vectorised over robots."""
        if not self.shaped:
            return np.empty(0, np.intp), np.empty(0), np.empty((0, 2))
        idx, clr, nrm = [], [], []
        for o in self.shaped:
            dx = positions[:, 0] - o.x
            dy = positions[:, 1] - o.y
            near = np.flatnonzero(dx * dx + dy * dy <= (o.radius + self.shaped_search) ** 2)
            if len(near):
                c, nv = shapes.clearance(o, positions[near], self.robot_r[near])
                idx.append(near)
                clr.append(c)
                nrm.append(nv)
        if not idx:
            return np.empty(0, np.intp), np.empty(0), np.empty((0, 2))
        return np.concatenate(idx), np.concatenate(clr), np.concatenate(nrm)

    def _edge_pairs(self, positions: np.ndarray):
        """Robots within the brake's reach of each edge of the shaped obstacles: robot index,
        outward normal and clearance (dense over robots x edges, in chunks of robots)."""
        idx, nrm, clr = [], [], []
        reach = self.brake_reach
        chunk = max(1, (1 << 18) // max(1, len(self._edge_half)))
        for a in range(0, len(positions), chunk):
            q = positions[a:a + chunk]
            dist, near = shapes.segment_distance(q, self._edge_a, self._edge_b)
            c = dist - self._edge_half[None, :] - self.robot_r[a:a + chunk, None]
            i, e = np.nonzero(c <= reach)
            diff = q[i] - near[i, e]
            d = dist[i, e]
            with np.errstate(invalid="ignore", divide="ignore"):
                nrm.append(np.where(d[:, None] > 0, diff / d[:, None], 0.0))
            idx.append(i + a)
            clr.append(c[i, e])
        return np.concatenate(idx), np.concatenate(nrm), np.concatenate(clr)

    def _robot_pairs(self, positions: np.ndarray):
        """Ordered robot pairs (both orders, i != j) within ``rob_search``: ``(i, j, diff, d)``,
        ``diff = p_i - p_j``."""
        n = len(positions)
        if n < 2:
            e = np.empty(0, np.intp)
            return e, e, np.empty((0, 2)), np.empty(0)
        if self.dense_rob:
            diff = positions[:, None, :] - positions[None, :, :]
            d2 = np.einsum("kmj,kmj->km", diff, diff)
            mask = d2 <= self.rob_search * self.rob_search
            np.fill_diagonal(mask, False)
            i, j = np.nonzero(mask)
            return i, j, diff[i, j], np.sqrt(d2[i, j])
        fast = kernels.kernel("pair_lists")
        if fast is not None:  # F.neighbour_pairs' order, the offsets and distances in one compiled pass
            tree = self._positions_tree(positions)
            pairs = self._found.get("pairs")
            if pairs is None:
                pairs = tree.query_pairs(self.rob_search, output_type="ndarray")
            k = 2 * len(pairs)
            i, j, diff, d = np.empty(k, dtype=np.intp), np.empty(k, dtype=np.intp), np.empty((k, 2)), np.empty(k)
            fast(np.ascontiguousarray(positions, dtype=np.float64), pairs, i, j, diff, d)
            return i, j, diff, d
        i, j = F.neighbour_pairs(positions, self.rob_search, self._positions_tree(positions), self._found.get("pairs"))
        diff = np.take(positions, i, axis=0) - np.take(positions, j, axis=0)
        return i, j, diff, np.sqrt(np.einsum("pj,pj->p", diff, diff))

    # -- field of the whole team, at the robots ----------------------------------------------

    def gradients(self, positions: np.ndarray, att_pos, att_k, att_w, fade_to: np.ndarray | None = None):
        """``(grad, repulsion)``: grad U_i at p_i for every robot ``(N, 2)`` (the robot-robot part
        turned by ``keep_right``), and its repulsive part alone (obstacles, walls, robots), which the
        escape and the brake use. Also keeps this step's neighbours for :meth:`safe_velocity`.
        ``fade_to`` ``(N, 2)``: the active targets the obstacle fade refers to, when the first
        attractor term is not the target itself (the path escape's guide); default ``att_pos[:, 0]``."""
        if fade_to is None:
            fade_to = att_pos[:, 0]
        if self.matrix:
            return self._gradients_matrix(positions, att_pos, att_k, att_w, fade_to)
        n = len(positions)
        stat = np.zeros((n, 2))  # obstacles and walls: gradient ...
        stat_u = np.zeros(n)  # ... and potential (for the fade near the target)
        oi, oj, odiff, od = self._obstacle_pairs(positions)
        with np.errstate(invalid="ignore", divide="ignore"):
            onorm = np.where(od[:, None] > 0, odiff / od[:, None], 0.0)
        oclear = od - self.obs_r[oj] - self.robot_r[oi]
        if len(oi) and self.obs_amp != 0.0:
            fast = kernels.kernel("clearance_exponents") if self.form == "clearance" else None
            if fast is not None:  # the same profile and sums: two compiled passes around numpy's exp
                sig, sel, arg = float(self.sigma), np.empty(len(oi), dtype=np.intp), np.empty(len(oi))
                m = fast(oclear, float(self.clear_cut), sig, -0.5 / (sig * sig), sel, arg)
                u0 = self.obs_amp * math.exp(-0.5)
                kernels.kernel("clearance_scatter")(oi, np.ascontiguousarray(onorm), oclear, sel[:m],
                                                    np.exp(arg[:m]), float(self.obs_amp), sig, sig * sig, u0,
                                                    -u0 / sig, stat, stat_u, np.empty((n, 3)))
            elif self.form == "clearance":
                near = oclear <= self.clear_cut
                u, slope = F.clearance_profile(oclear[near], self.obs_amp, self.sigma)
                ii, nn = oi[near], onorm[near]
                stat[:, 0] += np.bincount(ii, weights=slope * nn[:, 0], minlength=n)
                stat[:, 1] += np.bincount(ii, weights=slope * nn[:, 1], minlength=n)
                stat_u += np.bincount(ii, weights=u, minlength=n)
            else:
                near = od <= self.obs_cut
                ii = oi[near]
                u = self.obs_amp * np.exp(-od[near] ** 2 / self.obs_denom)
                self._accumulate(stat, ii, odiff[near], self.obs_amp, self.obs_denom)
                stat_u += np.bincount(ii, weights=u, minlength=n)
        si, sclear, snorm = self._shaped_pairs(positions)
        if len(si) and self.obs_amp != 0.0:
            near = sclear <= self.clear_cut
            u, slope = F.clearance_profile(sclear[near], self.obs_amp, self.sigma)
            ii, nn = si[near], snorm[near]
            stat[:, 0] += np.bincount(ii, weights=slope * nn[:, 0], minlength=n)
            stat[:, 1] += np.bincount(ii, weights=slope * nn[:, 1], minlength=n)
            stat_u += np.bincount(ii, weights=u, minlength=n)
        if self.brake and len(self._edge_half):  # the brake: every edge near a robot on its own
            ei, enorm, eclear = self._edge_pairs(positions)
            oi, onorm, oclear = np.concatenate([oi, ei]), np.concatenate([onorm, enorm]), np.concatenate([oclear, eclear])
        wclear = None
        if self.wall_amp != 0.0 or self.brake:
            wclear = F.wall_clearance(positions, self.width, self.height, self.robot_r)
        if self.wall_amp != 0.0:
            u, slope = F.clearance_profile(wclear, self.wall_amp, self.sigma)
            far = wclear > self.clear_cut
            slope[far] = 0.0
            u[far] = 0.0
            stat += slope @ F.WALL_NORMALS
            stat_u += u.sum(1)
        if self.zone > 0:
            fade, dfade = F.target_fade(positions, fade_to, self.zone)
            rep = stat * fade[:, None] + stat_u[:, None] * dfade
        else:
            rep = stat
        ri, rj, rdiff, rd = self._robot_pairs(positions)
        if len(ri) and self.rob_amp != 0.0:
            near = rd <= self.rob_cut
            g_rr = np.zeros((n, 2))
            self._accumulate(g_rr, ri, rdiff, self.rob_amp, self.rob_denom, near)
            rep += F.rotate(g_rr, self.keep_right)
        grad = rep.copy()
        for t in range(att_pos.shape[1]):
            grad += F.attractor_gradient(positions, att_pos[:, t], att_k[:, t], att_w[:, t], self.eps)
        self._pairs = (oi, onorm, oclear, wclear, ri, rj, rdiff, rd)
        return grad, rep

    def _matrix_setup(self, n: int) -> None:
        """Buffers of the matrix path: columns are the M circle obstacles, the E edges of the polygon
        and segment obstacles (for the brake only; their field is summed per obstacle), the 4 walls,
        then the N robots."""
        m, ns = len(self.obstacles), len(self._edge_half)
        w0 = m + ns
        rb = w0 + 4
        self._mx_n = n
        self._out = np.zeros((n, rb + n, 2))  # unit normals from each thing toward each robot
        self._out[:, w0:rb] = F.WALL_NORMALS
        self._clear = np.zeros((n, rb + n))
        self._share = np.concatenate([np.ones(rb), np.full(n, 0.5)])
        amp = np.concatenate([np.full(m, self.obs_amp if self.form == "clearance" else 0.0),
                              np.zeros(ns), np.full(4, self.wall_amp)])
        self._amp_static = amp
        self._radii = np.concatenate([self.obs_r, self.robot_r])
        self._diag = (np.arange(n), rb + np.arange(n))
        self._kernels = None
        if not ns and not self.shaped and rb <= kernels.MATRIX_ROW_MAX:  # circles only: compiled (pfarena.kernels)
            geo, fld, brk = (kernels.kernel(k) for k in ("matrix_geometry", "matrix_field", "brake_matrix"))
            if geo is not None:
                self._kernels = (geo, fld, brk)
                self._arg_s, self._arg_c, self._arg_r = np.zeros((n, rb)), np.zeros((n, m)), np.zeros((n, n))
                self._u0 = amp * math.exp(-0.5)
                self._inside_slope = -self._u0 / self.sigma
                self._row = np.zeros(rb)
                self._allowed_buf = np.zeros((n, rb + n))
                self._compiled_args(n, m)

    def _compiled_args(self, n: int, m: int) -> None:
        """The compiled field's argument lists (by the kernels' parameter names), with every
        argument that is the same each call (the level's constants and the buffers) in place; a
        call fills in the rest (:data:`_GEO_P`, :data:`_FLD_PER_CALL`)."""
        sig2 = self.sigma * self.sigma
        self._centre = self.form == "centre" and m > 0 and self.obs_amp != 0.0
        self._robots = n > 1 and self.rob_amp != 0.0
        self._e = (np.zeros_like(self._arg_s), np.zeros_like(self._arg_c), np.zeros_like(self._arg_r))
        a = math.radians(self.keep_right)
        common = dict(obstacles=self.obstacles, out=self._out, clear=self._clear, sigma=float(self.sigma))
        geo = dict(common, radii=self._radii, r=self.robot_r, width=float(self.width), height=float(self.height),
                   c_static=-0.5 / sig2, c_centre=-1.0 / self.obs_denom, c_robot=-1.0 / self.rob_denom,
                   arg_s=self._arg_s, arg_c=self._arg_c, arg_r=self._arg_r)
        fld = dict(common, amp=self._amp_static, u0=self._u0, clear_cut=float(self.clear_cut), c_slope=-1.0 / sig2,
                   inside_slope=self._inside_slope, centre=self._centre, obs_amp=float(self.obs_amp),
                   obs_cut2=self.obs_cut * self.obs_cut, c_centre_grad=-2.0 / self.obs_denom,
                   zone2=self.zone * self.zone if self.zone > 0 else 0.0, robots=self._robots,
                   c_w=-2.0 * self.rob_amp / self.rob_denom, rob_cut2=self.rob_cut * self.rob_cut,
                   rot=self.keep_right != 0, rot_c=math.cos(a), rot_s=math.sin(a), eps2=self.eps * self.eps,
                   margin=float(self.margin), c_brake=BRAKE_FRACTION / self.dt,
                   accel2=2.0 * self.accel if math.isfinite(self.accel) else -1.0, share=self._share,
                   allowed=self._allowed_buf, row=self._row)
        self._geo_args = [geo.get(k) for k in _GEO_PARAMS]
        self._fld_args = [fld.get(k) for k in _FLD_PARAMS]
        missing = [k for i, k in enumerate(_GEO_PARAMS) if k not in geo and i != _GEO_P] + \
                  [k for i, k in enumerate(_FLD_PARAMS) if k not in fld and i not in _FLD_PER_CALL]
        if missing:  # a kernel parameter with no argument (a renamed one): say so instead of a typing error
            raise RuntimeError(f"Controller: no argument for the compiled field's {', '.join(missing)}")

    def _gradients_compiled(self, positions: np.ndarray, att_pos, att_k, att_w, fade_to):
        """:meth:`_gradients_matrix` in three compiled calls around numpy's exp: the same values,
        bit for bit (``tests/test_kernels.py``)."""
        geo, fld, _ = self._kernels
        n = len(positions)
        p = np.ascontiguousarray(positions, dtype=np.float64)
        args = self._geo_args
        args[_GEO_P] = p
        geo(*args)
        e_s, e_c, e_r = self._e
        np.exp(self._arg_s, out=e_s)
        if self._centre:
            np.exp(self._arg_c, out=e_c)
        else:
            e_c = self._arg_c
        if self._robots:
            np.exp(self._arg_r, out=e_r)
        else:
            e_r = self._arg_r
        grad, rep = np.empty((n, 2)), np.empty((n, 2))
        args = self._fld_args
        for k, v in zip(_FLD_PER_CALL, (p, e_s, e_c, e_r, np.ascontiguousarray(fade_to, dtype=np.float64),
                                        np.ascontiguousarray(att_pos, dtype=np.float64),
                                        np.ascontiguousarray(att_k, dtype=np.float64),
                                        np.ascontiguousarray(att_w, dtype=np.float64), self.brake, grad, rep)):
            args[k] = v
        fld(*args)
        self._pairs = None
        if self.brake:
            self._matrix = self._allowed_buf
        return grad, rep

    def _gradients_matrix(self, positions: np.ndarray, att_pos, att_k, att_w, fade_to):
        """:meth:`gradients` for small teams: every robot against every obstacle, wall and robot."""
        n = len(positions)
        if getattr(self, "_mx_n", None) != n:
            self._matrix_setup(n)
        if self._kernels is not None:
            return self._gradients_compiled(positions, att_pos, att_k, att_w, fade_to)
        m = len(self.obstacles)
        w0 = m + len(self._edge_half)
        rb = w0 + 4
        r = self.robot_r
        out, clear = self._out, self._clear
        centres = np.concatenate([self.obstacles, positions]) if m else positions
        diff = positions[:, None, :] - centres[None, :, :]  # (N, M+N, 2)
        d2 = np.einsum("nkj,nkj->nk", diff, diff)
        d = np.sqrt(d2)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = diff / d[..., None]
        unit[d == 0.0] = 0.0  # a robot's own column, or a robot exactly on a centre
        out[:, :m] = unit[:, :m]
        out[:, rb:] = unit[:, m:]
        cc = d - self._radii[None, :] - r[:, None]
        clear[:, :m] = cc[:, :m]
        if w0 > m:  # the shaped obstacles' edges
            dist, near = shapes.segment_distance(positions, self._edge_a, self._edge_b)
            ediff = positions[:, None, :] - near
            with np.errstate(invalid="ignore", divide="ignore"):
                out[:, m:w0] = np.where(dist[..., None] > 0, ediff / dist[..., None], 0.0)
            clear[:, m:w0] = dist - self._edge_half[None, :] - r[:, None]
        clear[:, w0:rb] = F.wall_clearance(positions, self.width, self.height, r)
        clear[:, rb:] = cc[:, m:]
        clear[self._diag] = np.inf
        # obstacles (clearance form) and walls: one profile over the static columns
        cs = clear[:, :rb]
        sig2 = self.sigma * self.sigma
        u = np.maximum(cs, 0.0) + self.sigma
        e = np.exp(u * u * (-0.5 / sig2)) * self._amp_static
        slope = e * u * (-1.0 / sig2)
        inside = cs < 0.0
        if inside.any():
            u0 = self._amp_static * math.exp(-0.5)
            e = np.where(inside, u0 - (u0 / self.sigma) * cs, e)
            slope = np.where(inside, -u0 / self.sigma, slope)
        far = cs > self.clear_cut
        e[far] = 0.0
        slope[far] = 0.0
        stat = np.einsum("nk,nkj->nj", slope, out[:, :rb])
        stat_u = e.sum(1)
        for o in self.shaped:  # the field of a polygon or segment: one clearance per obstacle
            c, nv = shapes.clearance(o, positions, r)
            u, sl = F.clearance_profile(c, self.obs_amp, self.sigma)
            far = c > self.clear_cut
            u[far] = 0.0
            sl[far] = 0.0
            stat += sl[:, None] * nv
            stat_u += u
        if self.form == "centre" and m and self.obs_amp != 0.0:
            uo = self.obs_amp * np.exp(d2[:, :m] * (-1.0 / self.obs_denom))
            uo[d2[:, :m] > self.obs_cut * self.obs_cut] = 0.0
            stat += np.einsum("nm,nmj->nj", uo * (-2.0 / self.obs_denom), diff[:, :m])
            stat_u += uo.sum(1)
        if self.zone > 0:
            fade, dfade = F.target_fade(positions, fade_to, self.zone)
            rep = stat * fade[:, None] + stat_u[:, None] * dfade
        else:
            rep = stat
        if n > 1 and self.rob_amp != 0.0:
            dr2 = d2[:, m:]
            w = np.exp(dr2 * (-1.0 / self.rob_denom))
            w *= -2.0 * self.rob_amp / self.rob_denom
            w[dr2 > self.rob_cut * self.rob_cut] = 0.0
            rep += F.rotate(np.einsum("nm,nmj->nj", w, diff[:, m:]), self.keep_right)
        grad = rep.copy()
        for t in range(att_pos.shape[1]):
            grad += F.attractor_gradient(positions, att_pos[:, t], att_k[:, t], att_w[:, t], self.eps)
        self._pairs = None
        if self.brake:
            share = self._share
            self._matrix = self._allowed(np.maximum(clear - self.margin, 0.0), share)
        return grad, rep

    def _allowed(self, c: np.ndarray, share: np.ndarray) -> np.ndarray:
        """Largest approach speed toward things at clearance ``c`` (beyond the margin), of which this
        robot may use ``share``: ``share * min(BRAKE_FRACTION c / dt, sqrt(2 a share c))``."""
        allowed = c * (BRAKE_FRACTION / self.dt)
        if math.isfinite(self.accel):
            np.minimum(allowed, np.sqrt(c * share * (2.0 * self.accel)), out=allowed)
        allowed *= share
        return allowed

    def _brake_matrix(self, velocity: np.ndarray) -> np.ndarray:
        out, allowed = self._out, self._matrix
        if self._kernels is not None:
            v = np.ascontiguousarray(velocity, dtype=np.float64)
            res = np.empty_like(v)
            return res if self._kernels[2](v, out, allowed, res) else velocity
        approach = -np.einsum("nj,nkj->nk", velocity, out)  # speed toward each thing
        excess = approach - allowed
        if not (excess > 0).any():
            return velocity
        np.maximum(excess, 0.0, out=excess)
        v = velocity + np.einsum("nk,nkj->nj", excess, out)
        approach = -np.einsum("nj,nkj->nk", v, out)
        over = approach > allowed * (1.0 + 1e-9)
        if over.any():
            with np.errstate(invalid="ignore", divide="ignore"):
                ratio = np.where(over, allowed / approach, 1.0).min(1)
            v *= ratio[:, None]
        return v

    def team_gradient(self, positions: np.ndarray, att_pos, att_k, att_w) -> np.ndarray:
        """grad U_i at p_i for every robot, ``(N, 2)`` (see :meth:`gradients`)."""
        return self.gradients(positions, att_pos, att_k, att_w)[0]

    @staticmethod
    def _accumulate(g, i, diff, amp, denom, near=None) -> None:
        """Add the Gaussians' gradient ``-(2A/denom) diff exp(-|diff|^2/denom)`` over pairs to ``g``
        (only the pairs ``near``, bool, when given)."""
        fast = kernels.kernel("pair_exponents") if near is not None and np.shape(diff) == (len(near), 2) else None
        if fast is not None:  # the same arithmetic in two compiled passes around numpy's exp
            sel, arg = np.empty(len(near), dtype=np.intp), np.empty(len(near))
            m = fast(np.ascontiguousarray(diff, dtype=np.float64), near, float(denom), sel, arg)
            kernels.kernel("pair_scatter")(i, diff, sel[:m], np.exp(arg[:m]), -2.0 * amp / denom, g,
                                           np.empty_like(g))
            return
        if near is not None:
            i, diff = i[near], diff[near]
        w = (-2.0 * amp / denom) * np.exp(-np.einsum("pj,pj->p", diff, diff) / denom)
        g[:, 0] += np.bincount(i, weights=w * diff[:, 0], minlength=len(g))
        g[:, 1] += np.bincount(i, weights=w * diff[:, 1], minlength=len(g))

    # -- the command -----------------------------------------------------------------------------

    def step(self, grad: np.ndarray, rng: np.random.Generator | None = None, positions=None,
             targets=None) -> np.ndarray:
        """Stages 1-2: the step ``-grad U`` (plus seeded noise), clipped to ``max_step``, and, given
        ``positions`` and active ``targets`` ``(N, 2)``, to ``arrival_gain`` times the distance left.
        ``(N, 2)`` world units per control step."""
        return self.settle(self.raw_step(grad, rng), positions, targets)

    def raw_step(self, grad: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Stage 1 before any clip: ``-grad U`` plus the seeded noise, ``(N, 2)``."""
        step = -grad
        if self.noise > 0 and rng is not None:
            step = step + rng.normal(0.0, self.noise, size=step.shape)
        return step

    def settle(self, step: np.ndarray, positions=None, targets=None) -> np.ndarray:
        """``step`` ``(N, 2)`` clipped to ``max_step`` and, given ``positions`` and active
        ``targets``, to ``arrival_gain`` times the distance left."""
        if positions is not None and targets is not None:
            fast = kernels.kernel("settle")
            if fast is not None and np.shape(step) == np.shape(positions) == np.shape(targets) \
                    and np.ndim(step) == 2:  # the same arithmetic, one compiled call (else numpy broadcasts)
                out = np.empty(np.shape(step))
                fast(np.ascontiguousarray(step, dtype=np.float64), np.ascontiguousarray(positions, dtype=np.float64),
                     np.ascontiguousarray(targets, dtype=np.float64), float(self.max_step),
                     float(self.arrival_gain), out)
                return out
        norm = np.hypot(step[:, 0], step[:, 1])
        limit = self.max_step
        if positions is not None and targets is not None:
            left = targets - positions
            limit = np.minimum(limit, self.arrival_gain * np.hypot(left[:, 0], left[:, 1]))
        scale = np.minimum(1.0, limit / np.maximum(norm, 1e-300))
        return step * scale[:, None]

    def command(self, grad: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Stage 1 alone: the clipped gradient step (``(N, 2)`` world units per step)."""
        return self.step(grad, rng)

    def safe_velocity(self, velocity: np.ndarray) -> np.ndarray:
        """Stage 4: ``velocity`` ``(N, 2)`` units/s with every approach component limited (module
        docstring), using the neighbour pairs of the last :meth:`gradients` call. A no-op with
        ``safety = none``."""
        if not self.brake:
            return velocity
        if self.matrix:
            return self._brake_matrix(velocity) if self._matrix is not None else velocity
        if self._pairs is None:
            return velocity
        oi, onorm, oclear, wclear, ri, rj, rdiff, rd = self._pairs
        n = len(velocity)
        fast = kernels.kernel("brake_pairs")
        if fast is not None:  # the same constraints, corrections and sums, one compiled call
            v = np.ascontiguousarray(velocity, dtype=np.float64)
            out = np.empty_like(v)
            walls = wclear is not None
            ok = fast(v, oi, np.ascontiguousarray(onorm), oclear, wclear if walls else np.zeros((n, 4)), _TOWARD_WALLS,
                      ri, rj,
                      np.ascontiguousarray(rdiff), rd, self.robot_r, float(self.brake_reach), float(self.brake_reach_rr),
                      float(self.margin), BRAKE_FRACTION / self.dt,
                      2.0 * self.accel if math.isfinite(self.accel) else -1.0, walls, out)
            return out if ok else velocity
        # Constraints: robot index, unit normal toward the thing, clearance left, share of it.
        idx, nrm, clr, share = [], [], [], []
        if len(oi):
            near = oclear <= self.brake_reach
            idx.append(oi[near])
            nrm.append(-onorm[near])
            clr.append(oclear[near])
            share.append(np.ones(np.count_nonzero(near)))
        if wclear is not None:
            wi, wk = np.nonzero(wclear <= self.brake_reach)
            idx.append(wi)
            nrm.append(_TOWARD_WALLS[wk])
            clr.append(wclear[wi, wk])
            share.append(np.ones(len(wi)))
        if len(ri):
            rclear = rd - self.robot_r[ri] - self.robot_r[rj]
            near = rclear <= self.brake_reach_rr
            with np.errstate(invalid="ignore", divide="ignore"):
                toward = np.where(rd[near, None] > 0, -rdiff[near] / rd[near, None], 0.0)
            idx.append(ri[near])
            nrm.append(toward)
            clr.append(rclear[near])
            share.append(np.full(np.count_nonzero(near), 0.5))
        if not idx:
            return velocity
        i = np.concatenate(idx)
        if not len(i):
            return velocity
        nv = np.concatenate(nrm)
        c = np.maximum(np.concatenate(clr) - self.margin, 0.0)
        s = np.concatenate(share)
        allowed = self._allowed(c, s)
        v = velocity.copy()
        # Remove the excess approach along each normal (exact for one constraint or orthogonal ones) ...
        approach = np.einsum("pj,pj->p", np.take(v, i, axis=0), nv)
        excess = np.maximum(approach - allowed, 0.0)
        if np.count_nonzero(excess):
            v[:, 0] -= np.bincount(i, weights=excess * nv[:, 0], minlength=n)
            v[:, 1] -= np.bincount(i, weights=excess * nv[:, 1], minlength=n)
            # ... then, where several constraints interact, scale down until every one holds.
            approach = np.einsum("pj,pj->p", np.take(v, i, axis=0), nv)
            over = approach > allowed * (1.0 + 1e-9)
            if np.count_nonzero(over):
                ratio = np.ones(n)
                np.minimum.at(ratio, i[over], allowed[over] / approach[over])
                v *= ratio[:, None]
        return v

    # -- the field one robot sees, anywhere --------------------------------------------------

    def static_view(self, pts: np.ndarray, robot_radius: float):
        """Potential ``(K,)`` and gradient ``(K, 2)`` of the obstacles and walls for a robot of
        ``robot_radius`` at ``pts`` ``(K, 2)``."""
        return F.static_field(pts, self.obstacles, self.obs_r, self.form, self.obs_amp, self.sigma, self.tol,
                              self.wall_amp, self.width, self.height, robot_radius, self.shaped)

    def view(self, i: int, points, others: np.ndarray, att_pos, att_k, att_w):
        """Potential ``(K,)`` and gradient ``(K, 2)`` of U_i at ``points`` ``(K, 2)`` (the robot-robot
        part unturned: ``keep_right`` turns the force, which then is not a gradient).

        ``others``: positions of the robots other than i ``(N-1, 2)``; ``att_*``: robot i's rows.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        pot, grad = self.static_view(pts, float(self.robot_r[i]))
        if self.zone > 0 and len(att_k):
            fade, dfade = F.target_fade(pts, np.asarray(att_pos[0], dtype=np.float64), self.zone)
            grad = grad * fade[:, None] + pot[:, None] * dfade
            pot = pot * fade
        for t in range(len(att_k)):
            pot += F.attractor_potential(pts, att_pos[t], att_k[t], att_w[t], self.eps)
            grad += F.attractor_gradient(pts, att_pos[t], att_k[t], att_w[t], self.eps)
        pot += F.gaussian_potential(pts, others, self.rob_amp, self.rob_denom, self.tol)
        grad += F.gaussian_gradient(pts, others, self.rob_amp, self.rob_denom, self.tol)
        return pot, grad

    def static_potential(self, points, robot_radius: float | None = None) -> np.ndarray:
        """Obstacle and wall potential at ``points`` ``(K, 2)`` -- the renderer's cached layer
        (for the smallest robot unless ``robot_radius`` is given)."""
        r = float(self.robot_r.min()) if robot_radius is None else robot_radius
        return self.static_view(np.asarray(points, dtype=np.float64).reshape(-1, 2), r)[0]
