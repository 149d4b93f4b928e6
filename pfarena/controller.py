"""The potential-field controller: which terms each robot sees, their gradient, and the
commanded step (gradient descent, at most ``max_step`` long).

Every robot i sees

    U_i(p) = O(p) + sum_t [ k_t |p - a_t|^2 - w_t / (|p - a_t|^2 + eps^2) ] + R_i(p)

with O the obstacle Gaussians (eq. 1), R_i the other robots' Gaussians (eq. 17) and up to two
attractor terms ``(a_t, k_t, w_t)`` chosen by the mode:

* ``sum`` (eq. 9, literal): the task target (goal or home) with ``k = alpha``, plus the nearest
  charger with ``k = gamma_i = beta / B_i``. Both are always on.
* ``switch`` (eqs. 15/16, the paper's stated intent): one attractor. While ``B_i > beta/alpha``
  it is the task target with ``k = alpha``; once the battery falls below, the nearest charger with
  ``k = gamma_i``, held (the sim latches it) until the robot is charged.

Arrays are ``(N, ...)`` over robots; there is no Python loop over robots.
"""

from __future__ import annotations

import numpy as np

from . import field as F
from .level import Level

MODES = ("sum", "switch")


class Controller:
    """Field evaluation and gradient-descent commands for one level."""

    def __init__(self, level: Level):
        fp = level.field
        self.mode = level.controller.mode
        self.max_step = level.controller.max_step
        self.noise = level.controller.noise
        self.alpha = fp.alpha
        self.beta = fp.beta
        self.well = fp.well_strength
        self.eps = fp.epsilon
        self.tol = fp.cutoff_tolerance
        self.obs_amp = fp.obstacle_amplitude
        self.obs_denom = 2.0 * fp.obstacle_sigma**2
        self.rob_amp = fp.robot_amplitude_factor * fp.obstacle_amplitude
        self.rob_denom = fp.robot_sigma_factor * fp.obstacle_sigma**2
        self.obstacles = np.array([[o.x, o.y] for o in level.obstacles], dtype=np.float64).reshape(-1, 2)
        self.rob_cut = F.gaussian_cutoff(self.rob_denom, self.tol)
        self.obs_cut = F.gaussian_cutoff(self.obs_denom, self.tol)
        n, m = len(level.robots), len(self.obstacles)
        # Small teams: obstacles and robots in one dense pass with per-centre parameters.
        self.dense = n * (n + m) <= F.DENSE_PAIR_LIMIT
        self._coef = np.concatenate([np.full(m, -2.0 * self.obs_amp / self.obs_denom),
                                     np.full(n, -2.0 * self.rob_amp / self.rob_denom)])
        self._inv_denom = np.concatenate([np.full(m, 1.0 / self.obs_denom), np.full(n, 1.0 / self.rob_denom)])
        self._cut2 = np.concatenate([np.full(m, self.obs_cut**2), np.full(n, self.rob_cut**2)])
        self._obs_tree = None
        self._alpha_col = None
        self._well_cache: dict[tuple[int, int], np.ndarray] = {}

    # -- the terms -----------------------------------------------------------------------------

    def gamma(self, battery: np.ndarray) -> np.ndarray:
        """gamma_i = beta / B_i (eq. 3); a flat battery gives a large finite value."""
        return self.beta / np.maximum(battery, 1e-9)

    def attractors(self, task_pos: np.ndarray, charger_pos: np.ndarray | None, battery: np.ndarray,
                   to_charger: np.ndarray):
        """Attractor terms for every robot: positions ``(N, T, 2)``, strengths and well weights ``(N, T)``.

        ``task_pos`` (N, 2): each robot's goal or home. ``charger_pos`` (N, 2): its charger (nearest,
        or latched), or None when the level has none. ``to_charger`` (N,) bool: switch-mode latch.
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

    # -- field of the whole team, at the robots ----------------------------------------------

    def team_gradient(self, positions: np.ndarray, att_pos, att_k, att_w) -> np.ndarray:
        """grad U_i at p_i for every robot, ``(N, 2)``. A robot's own Gaussian has zero gradient
        at its centre, so including it changes nothing and needs no mask."""
        if self.dense:
            centres = np.concatenate([self.obstacles, positions])
            g = F.gaussian_mix_gradient(positions, centres, self._coef, self._inv_denom, self._cut2)
        else:
            g = self._sparse_gaussians(positions)
        for t in range(att_pos.shape[1]):
            g += F.attractor_gradient(positions, att_pos[:, t], att_k[:, t], att_w[:, t], self.eps)
        return g

    def _sparse_gaussians(self, positions: np.ndarray) -> np.ndarray:
        """Obstacle and robot Gaussians for large teams: neighbours within the cutoffs from KD-trees
        (the obstacles' tree is built once), so the cost grows with close pairs, not N*(N+M)."""
        from scipy.spatial import cKDTree

        n = len(positions)
        g = np.zeros((n, 2))
        tree = cKDTree(positions)
        if len(self.obstacles):
            if self._obs_tree is None:
                self._obs_tree = cKDTree(self.obstacles)
            sdm = tree.sparse_distance_matrix(self._obs_tree, self.obs_cut, output_type="ndarray")
            self._accumulate(g, positions, self.obstacles, sdm["i"], sdm["j"], self.obs_amp, self.obs_denom)
        if n > 1:
            i, j = F.neighbour_pairs(positions, self.rob_cut, tree)
            self._accumulate(g, positions, positions, i, j, self.rob_amp, self.rob_denom)
        return g

    @staticmethod
    def _accumulate(g, points, centres, i, j, amp, denom) -> None:
        i = i.astype(np.intp)
        diff = points[i] - centres[j.astype(np.intp)]
        w = (-2.0 * amp / denom) * np.exp(-np.einsum("pj,pj->p", diff, diff) / denom)
        g[:, 0] += np.bincount(i, weights=w * diff[:, 0], minlength=len(g))
        g[:, 1] += np.bincount(i, weights=w * diff[:, 1], minlength=len(g))

    def command(self, grad: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Gradient-descent step ``-grad U`` clipped to ``max_step`` (plus optional seeded noise,
        after which it is clipped again). ``(N, 2)`` world units per control step."""
        step = -grad
        if self.noise > 0 and rng is not None:
            step = step + rng.normal(0.0, self.noise, size=step.shape)
        norm = np.hypot(step[:, 0], step[:, 1])
        scale = np.minimum(1.0, self.max_step / np.maximum(norm, 1e-300))
        return step * scale[:, None]

    # -- the field one robot sees, anywhere --------------------------------------------------

    def view(self, i: int, points, others: np.ndarray, att_pos, att_k, att_w):
        """Potential ``(K,)`` and gradient ``(K, 2)`` of U_i at ``points`` ``(K, 2)``.

        ``others``: positions of the robots other than i ``(N-1, 2)``; ``att_*``: robot i's rows.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        pot = F.gaussian_potential(pts, self.obstacles, self.obs_amp, self.obs_denom, self.tol)
        grad = F.gaussian_gradient(pts, self.obstacles, self.obs_amp, self.obs_denom, self.tol)
        for t in range(len(att_k)):
            pot += F.attractor_potential(pts, att_pos[t], att_k[t], att_w[t], self.eps)
            grad += F.attractor_gradient(pts, att_pos[t], att_k[t], att_w[t], self.eps)
        pot += F.gaussian_potential(pts, others, self.rob_amp, self.rob_denom, self.tol)
        grad += F.gaussian_gradient(pts, others, self.rob_amp, self.rob_denom, self.tol)
        return pot, grad

    def static_potential(self, points) -> np.ndarray:
        """Obstacle potential only (eq. 1) at ``points`` ``(K, 2)`` -- the renderer's cached layer."""
        return F.gaussian_potential(points, self.obstacles, self.obs_amp, self.obs_denom, self.tol)
