"""pfarena.generate.random_level: valid, deterministic, no overlapping spawns, reachable targets."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from pfarena.generate import (
    GenerateError,
    default_size,
    occupancy,
    place_spacing,
    random_level,
    reachable_ids,
)
from pfarena.level import dumps_level, parse_level


def _bfs_component(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Independent 4-connected flood fill (plain BFS) from one cell."""
    seen = np.zeros_like(free)
    q = deque([start])
    seen[start] = True
    ny, nx = free.shape
    while q:
        j, i = q.popleft()
        for dj, di in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = j + dj, i + di
            if 0 <= a < ny and 0 <= b < nx and free[a, b] and not seen[a, b]:
                seen[a, b] = True
                q.append((a, b))
    return seen


@pytest.mark.parametrize("n,m,seed", [(5, 5, 0), (40, 30, 1), (12, 60, 2)])
def test_all_targets_and_spawns_share_one_free_component(n, m, seed):
    level = random_level(n, m, seed)
    r = max(rb.radius for rb in level.robots)
    obs = np.array([[o.x, o.y, o.radius] for o in level.obstacles]).reshape(-1, 3)
    blocked, h = occupancy(level.width, level.height, obs, r)
    things = [*level.robots, *level.homes, *level.goals, *level.chargers]
    cells = [(int(t.y / h), int(t.x / h)) for t in things]
    free = ~blocked
    assert all(free[c] for c in cells)
    comp = _bfs_component(free, cells[0])
    assert all(comp[c] for c in cells), "some target is not reachable from the first robot"
    # every free cell is clear of the inflated obstacles at its centre, so the robot disc fits there
    for (j, i) in cells:
        cx, cy = (i + 0.5) * h, (j + 0.5) * h
        for o in level.obstacles:
            assert math.hypot(cx - o.x, cy - o.y) >= o.radius + r
    assert all(reachable_ids(level).values())


def test_walled_off_pocket_is_not_used(monkeypatch):
    # A closed ring of obstacles encloses the centre: the pocket inside is free space, but it is
    # not the largest component, so no spawn or target may be put there.
    import pfarena.generate as G

    ring = np.array([[10 + 4 * math.cos(a), 10 + 4 * math.sin(a), 1.0]
                     for a in np.linspace(0, 2 * np.pi, 16, endpoint=False)])
    monkeypatch.setattr(G, "_place_obstacles", lambda rng, n, w, h, r: ring)
    blocked, h = occupancy(20, 20, ring, 0.2)
    centre = (int(10 / h), int(10 / h))
    assert not blocked[centre]
    pocket = _bfs_component(~blocked, centre)
    assert pocket.sum() > 100  # a real pocket, big enough for robots
    level = G.random_level(120, 16, 5, size=20)
    for t in [*level.robots, *level.homes, *level.goals, *level.chargers]:
        assert math.hypot(t.x - 10, t.y - 10) > 3, f"{t.id} was placed inside the walled-off pocket"
    assert all(reachable_ids(level).values())


def test_no_two_spawns_overlap_and_all_inside():
    level = random_level(400, 40, 11)
    pos = np.array([[r.x, r.y] for r in level.robots])
    rad = np.array([r.radius for r in level.robots])
    from scipy.spatial import cKDTree

    pairs = cKDTree(pos).query_pairs(2 * rad.max() - 1e-12)
    assert not pairs
    assert (pos - rad[:, None] >= 0).all()
    assert (pos[:, 0] + rad <= level.width).all() and (pos[:, 1] + rad <= level.height).all()


def test_deterministic_per_seed_and_seed_matters():
    a = dumps_level(random_level(60, 15, 42))
    assert a == dumps_level(random_level(60, 15, 42))
    assert a != dumps_level(random_level(60, 15, 43))


def test_round_trips_through_the_loader():
    level = random_level(25, 10, 3, size=(30, 18))
    assert (level.width, level.height) == (30, 18)
    assert parse_level(level.to_dict()) == level


def test_thousand_robots_is_valid():
    level = random_level(1000, 100, 0)
    assert len(level.robots) == 1000 and len(level.obstacles) == 100
    assert level.width == default_size(1000, 100)
    assert {r.goal for r in level.robots} <= {g.id for g in level.goals}
    assert all(reachable_ids(level).values())


def test_too_crowded_is_a_clear_error():
    with pytest.raises(GenerateError, match="larger --size"):
        random_level(500, 0, 0, size=5)
    with pytest.raises(GenerateError, match="obstacles"):
        random_level(1, 400, 0, size=10)


def test_bad_counts():
    with pytest.raises(GenerateError):
        random_level(0, 3, 0)
    with pytest.raises(GenerateError):
        random_level(3, -1, 0)


@pytest.mark.parametrize("n, m, seed", [(20, 10, 0), (50, 40, 3), (200, 40, 11), (120, 0, 5)])
def test_places_are_kept_apart(n, m, seed):
    """No home, goal or charger lies within place_spacing of another (a goal next to a home makes
    one-step trips and a standing crowd)."""
    lv = random_level(n, m, seed)
    places = [*lv.homes, *lv.goals, *lv.chargers]
    p = np.array([[q.x, q.y] for q in places])
    d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
    np.fill_diagonal(d, np.inf)
    assert d.min() >= place_spacing(lv.width, lv.height, len(places))


@pytest.mark.parametrize("n, m, seed", [(20, 40, 1), (50, 10, 9), (50, 40, 0), (200, 40, 5)])
def test_places_have_room_around_them(n, m, seed):
    """Every home, goal and charger keeps PLACE_CLEARANCE from obstacle surfaces and walls (these
    levels once put a goal shared by ~17 robots in the slot between an obstacle and a wall)."""
    from pfarena.generate import PLACE_CLEARANCE

    lv = random_level(n, m, seed)
    p = np.array([[q.x, q.y] for q in [*lv.homes, *lv.goals, *lv.chargers]])
    obs = np.array([[o.x, o.y, o.radius] for o in lv.obstacles])
    surface = np.hypot(p[:, None, 0] - obs[None, :, 0], p[:, None, 1] - obs[None, :, 1]) - obs[None, :, 2]
    wall = np.minimum(np.minimum(p[:, 0], lv.width - p[:, 0]), np.minimum(p[:, 1], lv.height - p[:, 1]))
    assert surface.min() >= PLACE_CLEARANCE
    assert wall.min() >= PLACE_CLEARANCE


def test_place_clearance_shrinks_when_there_is_no_room():
    """A crowded world still gets its places: the clearance gives way before the level fails."""
    from pfarena.generate import PLACE_CLEARANCE, place_candidates

    pts = np.array([[1.0, 1.0], [2.0, 1.0], [5.0, 5.0]])
    ok = place_candidates(pts, 10.0, 10.0, np.empty((0, 3)), 0.2, need=1)
    assert ok.tolist() == [False, False, True]
    ok = place_candidates(pts, 10.0, 10.0, np.empty((0, 3)), 0.2, need=3)
    assert ok.all()
    # 5 x 5: no point is 1.5 from every wall but the centre's few; 15 places still fit
    lv = random_level(10, 0, 0, size=5, n_homes=5, n_goals=5, n_chargers=5)
    p = np.array([[q.x, q.y] for q in [*lv.homes, *lv.goals, *lv.chargers]])
    assert len(p) == 15 and np.minimum(p, 5 - p).min() < PLACE_CLEARANCE


def test_random_levels_use_straight_robot_repulsion():
    assert random_level(20, 10, 0).controller.keep_right == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("n, m, seed", [(20, 40, 0), (50, 10, 9)])
def test_suite_levels_that_trapped_robots_now_pass(n, m, seed):
    """Two suite levels that once trapped robots pass ``pfarena check`` with no stuck robot and a
    trip for every robot. When the test was written, 20 x 40 seed 0 had a crowd swirling for
    1,000+ steps in the pocket before a gap (6 robots stuck with keep-right on) and 50 x 10 seed 9
    a goal in the slot between an obstacle and the wall (17 arrivals in 3,000 steps, 4 robots with
    no trip); the generator has since spread places further apart, so these are now other levels."""
    from pfarena.suite import SuiteTask, run_one

    row = run_one(SuiteTask(n, m, seed))
    assert row["status"] == "ok", row["error"]
    assert row["stuck"] == 0 and row["no_trip"] == 0 and row["check"], row


def test_wide_component_leaves_out_a_room_behind_narrow_gaps():
    """A corner room closed off by obstacles with 0.7-unit gaps (a robot of diameter 0.4 fits, but
    not with GAP_MARGIN to spare) is free space reachable on the plain map, and not on the wide one."""
    from pfarena.generate import GAP_MARGIN, largest_component, wide_component

    # a quarter ring of obstacles around the top-right corner of a 20 x 20 world, 0.7 apart
    r, R, gap = 1.0, 6.0, 0.7
    step = 2 * math.asin((2 * r + gap) / (2 * R))
    angles = np.arange(math.pi - 0.1, 1.5 * math.pi + 0.1 + step, step)
    ring = np.array([[20 + R * math.cos(a), 20 + R * math.sin(a), r] for a in angles])
    ring = ring[(ring[:, 0] > -1) & (ring[:, 1] > -1)]
    blocked, h = occupancy(20, 20, ring, 0.2)
    plain = largest_component(blocked)
    wide = wide_component(20, 20, ring, 0.2, h)
    room = (int(18 / h), int(18 / h))  # inside the ring, near the corner
    hall = (int(5 / h), int(5 / h))
    assert plain[room] and plain[hall]  # the gaps let a lone robot through
    assert wide[hall] and not wide[room]
    # one gap widened to a diameter plus the margin (and a cell either side) lets the room in
    ring2 = ring.copy()
    mid = len(ring2) // 2
    ring2[mid:mid + 2, 2] -= 0.5 * GAP_MARGIN + 2 * h
    assert wide_component(20, 20, ring2, 0.2, h)[room]


@pytest.mark.parametrize("n, m, seed", [(20, 40, 11), (50, 40, 11), (200, 40, 13)])
def test_places_are_reached_through_wide_gaps(n, m, seed):
    """Every place lies on the wide map's largest component (20 x 40 seed 11 once put its only
    charger in a corner room behind 0.67-0.9 gaps)."""
    from pfarena.generate import wide_component

    lv = random_level(n, m, seed)
    obs = np.array([[o.x, o.y, o.radius] for o in lv.obstacles])
    r = max(rb.radius for rb in lv.robots)
    _, h = occupancy(lv.width, lv.height, obs, r)
    wide = wide_component(lv.width, lv.height, obs, r, h)
    for q in [*lv.homes, *lv.goals, *lv.chargers]:
        assert wide[int(q.y / h), int(q.x / h)], f"{q.id} at ({q.x}, {q.y}) is behind narrow gaps"


@pytest.mark.slow
def test_charger_behind_narrow_gaps_no_longer_strands_robots():
    """20 x 40 seed 11: with its charger in the corner room behind narrow gaps, 4 robots ran flat
    and 4 were stuck; with the charger in the open, none."""
    from pfarena.suite import SuiteTask, run_one

    row = run_one(SuiteTask(20, 40, 11))
    assert row["status"] == "ok", row["error"]
    assert row["depleted"] == 0 and row["stuck"] == 0, row
