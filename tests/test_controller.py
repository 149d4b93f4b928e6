"""Controller: the gradient-descent command and the attractor terms of the two modes."""

from __future__ import annotations

import numpy as np
import pytest

from pfarena.controller import Controller
from pfarena.level import PAPER_LITERAL


@pytest.fixture
def ctrl(make_level):
    return Controller(make_level({"controller.max_step": 0.5}))


def test_command_never_longer_than_max_step(ctrl):
    rng = np.random.default_rng(0)
    grads = np.vstack([rng.normal(0, 1, (500, 2)) * 10.0 ** rng.uniform(-6, 6, (500, 1)),
                       [[1e300, -1e300], [0.5, 0.0], [0.0, -0.5 + 1e-12], [3e-320, 0.0]]])
    cmd = ctrl.command(grads)
    norm = np.linalg.norm(cmd, axis=1)
    assert np.isfinite(cmd).all()
    assert norm.max() <= 0.5 * (1 + 1e-15)
    big = np.hypot(grads[:, 0], grads[:, 1]) > 0.5
    assert big.sum() > 100 and (~big).sum() > 100
    # Long gradients are clipped to exactly max_step; short ones are taken unchanged.
    np.testing.assert_allclose(norm[big], 0.5, rtol=1e-12)
    np.testing.assert_array_equal(cmd[~big], -grads[~big])


def test_command_points_down_the_gradient(ctrl):
    rng = np.random.default_rng(1)
    grads = rng.normal(0, 5, (200, 2))
    cmd = ctrl.command(grads)
    cos = np.einsum("ij,ij->i", cmd, -grads) / (np.linalg.norm(cmd, axis=1) * np.linalg.norm(grads, axis=1))
    np.testing.assert_allclose(cos, 1.0, rtol=0, atol=1e-12)


def test_zero_gradient_gives_zero_step(ctrl):
    cmd = ctrl.command(np.zeros((3, 2)))
    assert cmd.tolist() == [[0.0, 0.0]] * 3
    assert not np.isnan(cmd).any()


@pytest.mark.parametrize("max_step", [0.05, 0.5, 5.0, 20.0])
def test_max_step_is_the_level_parameter(make_level, max_step):
    c = Controller(make_level({"controller.max_step": max_step}))
    cmd = c.command(np.array([[1e6, 0.0], [0.0, -1e6]]))
    np.testing.assert_allclose(np.linalg.norm(cmd, axis=1), max_step, rtol=1e-12)
    np.testing.assert_allclose(cmd[0], [-max_step, 0.0])


def test_noise_is_seeded_and_still_clipped(make_level):
    c = Controller(make_level({"controller.noise": 0.3, "controller.max_step": 0.5}))
    g = np.zeros((50, 2))
    a = c.command(g, np.random.default_rng(7))
    b = c.command(g, np.random.default_rng(7))
    d = c.command(g, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, d)
    assert np.abs(a).max() > 0  # noise did something
    assert np.linalg.norm(c.command(np.full((50, 2), 1e3), np.random.default_rng(7)), axis=1).max() <= 0.5 * (1 + 1e-15)
    # Without an rng the command is noise-free.
    assert c.command(g).tolist() == g.tolist()


def test_gamma_is_beta_over_battery(make_level):
    c = Controller(make_level({"field.beta": 1.5}))
    np.testing.assert_allclose(c.gamma(np.array([100.0, 30.0, 1.0])), [0.015, 0.05, 1.5])
    assert np.isfinite(c.gamma(np.array([0.0]))).all()


# -- attractor terms by mode ----------------------------------------------------------------------

TASK = np.array([[17.0, 10.0], [17.0, 10.0], [3.0, 10.0]])
CHARGER = np.array([[10.0, 3.0]] * 3)


def test_switch_mode_one_attractor_task_or_charger(make_level):
    lv = make_level({"controller.mode": "switch", "field.alpha": 0.05, "field.beta": 1.5, "field.well_strength": 1.3})
    c = Controller(lv)
    battery = np.array([80.0, 12.0, 29.0])
    latch = np.array([False, True, True])
    pos, k, w = c.attractors(TASK, CHARGER, battery, latch)
    assert pos.shape == (3, 1, 2) and k.shape == (3, 1) and w.shape == (3, 1)
    np.testing.assert_array_equal(pos[0, 0], TASK[0])
    np.testing.assert_array_equal(pos[1:, 0], CHARGER[1:])
    np.testing.assert_allclose(k[:, 0], [0.05, 1.5 / 12.0, 1.5 / 29.0])
    np.testing.assert_allclose(w, 1.3)


def test_switch_mode_gradient_points_at_the_active_attractor(make_level):
    """The robot's step heads for its task while unlatched and for the charger when latched."""
    lv = make_level({"controller.mode": "switch", "field.obstacle_amplitude": 0.0})
    c = Controller(lv)
    p = np.array([[10.0, 10.0], [10.0, 10.0]])
    task, charger = np.array([[17.0, 10.0]] * 2), np.array([[10.0, 3.0]] * 2)
    pos, k, w = c.attractors(task, charger, np.array([31.0, 29.0]), np.array([False, True]))
    cmd = c.command(c.team_gradient(p, pos, k, w))
    # Two robots at the same spot repel each other only along their (zero) offset: nothing.
    np.testing.assert_allclose(cmd[0] / np.linalg.norm(cmd[0]), [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(cmd[1] / np.linalg.norm(cmd[1]), [0.0, -1.0], atol=1e-12)


def test_sum_mode_always_has_both_terms(make_level):
    lv = make_level({"controller.mode": "sum", "field.alpha": 0.05, "field.beta": 1.5})
    c = Controller(lv)
    battery = np.array([100.0, 31.0, 5.0])
    for latch in (np.zeros(3, bool), np.ones(3, bool)):  # the latch is ignored in sum mode
        pos, k, w = c.attractors(TASK, CHARGER, battery, latch)
        assert pos.shape == (3, 2, 2)
        np.testing.assert_array_equal(pos[:, 0], TASK)
        np.testing.assert_array_equal(pos[:, 1], CHARGER)
        np.testing.assert_allclose(k[:, 0], 0.05)
        np.testing.assert_allclose(k[:, 1], 1.5 / battery)


def test_no_charger_means_task_only(make_level):
    for mode in ("sum", "switch"):
        c = Controller(make_level({"controller.mode": mode}))
        pos, k, w = c.attractors(TASK, None, np.array([5.0, 50.0, 100.0]), np.ones(3, bool))
        assert pos.shape == (3, 1, 2)
        np.testing.assert_array_equal(pos[:, 0], TASK)
        np.testing.assert_allclose(k, c.alpha)


def test_team_gradient_excludes_self_and_includes_other_robots(make_level):
    lv = make_level({**PAPER_LITERAL, "field.obstacle_amplitude": 10.0, "field.obstacle_sigma": 1.0,
                     "field.robot_amplitude_factor": 0.2, "field.robot_sigma_factor": 1.0})
    c = Controller(lv)
    task = np.array([[17.0, 10.0]] * 2)
    pos, k, w = c.attractors(task, None, np.array([100.0, 100.0]), np.zeros(2, bool))
    alone = c.team_gradient(np.array([[5.0, 10.0]]), pos[:1], k[:1], w[:1])
    pair = c.team_gradient(np.array([[5.0, 10.0], [5.5, 10.0]]), pos, k, w)
    # Robot 0 alone sees only its attractor; with a neighbour at +0.5 x it is pushed to -x.
    assert pair[0, 0] > alone[0, 0]
    push = pair[0] - alone[0]
    expect = -(2 * 2.0 / 1.0) * np.array([-0.5, 0.0]) * np.exp(-0.25 / 1.0)  # grad of (A/5) e^{-d^2/sigma^2}
    np.testing.assert_allclose(push, expect, rtol=1e-9)


@pytest.mark.parametrize("form", ["centre", "clearance"])
def test_team_gradient_dense_and_sparse_paths_agree(make_level, form):
    """Small teams take one dense pass, large ones KD-trees: the same field either way."""
    rng = np.random.default_rng(11)
    pts = rng.uniform(1, 19, size=(300, 2))
    keep = [pts[0]]
    for p in pts[1:]:  # robots of radius 0.05 must not overlap at the start
        if np.min(np.linalg.norm(np.array(keep) - p, axis=1)) > 0.11:
            keep.append(p)
    pos = np.array(keep)
    # Crowd them so that many robot pairs are within the robot cutoff.
    pos = 6.0 + (pos - 1.0) * (8.0 / 18.0)
    robots = [{"id": f"r{i}", "x": float(x), "y": float(y), "radius": 0.01, "battery": 100}
              for i, (x, y) in enumerate(pos)]
    obstacles = [{"id": f"o{j}", "x": float(x), "y": float(y), "radius": 0.005}
                 for j, (x, y) in enumerate(rng.uniform(6, 14, size=(6, 2)))]
    lv = make_level({**PAPER_LITERAL, "field.obstacle_form": form, "field.wall_factor": 1.0,
                     "field.target_zone": 2.0, "field.robot_sigma_factor": 1.0},
                    robots=robots, obstacles=obstacles)
    c = Controller(lv)
    n = len(pos)
    assert not c.dense_rob  # this team is large enough for the KD-tree path
    task = np.tile([17.0, 10.0], (n, 1))
    a_pos, k, w = c.attractors(task, None, np.full(n, 100.0), np.zeros(n, bool))
    sparse = c.team_gradient(pos, a_pos, k, w)
    c.dense_rob = c.dense_obs = True
    dense = c.team_gradient(pos, a_pos, k, w)
    np.testing.assert_allclose(sparse, dense, rtol=1e-10, atol=1e-12)
    # ... and both are each robot's own field, as Simulation.gradient / view computes it.
    for i in (0, n // 2, n - 1):
        others = np.delete(pos, i, axis=0)
        _, g = c.view(i, pos[i:i + 1], others, a_pos[i], k[i], w[i])
        np.testing.assert_allclose(sparse[i], g[0], rtol=1e-6, atol=1e-4)
    if form == "clearance":
        return
    # ... and both are each robot's own field (others' Gaussians, obstacles, attractor).
    from pfarena import field as F
    for i in (0, n // 2, n - 1):
        others = np.delete(pos, i, axis=0)
        g = (F.gaussian_gradient(pos[i:i + 1], c.obstacles, c.obs_amp, c.obs_denom)
             + F.gaussian_gradient(pos[i:i + 1], others, c.rob_amp, c.rob_denom)
             + F.attractor_gradient(pos[i:i + 1], task[i], c.alpha, c.well, c.eps))
        np.testing.assert_allclose(sparse[i], g[0], rtol=1e-6, atol=1e-4)
