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


def same_answers(a, b):
    """Bit for bit: indices, offsets and clearances (dtypes included)."""
    return all(x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes() for x, y in zip(a, b))


@pytest.mark.parametrize("n_points, n_circles, k", [(100, 40, 4), (60, 300, 6), (1000, 200, 4), (30, 24, 1),
                                                    (50, 120, 9)])
def test_candidate_grid_gives_the_full_rankings_answers_bit_for_bit(n_points, n_circles, k):
    """With ``bounds`` the circles' candidates come from a grid of cells (dense or KD-tree full
    path alike otherwise); the answers are the same, to the last bit, wherever the points are."""
    rng = np.random.default_rng(n_points + n_circles + k)
    side = 4.0 * np.sqrt(n_circles)
    cents, radii = rng.uniform(0, side, (n_circles, 2)), rng.uniform(0.3, 1.5, n_circles)
    gridded = Obstacles(cents, radii, bounds=(-1.0, -1.0, side + 1.0, side + 1.0))
    assert gridded.candidate_grid(k) is not None and gridded.candidate_grid(k).width < n_circles / 2
    plain = Obstacles(cents, radii)
    for _ in range(5):
        pts = rng.uniform(-0.5, side + 0.5, (n_points, 2))
        assert same_answers(nearest_obstacles(pts, k, gridded), nearest_obstacles(pts, k, plain))


def test_candidate_grid_leaves_ties_and_points_off_the_grid_to_the_full_ranking():
    """A point equidistant from two circles' surfaces, a point outside the bounds and a NaN are
    answered exactly as without the grid (the full ranking orders ties its own way)."""
    ring = np.column_stack([np.cos(np.arange(16) * np.pi / 8), np.sin(np.arange(16) * np.pi / 8)]) * 5.0 + 10.0
    field = np.stack(np.meshgrid(np.linspace(25, 55, 6), np.linspace(25, 55, 6)), axis=-1).reshape(-1, 2)
    cents = np.vstack([ring, field])
    radii = np.full(len(cents), 0.5)
    gridded = Obstacles(cents, radii, bounds=(0.0, 0.0, 60.0, 60.0))
    plain = Obstacles(cents, radii)
    assert gridded.candidate_grid(3) is not None
    centre = np.array([[10.0, 10.0], [3.0, 4.0]])  # ring's centre: all 16 tied
    outside = np.array([[65.0, 3.0], [3.0, 4.0]])
    for pts in (centre, outside, np.array([[np.nan, 1.0], [3.0, 4.0]])):
        with np.errstate(invalid="ignore"):
            got, want = nearest_obstacles(pts, 3, gridded), nearest_obstacles(pts, 3, plain)
        assert same_answers(got, want)
    from pfarena.sense import _nearest_circles_by_grid

    assert _nearest_circles_by_grid(centre, 3, gridded.candidate_grid(3)) is None  # the tie was seen
    assert _nearest_circles_by_grid(outside, 3, gridded.candidate_grid(3)) is None
    assert _nearest_circles_by_grid(np.array([[3.0, 4.0]]), 3, gridded.candidate_grid(3)) is not None


def test_no_grid_where_it_cannot_pay():
    rng = np.random.default_rng(3)
    cents, radii = rng.uniform(0, 20, (40, 2)), np.ones(40)
    assert Obstacles(cents, radii).candidate_grid(4) is None  # no bounds
    assert Obstacles(cents[:6], radii[:6], bounds=(0, 0, 20, 20)).candidate_grid(4) is None  # few circles
    w = wall("w", [[1, 1], [4, 5]], 0.3)
    assert Obstacles(cents, radii, [w], bounds=(0, 0, 20, 20)).candidate_grid(4) is None  # shaped obstacles


@pytest.mark.parametrize("n, k", [(5, 4), (3, 4), (100, 4), (300, 6), (1, 2)])
def test_index_only_queries_are_the_full_queries_index(n, k):
    from pfarena.sense import nearest, nearest_ids, nearest_obstacle_ids

    rng = np.random.default_rng(n + k)
    pts = rng.uniform(0, 30, (n, 2))
    assert nearest_ids(pts, k, exclude_self=True).tobytes() == nearest(pts, k, exclude_self=True)[0].tobytes()
    cents, radii = rng.uniform(0, 30, (40, 2)), rng.uniform(0.3, 1.2, 40)
    for obs in (Obstacles(cents, radii, bounds=(0, 0, 30, 30)), Obstacles(cents[:3], radii[:3], bounds=(0, 0, 30, 30)),
                Obstacles(cents, radii, [wall("w", [[1, 1], [9, 5]], 0.3)])):
        got, want = nearest_obstacle_ids(pts, k, obs), nearest_obstacles(pts, k, obs)[0]
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
