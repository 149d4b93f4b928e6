"""Field math (pfarena.field): every analytic gradient against central finite differences,
the dense and KD-tree neighbour paths, the softened well, and the docs/paper-notes.md (1)/§3 numbers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pfarena import field as F
from pfarena.level import PAPER_LITERAL
from pfarena.sim import Simulation

H = 1e-6  # finite-difference step (world units)


def fd_grad(fun, pts, h=H):
    """Central finite-difference gradient of a vectorised potential ``fun((K,2)) -> (K,)``."""
    pts = np.asarray(pts, dtype=np.float64)
    out = np.empty_like(pts)
    for ax in range(2):
        e = np.zeros(2)
        e[ax] = h
        out[:, ax] = (fun(pts + e) - fun(pts - e)) / (2 * h)
    return out


def assert_grad_close(analytic, numeric, rel=1e-6, abs_=1e-7):
    err = np.abs(analytic - numeric)
    scale = np.maximum(np.abs(numeric), 1.0)
    assert np.all(err <= rel * scale + abs_), f"max error {err.max():.3g} at {np.unravel_index(err.argmax(), err.shape)}"


def sample_points(rng, centres, k_far=200, k_near=100, near=0.05):
    """Random points over the 20x20 map plus points within ``near`` of random centres."""
    far = rng.uniform(-1.0, 21.0, size=(k_far, 2))
    pick = centres[rng.integers(0, len(centres), size=k_near)]
    close = pick + rng.uniform(-near, near, size=(k_near, 2))
    return np.vstack([far, close])


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


# -- Gaussian terms ----------------------------------------------------------------------------


@pytest.mark.parametrize("amp,denom", [(10.0, 2.0 * 1.0**2),        # obstacle, eq. 1, sigma = 1
                                       (3.0, 2.0 * 0.4**2),         # obstacle, narrow
                                       (10.0 / 5, 1.0**2 / 16.0),   # robot, eq. 17: A/5, sigma^2/16
                                       (7.0 / 5, 1.5**2 / 16.0)])
def test_gaussian_gradient_matches_finite_differences(rng, amp, denom):
    centres = rng.uniform(0, 20, size=(7, 2))
    pts = sample_points(rng, centres)
    # The points must see the Gaussians: many are close to a centre.
    assert np.abs(F.gaussian_gradient(pts, centres, amp, denom)).max() > 0.1 * amp / math.sqrt(denom)
    ana = F.gaussian_gradient(pts, centres, amp, denom)
    num = fd_grad(lambda p: F.gaussian_potential(p, centres, amp, denom), pts)
    assert_grad_close(ana, num)


def test_gaussian_values_and_gradient_formula():
    # One centre at the origin: U = A exp(-d^2/denom), dU/dx = -(2x/denom) U.
    p = np.array([[0.3, -0.2]])
    u = F.gaussian_potential(p, [[0.0, 0.0]], 2.0, 1.0 / 16.0)
    assert u[0] == pytest.approx(2.0 * math.exp(-(0.09 + 0.04) * 16.0), rel=1e-14)
    g = F.gaussian_gradient(p, [[0.0, 0.0]], 2.0, 1.0 / 16.0)
    assert g[0] == pytest.approx([-32.0 * 0.3 * u[0], -32.0 * -0.2 * u[0]], rel=1e-12)
    # Exactly on the centre the gradient is zero (a robot's own Gaussian is harmless).
    assert F.gaussian_gradient([[4.0, 4.0]], [[4.0, 4.0]], 2.0, 0.1).tolist() == [[0.0, 0.0]]


def test_gaussians_sum_over_centres(rng):
    centres = rng.uniform(0, 20, size=(5, 2))
    pts = rng.uniform(0, 20, size=(50, 2))
    total = F.gaussian_gradient(pts, centres, 4.0, 2.0)
    parts = sum(F.gaussian_gradient(pts, c[None], 4.0, 2.0) for c in centres)
    np.testing.assert_allclose(total, parts, rtol=1e-12, atol=1e-15)


# -- dense vs KD-tree neighbour search ---------------------------------------------------------


def test_close_pairs_dense_and_kdtree_agree(rng, monkeypatch):
    pts = rng.uniform(0, 20, size=(300, 2))
    centres = rng.uniform(0, 20, size=(40, 2))
    cut = 2.5
    monkeypatch.setattr(F, "DENSE_PAIR_LIMIT", 10**12)
    dense = F.close_pairs(pts, centres, cut)
    monkeypatch.setattr(F, "DENSE_PAIR_LIMIT", 0)
    tree = F.close_pairs(pts, centres, cut)
    assert len(dense[0]) > 100  # a non-trivial set of pairs
    np.testing.assert_array_equal(dense[0], tree[0])
    np.testing.assert_array_equal(dense[1], tree[1])
    np.testing.assert_array_equal(dense[2], tree[2])
    # Brute force: exactly the pairs within the cutoff, sorted by (i, j).
    d = np.linalg.norm(pts[:, None] - centres[None], axis=2)
    bi, bj = np.nonzero(d <= cut)
    np.testing.assert_array_equal(tree[0], bi)
    np.testing.assert_array_equal(tree[1], bj)


def test_kdtree_path_taken_for_large_problems(rng, monkeypatch):
    """K*M above DENSE_PAIR_LIMIT with a finite cutoff goes through scipy's cKDTree."""
    import scipy.spatial

    calls = []
    real = scipy.spatial.cKDTree

    def spy(*a, **kw):
        calls.append(1)
        return real(*a, **kw)

    monkeypatch.setattr(scipy.spatial, "cKDTree", spy)
    if hasattr(F, "cKDTree"):  # imported at module level instead of per call
        monkeypatch.setattr(F, "cKDTree", spy)
    pts = rng.uniform(0, 20, size=(2000, 2))
    centres = rng.uniform(0, 20, size=(20, 2))
    assert len(pts) * len(centres) > F.DENSE_PAIR_LIMIT
    F.gaussian_gradient(pts, centres, 10.0, 2.0, tol=1e-6)
    assert calls, "the KD-tree path was not used"
    calls.clear()
    F.gaussian_gradient(pts[:10], centres, 10.0, 2.0, tol=1e-6)
    assert not calls, "a small problem should be evaluated densely"


@pytest.mark.parametrize("amp,denom", [(10.0, 2.0), (2.0, 1.0 / 16.0)])
def test_kdtree_gradient_matches_finite_differences_and_dense(rng, monkeypatch, amp, denom):
    tol = 1e-6
    centres = rng.uniform(0, 20, size=(60, 2))
    pts = sample_points(rng, centres, k_far=600, k_near=300)
    assert len(pts) * len(centres) > F.DENSE_PAIR_LIMIT  # KD-tree path without any patch
    cut = F.gaussian_cutoff(denom, tol)
    # Keep finite differences away from the cutoff radius, where the truncated field has a
    # step of tol*amp (a jump, not a slope).
    d = np.linalg.norm(pts[:, None] - centres[None], axis=2)
    pts = pts[np.all(np.abs(d - cut) > 1e-3, axis=1)]
    ana_tree = F.gaussian_gradient(pts, centres, amp, denom, tol)
    num = fd_grad(lambda p: F.gaussian_potential(p, centres, amp, denom, tol), pts)
    assert_grad_close(ana_tree, num)
    monkeypatch.setattr(F, "DENSE_PAIR_LIMIT", 10**12)
    ana_dense = F.gaussian_gradient(pts, centres, amp, denom, tol)
    np.testing.assert_allclose(ana_tree, ana_dense, rtol=1e-12, atol=1e-15)
    pot_dense = F.gaussian_potential(pts, centres, amp, denom, tol)
    monkeypatch.setattr(F, "DENSE_PAIR_LIMIT", 0)
    np.testing.assert_allclose(F.gaussian_potential(pts, centres, amp, denom, tol), pot_dense, rtol=1e-12, atol=1e-15)
    # The truncation costs at most tol*amp per centre compared with the untruncated sum.
    full = F.gaussian_gradient(pts, centres, amp, denom, 0.0)
    bound = len(centres) * tol * amp * 2.0 * cut / denom
    assert np.abs(ana_tree - full).max() <= bound


def test_gaussian_mix_gradient_matches_separate_terms_and_fd(rng):
    """Per-centre parameters in one dense pass = obstacle Gaussians + robot Gaussians."""
    obs = rng.uniform(0, 20, size=(5, 2))
    rob = rng.uniform(0, 20, size=(6, 2))
    A, den_o, den_r = 10.0, 2.0, 1.0 / 16.0
    tol = 1e-6
    cut_o, cut_r = F.gaussian_cutoff(den_o, tol), F.gaussian_cutoff(den_r, tol)
    centres = np.vstack([obs, rob])
    coef = np.r_[np.full(5, -2 * A / den_o), np.full(6, -2 * (A / 5) / den_r)]
    inv = np.r_[np.full(5, 1 / den_o), np.full(6, 1 / den_r)]
    cut2 = np.r_[np.full(5, cut_o**2), np.full(6, cut_r**2)]
    pts = sample_points(rng, centres, k_far=200, k_near=200, near=0.3)
    mix = F.gaussian_mix_gradient(pts, centres, coef, inv, cut2)
    sep = F.gaussian_gradient(pts, obs, A, den_o, tol) + F.gaussian_gradient(pts, rob, A / 5, den_r, tol)
    np.testing.assert_allclose(mix, sep, rtol=1e-12, atol=1e-14)
    d = np.linalg.norm(pts[:, None] - centres[None], axis=2)
    far = np.all(np.abs(d - np.sqrt(cut2)) > 1e-3, axis=1)
    num = fd_grad(lambda p: F.gaussian_potential(p, obs, A, den_o, tol) + F.gaussian_potential(p, rob, A / 5, den_r, tol),
                  pts[far])
    assert_grad_close(mix[far], num)


def test_neighbour_pairs_matches_brute_force(rng):
    pts = rng.uniform(0, 20, size=(400, 2))
    i, j = F.neighbour_pairs(pts, 0.8)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    bi, bj = np.nonzero((d <= 0.8) & ~np.eye(len(pts), dtype=bool))
    got = sorted(zip(i.tolist(), j.tolist()))
    assert len(got) > 50 and got == sorted(zip(bi.tolist(), bj.tolist()))
    i2, j2 = F.neighbour_pairs(pts, 0.8)
    assert i.tolist() == i2.tolist() and j.tolist() == j2.tolist()  # deterministic order


def test_gaussian_cutoff():
    denom, tol = 2.0, 1e-6
    r = F.gaussian_cutoff(denom, tol)
    assert math.exp(-r * r / denom) == pytest.approx(tol, rel=1e-12)


# -- attractor (eqs. 2/3, softened) --------------------------------------------------------------


@pytest.mark.parametrize("eps", [0.5, 0.1, 0.02])
@pytest.mark.parametrize("k", [0.05, 0.5, 3.0])
def test_attractor_gradient_matches_finite_differences(rng, eps, k):
    target = np.array([7.0, 11.0])
    pts = sample_points(rng, target[None], k_far=100, k_near=100, near=3 * eps)
    ana = F.attractor_gradient(pts, target, k, 1.0, eps)
    # Near the well the gradient changes on the scale eps: use a step well below it.
    num = fd_grad(lambda p: F.attractor_potential(p, target, k, 1.0, eps), pts, h=eps * 1e-5)
    assert_grad_close(ana, num, rel=1e-5, abs_=1e-6)


def test_attractor_per_point_targets_and_strengths(rng):
    """targets (K,2) and strengths (K,) -- how the controller calls it for N robots."""
    pts = rng.uniform(0, 20, size=(30, 2))
    tg = rng.uniform(0, 20, size=(30, 2))
    k = rng.uniform(0.01, 2.0, size=30)
    w = 1.7
    ana = F.attractor_gradient(pts, tg, k, w, 0.3)
    num = fd_grad(lambda p: F.attractor_potential(p, tg, k, w, 0.3), pts)
    assert_grad_close(ana, num)
    for i in (0, 7, 29):
        np.testing.assert_allclose(ana[i], F.attractor_gradient(pts[i:i + 1], tg[i], k[i], w, 0.3)[0], rtol=1e-14)


def test_analysis_table_correct_gradient():
    """docs/paper-notes.md (1): p=(5,7.5), g=(3,4), alpha=0.05, unsoftened."""
    p, g = np.array([[5.0, 7.5]]), np.array([3.0, 4.0])
    ana = F.attractor_gradient(p, g, 0.05, 1.0, eps=0.0)[0]
    assert ana == pytest.approx([0.215148, 0.376509], abs=5e-7)
    num = fd_grad(lambda q: F.attractor_potential(q, g, 0.05, 1.0, eps=0.0), p)[0]
    assert num == pytest.approx([0.215148, 0.376509], abs=5e-7)
    assert ana == pytest.approx(num, rel=1e-8)


def test_paper_d3_gradient_is_wrong():
    p, g = np.array([[5.0, 7.5]]), np.array([3.0, 4.0])
    paper = F.paper_attractor_gradient(p, g, 0.05, 1.0)[0]
    assert paper == pytest.approx([0.261063, 0.456861], abs=5e-7)
    num = fd_grad(lambda q: F.attractor_potential(q, g, 0.05, 1.0, eps=0.0), p)[0]
    assert np.abs(paper - num).min() > 0.04  # off by ~20%, in both components


def test_force_finite_exactly_on_target():
    g = np.array([3.0, 4.0])
    for eps in (0.5, 1e-3):
        grad = F.attractor_gradient([g], g, 0.05, 1.0, eps)
        assert grad.tolist() == [[0.0, 0.0]]
        pot = F.attractor_potential([g], g, 0.05, 1.0, eps)
        assert pot[0] == pytest.approx(-1.0 / eps**2)
        assert np.isfinite(pot).all()


@pytest.mark.parametrize("well,eps", [(1.0, 0.5), (1.0, 0.05), (2.5, 0.2)])
def test_well_gradient_bound(well, eps):
    """|grad of -w/(d^2+eps^2)| <= well_gradient_bound, with equality at d = eps/sqrt(3)."""
    d = np.linspace(0.0, 10 * eps, 20001)
    pts = np.stack([d, np.zeros_like(d)], axis=1)
    g = F.attractor_gradient(pts, [0.0, 0.0], 0.0, well, eps)  # the well alone (k = 0)
    mag = np.linalg.norm(g, axis=1)
    bound = F.well_gradient_bound(well, eps)
    assert mag.max() <= bound * (1 + 1e-12)
    assert mag.max() >= bound * (1 - 1e-6)
    peak = F.attractor_gradient([[eps / math.sqrt(3), 0.0]], [0.0, 0.0], 0.0, well, eps)
    assert np.linalg.norm(peak) == pytest.approx(bound, rel=1e-12)
    # In a random direction too.
    rng = np.random.default_rng(5)
    ang = rng.uniform(0, 2 * np.pi, 5000)
    r = rng.uniform(0, 5 * eps, 5000)
    pts = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
    assert np.linalg.norm(F.attractor_gradient(pts, [0, 0], 0.0, well, eps), axis=1).max() <= bound * (1 + 1e-12)


def test_summed_field_gradient(rng):
    """Obstacles + robots + goal + charger, as the controller sums them."""
    obs = rng.uniform(0, 20, size=(5, 2))
    robots = rng.uniform(0, 20, size=(4, 2))
    goal, charger = np.array([17.5, 17.5]), np.array([17.0, 3.0])
    gamma, eps = 1.5 / 42.0, 0.5

    def pot(p):
        return (F.gaussian_potential(p, obs, 10.0, 2.0) + F.gaussian_potential(p, robots, 2.0, 1 / 16)
                + F.attractor_potential(p, goal, 0.05, 1.0, eps) + F.attractor_potential(p, charger, gamma, 1.0, eps))

    def grad(p):
        return (F.gaussian_gradient(p, obs, 10.0, 2.0) + F.gaussian_gradient(p, robots, 2.0, 1 / 16)
                + F.attractor_gradient(p, goal, 0.05, 1.0, eps) + F.attractor_gradient(p, charger, gamma, 1.0, eps))

    pts = sample_points(rng, np.vstack([obs, robots, goal, charger]), k_far=200, k_near=200, near=0.2)
    assert_grad_close(grad(pts), fd_grad(pot, pts))


def test_nearest():
    c = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0]])
    assert F.nearest([[1.0, 1.0], [9.0, 0.0], [5.0, 0.0]], c).tolist() == [0, 1, 0]


# -- the full field a robot sees -----------------------------------------------------------------


def _sim_points(sim, i, rng):
    """Points near everything robot i's field contains (other robots, obstacles, its targets),
    kept away from the Gaussians' cutoff radius (where the truncated field has a tiny step)."""
    c = sim.ctrl
    others = np.delete(sim.positions, i, axis=0)
    centres = np.vstack([others, c.obstacles, sim.place_pos])
    pts = sample_points(rng, centres, k_far=200, k_near=300, near=0.4)
    cut_o = F.gaussian_cutoff(c.obs_denom, c.tol)
    d_o = np.linalg.norm(pts[:, None] - c.obstacles[None], axis=2)
    d_r = np.linalg.norm(pts[:, None] - others[None], axis=2)
    keep = np.all(np.abs(d_o - cut_o) > 1e-3, axis=1) & np.all(np.abs(d_r - c.rob_cut) > 1e-3, axis=1)
    return pts[keep]


@pytest.mark.parametrize("mode", ["switch", "sum"])
def test_simulation_gradient_matches_potential(paper_level, rng, mode):
    level = paper_level.with_overrides({"controller.mode": mode})
    sim = Simulation(level)
    for _ in sim.run(150):
        pass
    if mode == "switch":
        # Run on until some robot has switched to its charger (gamma_i = beta/B_i attractor).
        for _ in range(1500):
            if "to_charger" in sim.mode_names():
                break
            sim.step()
        assert "to_charger" in sim.mode_names()
    for i in range(sim.n):
        pts = _sim_points(sim, i, rng)
        ana = sim.gradient(i, pts)
        num = fd_grad(lambda p: sim.potential(i, p), pts)
        assert_grad_close(ana, num, rel=1e-5, abs_=1e-6)


def test_simulation_potential_is_the_documented_sum(paper_level):
    """U_i = obstacles + other robots (not itself) + alpha*|p-task|^2 well + gamma_i*|p-charger|^2 well
    with gamma_i = beta/B_i (sum mode, so both attractors are on)."""
    level = paper_level.with_overrides({**PAPER_LITERAL, "controller.mode": "sum"})
    fp = level.field
    sim = Simulation(level)
    for _ in sim.run(60):
        pass
    pos, bat = sim.positions, sim.batteries
    assert len(set(np.round(bat, 6))) == sim.n  # batteries differ, so gamma_i differs per robot
    obs = np.array([[o.x, o.y] for o in level.obstacles])
    charger = np.array([level.chargers[0].x, level.chargers[0].y])
    rng = np.random.default_rng(3)
    pts = np.vstack([rng.uniform(0, 20, size=(100, 2)), pos + 0.1])
    A, s2, eps, w = fp.obstacle_amplitude, fp.obstacle_sigma**2, fp.epsilon, fp.well_strength
    for i in range(sim.n):
        task = sim.place_pos[sim.task_targets[i]]
        others = np.delete(pos, i, axis=0)
        expect = (F.gaussian_potential(pts, obs, A, 2 * s2)
                  + F.gaussian_potential(pts, others, fp.robot_amplitude_factor * A, fp.robot_sigma_factor * s2)
                  + F.attractor_potential(pts, task, fp.alpha, w, eps)
                  + F.attractor_potential(pts, charger, fp.beta / bat[i], w, eps))
        # The simulator truncates Gaussians below cutoff_tolerance of their peak.
        np.testing.assert_allclose(sim.potential(i, pts), expect, rtol=0, atol=10 * fp.cutoff_tolerance * A)
        # Robot i's own Gaussian is excluded: at its own centre the robot term is absent.
        # (Evaluated together with an obstacle centre; see test_gaussian_potential_dtype_without_pairs.)
        q = np.vstack([pos[i], obs[0]])
        exp_own = (F.gaussian_potential(q, obs, A, 2 * s2)
                   + F.gaussian_potential(q, others, fp.robot_amplitude_factor * A, fp.robot_sigma_factor * s2)
                   + F.attractor_potential(q, task, fp.alpha, w, eps)
                   + F.attractor_potential(q, charger, fp.beta / bat[i], w, eps))
        np.testing.assert_allclose(sim.potential(i, q), exp_own, rtol=0, atol=10 * fp.cutoff_tolerance * A)


def test_gaussian_potential_dtype_without_pairs(paper_level):
    """Far from every centre the potential is 0.0 as float64, and Simulation.potential works there."""
    u = F.gaussian_potential([[0.0, 0.0]], [[10.0, 10.0]], 10.0, 2.0, tol=1e-6)
    assert u.dtype == np.float64 and u.tolist() == [0.0]
    sim = Simulation(paper_level)
    assert np.isfinite(sim.potential(0, [[0.0, 0.0]])).all()
    # A level without obstacles has no pairs anywhere.
    sim = Simulation(dataclasses.replace(paper_level, obstacles=()))
    assert np.isfinite(sim.potential(0, [[10.0, 10.0]])).all()


def test_team_gradient_equals_each_robots_view(paper_level):
    """The controller's (N,2) gradient at the robots is each robot's own field (self excluded)."""
    level = paper_level.with_overrides({"controller.mode": "sum", "controller.keep_right": 0.0})
    sim = Simulation(level)
    for _ in sim.run(40):
        pass
    pos, k, w = sim._terms()
    team = sim.ctrl.team_gradient(sim.positions, pos, k, w)
    for i in range(sim.n):
        # (with an obstacle centre in the batch; see test_gaussian_potential_dtype_without_pairs)
        q = np.vstack([sim.positions[i], sim.ctrl.obstacles[0]])
        np.testing.assert_allclose(team[i], sim.gradient(i, q)[0], rtol=1e-12, atol=1e-12)


# -- docs/paper-notes.md (3): the summed goal+charger field stalls (pure field, no physics) ---------------

GOAL, CHARGER, START, ALPHA = np.array([15.0, 15.0]), np.array([3.0, 17.0]), np.array([5.0, 3.0]), 0.05

# gamma/alpha -> (distance to goal, distance to charger), docs/paper-notes.md (3)
STALL_TABLE = {0.3: (0.15, 12.0), 0.5: (3.84, 8.32), 0.9: (5.75, 6.42), 1.1: (6.39, 5.78),
               2.0: (8.21, 3.96), 4.0: (12.46, 0.29)}


def descend(ratio, steps=2000, eps=1e-3, max_step=0.5):
    """Gradient descent on alpha*d_g^2 - 1/(d_g^2+eps^2) + gamma*d_c^2 - 1/(d_c^2+eps^2), steps
    -grad clipped to max_step exactly as Controller.command does. Returns the (steps+1, 2) path."""
    p = START[None].copy()
    path = [p[0].copy()]
    for _ in range(steps):
        g = F.attractor_gradient(p, GOAL, ALPHA, 1.0, eps) + F.attractor_gradient(p, CHARGER, ratio * ALPHA, 1.0, eps)
        n = np.linalg.norm(g[0])
        p = p - g * min(1.0, max_step / max(n, 1e-300))
        path.append(p[0].copy())
    return np.array(path)


@pytest.mark.parametrize("ratio", sorted(STALL_TABLE))
def test_summed_field_stalls_between_goal_and_charger(ratio):
    path = descend(ratio)
    end = path[-1]
    dg, dc = np.linalg.norm(end - GOAL), np.linalg.norm(end - CHARGER)
    tg, tc = STALL_TABLE[ratio]
    # The table is rounded to 0.01 and was measured with eps = 0; eps = 1e-3 moves these
    # distances by < 1e-3 (checked), so 0.006 covers rounding plus softening.
    if ratio == 0.3:
        # Reached the goal: it ends within one max_step of the goal (the -1/d^2 well makes the
        # clipped descent hop around the centre) and far from the charger.
        assert dg < 0.5 and dg == pytest.approx(tg, abs=0.006)
        assert dc == pytest.approx(tc, abs=0.02)
    elif ratio == 4.0:
        assert dc < 0.5 and dc == pytest.approx(tc, abs=0.006)
        assert dg == pytest.approx(tg, abs=0.006)
    else:
        assert dg == pytest.approx(tg, abs=0.006)
        assert dc == pytest.approx(tc, abs=0.006)
        # A genuine stall: far from both targets, motionless for the last 500 steps, at a point
        # where the summed gradient vanishes (a local minimum, not a slow crawl).
        assert dg > 3 and dc > 3
        assert np.linalg.norm(path[-500:] - end, axis=1).max() < 1e-6
        g = F.attractor_gradient([end], GOAL, ALPHA, 1.0, 1e-3) + F.attractor_gradient([end], CHARGER, ratio * ALPHA, 1.0, 1e-3)
        assert np.linalg.norm(g) < 1e-8
        # ... near the bottom of the two summed bowls, (alpha g + gamma c)/(alpha + gamma);
        # the wells shift it by less than 0.3 units.
        centroid = (GOAL + ratio * CHARGER) / (1 + ratio)
        assert np.linalg.norm(end - centroid) < 0.3
