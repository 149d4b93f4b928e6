"""The path escape's guide (a robot whose straight line to its target is blocked is pulled along the
shortest path), right of way for robots that must charge, and the free-space grid's kept fields."""

from __future__ import annotations

import numpy as np
import pytest

from pfarena.energy import path_lengths
from pfarena.escape import Escape
from pfarena.navgrid import NavGrid
from pfarena.sim import Simulation


def _behind(make_level, escape="path"):
    """One robot, its goal straight behind a big obstacle: on the line of symmetry the field alone
    has a local minimum in front of the obstacle."""
    return make_level({"controller.escape": escape, "controller.noise": 0.0, "battery.drain_per_unit": 0.0,
                       "battery.drain_per_second": 0.0},
                      robots=[{"id": "r1", "x": 5.0, "y": 10.0, "radius": 0.2, "battery": 100}],
                      obstacles=[{"id": "big", "x": 10.0, "y": 10.0, "radius": 1.8}],
                      goals=[{"id": "goal", "x": 15.0, "y": 10.0}], homes=[{"id": "home", "x": 2.0, "y": 10.0}],
                      chargers=[])


def _first_goal(sim, steps):
    for _ in range(steps):
        snap = sim.step()
        if any(ev.kind == "goal" for ev in snap.events):
            return snap.step
    return None


def test_guide_takes_a_robot_round_an_obstacle_before_it_stalls(make_level, monkeypatch):
    sim = Simulation(_behind(make_level))
    arrived = _first_goal(sim, 600)
    assert arrived is not None
    assert sim.escape.started == 0  # it never stalled: the guide led it round
    assert sim.metrics()["totals"]["contacts"] == 0
    # without the guide the same robot runs into the pocket in front of the obstacle and stalls
    monkeypatch.setattr(Escape, "guide", lambda self, *a, **k: None)
    bare = Simulation(_behind(make_level))
    late = _first_goal(bare, 600)
    assert bare.escape.started >= 1
    assert late is None or late > arrived


def test_guide_keeps_the_pull_and_leaves_clear_lines_alone(make_level):
    lv = _behind(make_level)
    esc = Escape(lv, np.random.default_rng(0))
    pos = np.array([[5.0, 10.0], [5.0, 16.0]])
    tgt = np.array([[15.0, 10.0], [15.0, 16.0]])  # the second robot's line passes well clear
    out = esc.guide(pos, tgt)
    assert out is not None
    np.testing.assert_array_equal(out[1], tgt[1])
    assert np.hypot(*(out[0] - pos[0])) == pytest.approx(10.0)  # as far away as the target
    assert abs(out[0, 1] - 10.0) > 1.0  # but off to one side of the obstacle
    assert esc.guide(pos[1:], tgt[1:]) is None
    assert Escape(lv.with_overrides({"controller.escape": "vortex"}), np.random.default_rng(0)).guide(pos, tgt) is None


def test_line_blocked_on_the_grid(make_level):
    g = NavGrid(_behind(make_level))
    a = np.array([[5.0, 10.0], [5.0, 13.0], [5.0, 10.0], [8.0, 10.0]])
    b = np.array([[15.0, 10.0], [15.0, 13.0], [5.0, 10.0], [8.3, 10.0]])
    np.testing.assert_array_equal(g.line_blocked(a, b), [True, False, False, False])


def test_line_blocked_matches_sampling_each_segment_alone():
    """The segments laid end to end give what sampling each one on its own every half cell gives."""
    from pfarena.generate import random_level

    level = random_level(50, 40, 1)
    g = NavGrid(level)
    rng = np.random.default_rng(4)
    a = rng.uniform(-1.0, level.width + 1.0, (400, 2))
    b = rng.uniform(0.0, level.width, (400, 2))
    b[:60] = a[:60] + rng.normal(0.0, 0.7, (60, 2))  # short ones, some shorter than the skipped ends
    want = []
    for p, q in zip(a, b):
        length = float(np.hypot(*(q - p)))
        span, ds, k, hit = length - 1.0, 0.5 * g.h, 0, False
        while span > 0 and k * ds <= span:
            x, y = p + (0.5 + k * ds) / length * (q - p)
            hit |= bool(g.blocked[min(max(int(y / g.h), 0), g.ny - 1), min(max(int(x / g.h), 0), g.nx - 1)])
            k += 1
        want.append(hit)
    got = g.line_blocked(a, b)
    assert got.tolist() == want and 0 < got.sum() < len(got)


def test_fields_are_computed_once_and_path_lengths_agree(make_level, monkeypatch):
    """The first field asked for computes every place's (the goal and the home here) once."""
    g = NavGrid(_behind(make_level))
    runs = []
    real = g._dijkstra
    g._f64.source = lambda key: runs.append(key) or real(key)
    t = (15.0, 10.0)
    d = g.distance_to(t)
    assert g.distance_to(t) is d and not d.flags.writeable
    assert sorted(runs) == [(2.0, 10.0), (15.0, 10.0)]
    g.downhill(np.array([[3.0, 4.0]]), np.array([t]))
    g.path_lengths(np.array([[3.0, 4.0]]), np.array([(2.0, 10.0)]))
    assert len(runs) == 2  # kept: not computed again
    rng = np.random.default_rng(1)
    pts = rng.uniform(0.5, 19.5, (50, 2))
    np.testing.assert_array_equal(g.path_lengths(pts, np.tile(t, (50, 1))), path_lengths(g, d, pts))
    targets = np.array([t, (2.0, 10.0)])
    each = g.path_lengths_to_each(pts, targets)
    assert each.shape == (50, 2)
    np.testing.assert_array_equal(each[:, 1], path_lengths(g, g.distance_to((2.0, 10.0)), pts))


def test_past_the_field_budget_the_same_answers_are_computed_again(make_level, monkeypatch):
    """Kept fields are bounded by FIELD_CACHE_BYTES; beyond it each call computes its fields again,
    and headings and path lengths do not change."""
    import pfarena.navgrid as navgrid

    level = _behind(make_level)
    rng = np.random.default_rng(2)
    pts = rng.uniform(0.5, 19.5, (40, 2))
    targets = rng.choice(np.array([(15.0, 10.0), (2.0, 10.0), (10.0, 17.0), (3.0, 3.0)]), 40)
    kept = NavGrid(level)
    want = kept.downhill(pts, targets), kept.path_lengths(pts, targets), kept.path_lengths_to_each(pts, targets)
    monkeypatch.setattr(navgrid, "FIELD_CACHE_BYTES", kept.ny * kept.nx * 8)  # room for one float64 field
    tight = NavGrid(level)
    for _ in range(2):
        got = tight.downhill(pts, targets), tight.path_lengths(pts, targets), tight.path_lengths_to_each(pts, targets)
        for a, b in zip(want, got):
            np.testing.assert_array_equal(a, b)
    assert tight._kept_bytes <= navgrid.FIELD_CACHE_BYTES < kept._kept_bytes


def test_a_robot_that_must_charge_never_backs_off(make_level):
    """Every second escape backs off at random, except for robots given right of way."""
    lv = _behind(make_level)
    esc = Escape(lv, np.random.default_rng(2))
    pos = np.array([[5.0, 10.0]])
    tgt = np.array([[15.0, 10.0]])
    stalled = np.array([True])
    esc.start(stalled, pos)
    esc.tick()
    esc.left[:] = 0
    esc.start(stalled, pos)  # the second escape: the back-off one
    step = np.zeros((1, 2))
    heading = esc.grid.downhill(pos, tgt)
    back = esc.steer(step, np.zeros((1, 2)), pos, tgt)
    np.testing.assert_allclose(back, lv.controller.max_step * esc.heading)
    ahead = esc.steer(step, np.zeros((1, 2)), pos, tgt, priority=np.array([True]))
    np.testing.assert_allclose(ahead, lv.controller.max_step * heading)



def test_rows_for_a_few_changed_targets_are_each_targets_own_field(make_level):
    """The field stack looks up only the targets that changed since its last call with as many
    targets; whatever the sequence of calls, each row it gives is its own target's field."""
    g = NavGrid(_behind(make_level))
    places = np.array([(15.0, 10.0), (2.0, 10.0), (10.0, 17.0), (3.0, 3.0), (-0.0, 5.0), (0.0, 5.0)])
    fresh = {tuple(p): g._dijkstra((float(p[0]), float(p[1]))) for p in places}
    rng = np.random.default_rng(4)
    t = places[rng.integers(0, len(places), 40)]
    for call in range(60):
        n = (40, 40, 40, 3)[call % 4]  # calls for a whole team and for a few robots take turns
        t = t.copy()
        change = rng.random(len(t)) < (0.02, 0.1, 0.6)[call % 3]  # a few, some, most
        t[change] = places[rng.integers(0, len(places), int(change.sum()))]
        asked = t[:n]
        stack, rows = g._f64.rows_for(asked)
        assert not rows.flags.writeable and len(rows) == n
        for k in range(n):
            np.testing.assert_array_equal(stack[rows[k]], fresh[tuple(asked[k])])


def test_a_nan_target_is_refused_not_kept_again_and_again(make_level):
    g = NavGrid(_behind(make_level))
    t = np.array([(15.0, 10.0), (np.nan, 3.0)])
    for _ in range(3):
        with pytest.raises(ValueError, match="targets: must be finite"):
            g.path_lengths(np.array([[3.0, 4.0], [5.0, 5.0]]), t)
    assert g._f64.n <= 2  # the level's places only (a NaN is never found again: it was kept each call)
