"""pfarena.sense: k nearest robots and obstacles; obstacles of every shape by their true clearance."""

from __future__ import annotations

import numpy as np
import pytest

from pfarena import shapes
from pfarena.level import Obstacle
from pfarena.sense import OBSTACLE_DENSE_LIMIT, Obstacles, nearest_obstacles


def poly(oid, pts):
    return Obstacle(oid, 0.0, 0.0, 0.0, "polygon", tuple(map(tuple, pts)), 0.0)


def wall(oid, pts, thickness):
    return Obstacle(oid, 0.0, 0.0, 0.0, "segment", tuple(map(tuple, pts)), thickness)


def test_hand_computed_polygon_wall_and_circle():
    """Robot at the origin. A long wall y = 2.5 (thickness 1) from x = -10 to 10: its surface is 2.0
    away, although its bounding circle (centre (0, 2.5), radius 10) would put it 7.5 *inside*. A
    square x in [3, 5], y in [-1, 1]: 3.0 away, at (3, 0). A circle at (-6, 0), radius 2: 4.0."""
    sq = poly("sq", [[3, -1], [5, -1], [5, 1], [3, 1]])
    w = wall("w", [[-10, 2.5], [10, 2.5]], 1.0)
    obs = Obstacles([[-6.0, 0.0]], [2.0], [sq, w])
    idx, off, clear = nearest_obstacles(np.zeros((1, 2)), 3, obs)
    assert idx.tolist() == [[2, 1, 0]]  # wall, square, circle
    assert clear[0].tolist() == [2.0, 3.0, 4.0]
    assert off[0].tolist() == [[0.0, 2.5], [3.0, 0.0], [-6.0, 0.0]]
    assert obs.disc_radii.tolist() == [2.0, 0.0, 0.5]
    assert np.allclose(np.hypot(*off[0].T) - obs.disc_radii[idx[0]], clear[0])
    # inside the square: negative clearance, the offset to its nearest edge (x = 5)
    idx, off, clear = nearest_obstacles(np.array([[4.6, 0.2]]), 1, obs)
    assert idx[0, 0] == 1 and clear[0, 0] == pytest.approx(-0.4) and off[0, 0] == pytest.approx([0.4, 0.0])
    # more asked for than there are: -1, inf, zero offset
    idx, off, clear = nearest_obstacles(np.zeros((1, 2)), 5, obs)
    assert idx[0, 3:].tolist() == [-1, -1] and np.isinf(clear[0, 3:]).all() and not off[0, 3:].any()


def test_matches_shapes_clearance_for_a_concave_polygon_walls_and_circles():
    rng = np.random.default_rng(1)
    L = poly("L", [[8, 6], [12, 6], [12, 7], [9, 7], [9, 12], [8, 12]])
    zig = wall("z", [[1, 1], [4, 5], [7, 1], [9, 3]], 0.3)
    cents, radii = rng.uniform(0, 20, (12, 2)), rng.uniform(0.2, 2.0, 12)
    obs = Obstacles(cents, radii, [L, zig])
    pts = rng.uniform(0, 20, (200, 2))
    idx, off, clear = nearest_obstacles(pts, 14, obs)
    truth = np.column_stack([np.hypot(*(pts[:, None] - cents[None]).transpose(2, 0, 1)) - radii,
                             shapes.clearance(L, pts)[0], shapes.clearance(zig, pts)[0]])
    assert np.allclose(clear, np.sort(truth, axis=1))
    assert np.allclose(np.take_along_axis(truth, idx, axis=1), clear)
    reach = np.hypot(off[..., 0], off[..., 1]) - obs.disc_radii[idx]
    in_l = (idx == 12) & (clear < 0)  # inside the L: the offset to its nearest edge, |offset| = -clearance
    assert in_l.any() and np.allclose(reach[in_l], -clear[in_l])
    assert np.allclose(reach[~in_l], clear[~in_l])


def test_kd_tree_path_equals_the_dense_path_with_unequal_radii():
    rng = np.random.default_rng(2)
    cents, radii = rng.uniform(0, 50, (300, 2)), rng.uniform(0.1, 3.0, 300)
    pts = rng.uniform(0, 50, (60, 2))
    assert len(pts) * len(cents) > OBSTACLE_DENSE_LIMIT  # the tree path
    idx, off, clear = nearest_obstacles(pts, 6, Obstacles(cents, radii))
    dense = np.hypot(*(pts[:, None] - cents[None]).transpose(2, 0, 1)) - radii
    assert np.allclose(clear, np.sort(dense, axis=1)[:, :6])
    assert (idx == np.argsort(dense, axis=1, kind="stable")[:, :6]).all()


def test_team_state_and_env_observation_see_polygons_and_walls(make_level):
    """A robot beside a wall: the simulation's TeamState and the env's observation report the wall
    (not its bounding circle), as the disc at its centreline's nearest point."""
    from pfarena.envs.core import OWN, Core, EnvOptions

    lv = make_level(obstacles=[{"id": "w", "shape": "segment", "points": [[2, 12], [18, 12]], "thickness": 0.4},
                               {"id": "o", "x": 10.0, "y": 5.0, "radius": 1.0}],
                    robots=[{"id": "r1", "x": 6.0, "y": 11.0, "radius": 0.2, "battery": 100}])
    core = Core(lv, EnvOptions(k_obstacles=2, k_robots=0))
    obs = core.reset(0)
    st = core.state
    idx, off, clear = st.nearest_obstacles(2)
    assert idx.tolist() == [[1, 0]] and clear[0].tolist() == pytest.approx([0.8, np.hypot(4, 6) - 1])
    assert obs[0, OWN:OWN + 4].tolist() == pytest.approx([0.0, 1.0, 0.2, 1.0])
    assert obs[0, OWN + 4:OWN + 8].tolist() == pytest.approx([4.0, -6.0, 1.0, 1.0])
