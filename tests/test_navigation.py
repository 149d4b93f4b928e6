"""Navigation on levels nobody tuned: the clearance field and its gradient, the safety brake, the
head-on rule, escapes from traps, arrival without hopping, and the reduced navigation suite."""

from __future__ import annotations

import numpy as np
import pytest
from test_field import fd_grad  # central differences, shared with the field tests

from pfarena import field as F
from pfarena.controller import Controller
from pfarena.level import PAPER_LITERAL
from pfarena.sim import Simulation

# -- the clearance field ----------------------------------------------------------------------------


def test_clearance_repulsion_gradient_matches_finite_differences():
    rng = np.random.default_rng(4)
    centres = np.array([[5.0, 5.0], [9.0, 6.5]])
    radii = np.array([1.4, 0.6])
    pts = rng.uniform(2.0, 12.0, size=(200, 2))
    # keep points off the kink at the surface (the profile is C1; the FD step must not straddle it)
    clear, _ = F.circle_clearance(pts, centres, radii, 0.2)
    pts = pts[np.all(np.abs(clear) > 1e-3, axis=1)]
    u = lambda p: F.circle_repulsion(p, centres, radii, 10.0, 1.0, 0.2)[0]  # noqa: E731
    _, g = F.circle_repulsion(pts, centres, radii, 10.0, 1.0, 0.2)
    np.testing.assert_allclose(g, fd_grad(u, pts), rtol=1e-5, atol=1e-6)


def test_wall_repulsion_and_target_fade_gradients_match_finite_differences():
    rng = np.random.default_rng(5)
    pts = rng.uniform(0.1, 9.9, size=(200, 2))
    u = lambda p: F.wall_repulsion(p, 10.0, 8.0, 7.0, 0.8, 0.2)[0]  # noqa: E731
    np.testing.assert_allclose(F.wall_repulsion(pts, 10.0, 8.0, 7.0, 0.8, 0.2)[1], fd_grad(u, pts),
                               rtol=1e-5, atol=1e-6)
    t = np.array([4.0, 4.0])
    fade = lambda p: F.target_fade(p, t, 2.0)[0]  # noqa: E731
    np.testing.assert_allclose(F.target_fade(pts, t, 2.0)[1], fd_grad(fade, pts), rtol=1e-5, atol=1e-6)


def test_every_size_repels_alike_at_its_surface():
    """Clearance form: the push at the surface is the same for radius 0.6 and 2; eq. 1's is not."""
    push = []
    for r in (0.6, 2.0):
        p = np.array([[10.0 + r + 0.2, 10.0]])  # a robot of radius 0.2 touching the obstacle
        push.append(F.circle_repulsion(p, [[10.0, 10.0]], [r], 10.0, 1.0, 0.2)[1][0, 0])
    assert push[0] == pytest.approx(push[1], rel=1e-12)
    centre = [-F.gaussian_gradient([[10.0 + r + 0.2, 10.0]], [[10.0, 10.0]], 10.0, 2.0)[0, 0] for r in (0.6, 2.0)]
    assert centre[1] < 0.5 * centre[0]


def test_sim_gradient_is_the_controllers_team_gradient(paper_level):
    """Simulation.gradient (robot i's field anywhere) agrees with the (N, 2) team gradient at the
    robots, with the clearance form, walls and the fade on (keep_right off: it turns a force)."""
    lv = paper_level.with_overrides({"controller.keep_right": 0.0})
    sim = Simulation(lv)
    for _ in sim.run(150):
        pass
    pos, k, w = sim._terms()
    team = sim.ctrl.team_gradient(sim.positions, pos, k, w)
    for i in range(sim.n):
        np.testing.assert_allclose(sim.gradient(i, sim.positions[i:i + 1])[0], team[i], rtol=1e-9, atol=1e-9)
        pts = sim.positions[i:i + 1] + np.array([[0.3, -0.2]])
        np.testing.assert_allclose(sim.gradient(i, pts), fd_grad(lambda p: sim.potential(i, p), pts),
                                   rtol=1e-5, atol=1e-5)


# -- the brake, the head-on rule, arrival ------------------------------------------------------------


def _head_on(make_level, overrides):
    robots = [{"id": "a", "x": 2.0, "y": 10.0, "radius": 0.3, "battery": 100, "goal": "east", "home": "west"},
              {"id": "b", "x": 18.0, "y": 10.0, "radius": 0.3, "battery": 100, "goal": "west2", "home": "east2"}]
    lv = make_level(overrides, robots=robots, obstacles=[], chargers=[],
                    homes=[{"id": "west", "x": 2.0, "y": 10.0}, {"id": "east2", "x": 18.0, "y": 10.0}],
                    goals=[{"id": "east", "x": 18.0, "y": 10.0}, {"id": "west2", "x": 2.0, "y": 10.0}])
    sim = Simulation(lv)
    for _ in sim.run(400):
        pass
    return sim.metrics()


def test_brake_and_keep_right_pass_a_head_on_pair_without_contact(make_level):
    """Two robots on one line, swapping ends, with no robot repulsion at all. The literal controller
    crashes them; with the brake they never touch, and keep-right lets them pass (trips made)."""
    literal = _head_on(make_level, {**PAPER_LITERAL, "field.robot_amplitude_factor": 0.0})
    assert literal["contacts"]["robot_robot"] >= 1
    m = _head_on(make_level, {"field.robot_amplitude_factor": 0.0})
    assert m["totals"]["contacts"] == 0
    assert m["totals"]["trips"] >= 2


def test_brake_limits_every_approach_component(make_level):
    lv = make_level({}, robots=[{"id": "r1", "x": 5.0, "y": 10.0, "radius": 0.2, "battery": 100},
                                {"id": "r2", "x": 5.9, "y": 10.0, "radius": 0.2, "battery": 100}],
                    obstacles=[{"id": "o", "x": 5.0, "y": 11.5, "radius": 1.0}])
    c = Controller(lv, accel=50.0)
    pos = np.array([[5.0, 10.0], [5.9, 10.0]])
    a_pos, k, w = c.attractors(np.array([[19.0, 19.0]] * 2), None, np.full(2, 100.0), np.zeros(2, bool))
    c.gradients(pos, a_pos, k, w)
    v = c.safe_velocity(np.array([[5.0, 5.0], [-5.0, 0.0]]))
    # robot 0 toward the obstacle above (clearance 0.3) and toward robot 1 on its right (clearance 0.5)
    margin = c.margin
    assert v[0, 1] <= 0.5 * (0.3 - margin) / lv.run.dt + 1e-9
    assert v[0, 0] <= 0.5 * 0.5 * (0.5 - margin) / lv.run.dt + 1e-9
    assert -v[1, 0] <= 0.5 * 0.5 * (0.5 - margin) / lv.run.dt + 1e-9
    # with safety none nothing changes
    c.brake = False
    np.testing.assert_array_equal(c.safe_velocity(np.array([[5.0, 5.0], [-5.0, 0.0]])), [[5.0, 5.0], [-5.0, 0.0]])


def test_arrival_settles_instead_of_hopping(make_level):
    """Near the target the step shrinks: the robot's steps never reverse by more than 90 degrees on
    the way in (with arrival_gain 1 and a strong well it hops around its target)."""
    def reversals(gain):
        lv = make_level({"controller.arrival_gain": gain, "controller.arrival_radius": 0.05,
                         "field.well_strength": 3.0, "field.obstacle_amplitude": 0.0, "field.wall_factor": 0.0},
                        robots=[{"id": "r1", "x": 5.0, "y": 10.0, "radius": 0.2, "battery": 100}],
                        goals=[{"id": "goal", "x": 15.0, "y": 10.3}], chargers=[], obstacles=[])
        sim = Simulation(lv)
        prev, moves = sim.positions, []
        for _ in range(80):  # up to the arrival (then it turns for home, a legitimate reversal)
            snap = sim.step()
            if any(e.kind == "goal" for e in snap.events):
                break
            moves.append(sim.positions[0] - prev[0])
            prev = sim.positions
        mv = np.array(moves)
        cos = np.einsum("ij,ij->i", mv[1:], mv[:-1])
        return int(np.count_nonzero(cos < 0))
    assert reversals(0.5) == 0


def test_step_is_at_most_arrival_gain_times_the_distance_left(make_level):
    c = Controller(make_level({"controller.arrival_gain": 0.5}))
    pos = np.array([[5.0, 5.0], [5.0, 5.0], [5.0, 5.0]])
    tgt = np.array([[5.2, 5.0], [9.0, 5.0], [5.0, 5.0]])
    grad = np.array([[-40.0, 0.0], [-40.0, 0.0], [3.0, 3.0]])  # a steep well pulls far past the target
    step = c.step(grad, None, pos, tgt)
    np.testing.assert_allclose(np.hypot(*step.T), [0.1, c.max_step, 0.0], atol=1e-12)
    # without positions, only max_step applies (the paper's rule)
    np.testing.assert_allclose(np.hypot(*c.step(grad).T), c.max_step)


# -- escapes ---------------------------------------------------------------------------------------


def _cup(make_level, escape):
    """A robot behind a cup of obstacles that opens away from its goal: a deep local minimum."""
    cup = [{"id": f"o{k}", "x": 12.0 + 2.2 * np.cos(a), "y": 10.0 + 2.2 * np.sin(a), "radius": 0.9}
           for k, a in enumerate(np.linspace(-1.2, 1.2, 5))]
    lv = make_level({"controller.escape": escape, "battery.drain_per_unit": 0.0, "battery.drain_per_second": 0.0},
                    robots=[{"id": "r1", "x": 11.0, "y": 10.0, "radius": 0.2, "battery": 100}],
                    obstacles=cup, goals=[{"id": "goal", "x": 18.0, "y": 10.0}],
                    homes=[{"id": "home", "x": 2.0, "y": 10.0}], chargers=[])
    sim = Simulation(lv)
    for _ in sim.run(1500):
        pass
    return sim.metrics()


@pytest.mark.parametrize("escape", ["path", "vortex", "random", "virtual"])
def test_escapes_free_a_robot_the_field_alone_traps(make_level, escape):
    trapped = _cup(make_level, "none")
    assert trapped["totals"]["goal_arrivals"] == 0 and trapped["totals"]["stalled_steps"] > 1000
    freed = _cup(make_level, escape)
    assert freed["totals"]["goal_arrivals"] >= 1
    assert freed["totals"]["contacts"] == 0


# -- paper.json and the suite ----------------------------------------------------------------------


@pytest.mark.slow
def test_paper_outcome_does_not_depend_on_substeps_or_noise(paper_level):
    """Substeps 5, 10, 20 give trips within a +-5 % band (around their mean) and no contact; noise
    0.01 gives no contact."""
    trips = []
    for n in (0, 10, 20):
        sim = Simulation(paper_level.with_overrides({"physics.substeps": n}))
        for _ in sim.run(3000):
            pass
        t = sim.metrics()["totals"]
        assert t["contacts"] == 0 and t["depleted"] == 0
        trips.append(t["trips"])
    assert trips[0] >= 110
    mean = sum(trips) / len(trips)
    assert all(abs(t - mean) <= 0.05 * mean for t in trips), trips  # a +-5 % band
    for seed in (0, 3):
        sim = Simulation(paper_level.with_overrides({"controller.noise": 0.01}), seed=seed)
        for _ in sim.run(1500):
            pass
        assert sim.metrics()["totals"]["contacts"] == 0


@pytest.mark.slow
def test_reduced_navigation_suite():
    """Two sizes x two seeds of the suite, 1,500 steps: no contact of any kind, few stalls."""
    from pfarena import suite

    rows = suite.run_suite(suite.tasks([(20, 10), (50, 10)], [0, 1], 1500, stuck_window=500), workers=1)
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    for t in suite.table(rows):
        assert t["contacts_robot_robot_per_1k"] == 0
        assert t["contacts_robot_obstacle_per_1k"] == 0
        assert t["contacts_robot_wall_per_1k"] == 0
        assert t["stalled_pct"] < 5.0
        assert t["depleted"] == 0
        assert t["trips_per_robot"] > 2.0


@pytest.mark.slow
def test_suite_trips_do_not_depend_on_substeps():
    """Suite levels, 5 and 20 substeps: trips per robot within 5 % in each size, and the same (zero)
    contacts. Before the drive's lead and the smoothing, 20 substeps gave 10 % fewer trips."""
    from pfarena import suite

    sizes, seeds = [(20, 10), (50, 10)], [0, 1]
    tables = []
    for n in (0, 20):
        over = {"physics.substeps": n} if n else None
        rows = suite.run_suite(suite.tasks(sizes, seeds, 3000, overrides=over), workers=1)
        assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
        tables.append({(t["robots"], t["obstacles"]): t for t in suite.table(rows)})
    for size in sizes:
        a, b = tables[0][size], tables[1][size]
        assert abs(b["trips_per_robot"] / a["trips_per_robot"] - 1.0) <= 0.05, (size, a["trips_per_robot"], b["trips_per_robot"])
        for k in ("robot_robot", "robot_obstacle", "robot_wall"):
            assert a[f"contacts_{k}_per_1k"] == b[f"contacts_{k}_per_1k"] == 0


def _reversals(level, steps=300):
    """Share of robot-steps whose command points against the last step's (cosine < 0)."""
    sim = Simulation(level)
    cmds = []
    real = sim.world.step

    def spy(cmd):
        cmds.append(np.array(cmd, copy=True))
        return real(cmd)

    sim.world.step = spy
    for _ in sim.run(steps):
        pass
    c = np.array(cmds)
    moving = (np.hypot(*c[1:].transpose(2, 0, 1)) > 0) & (np.hypot(*c[:-1].transpose(2, 0, 1)) > 0)
    dot = np.einsum("tij,tij->ti", c[1:], c[:-1])
    return float(np.count_nonzero((dot < 0) & moving)) / max(1, int(np.count_nonzero(moving)))


def test_smoothing_stops_the_zigzag_on_a_suite_level():
    """On a generated level the unit-gain gradient step reverses direction on about 60 % of
    robot-steps (the repulsion curves more than the step can follow); smoothed, on under a third."""
    from pfarena.generate import random_level

    lv = random_level(20, 10, 0)
    raw = _reversals(lv.with_overrides({"controller.smoothing": 0.0}))
    smooth = _reversals(lv)
    assert lv.controller.smoothing == 0.5
    assert raw > 0.45 and smooth < 0.3 and smooth < 0.6 * raw, (raw, smooth)


def test_smoothing_filters_restarts_at_a_new_target_and_keeps_the_arrival_limit(make_level):
    """The smoothed command is s * last + (1 - s) * step; where the target changed it is the step
    itself; and it never exceeds arrival_gain times the distance left."""
    from pfarena.controllers.field import FieldController

    lv = make_level({"controller.smoothing": 0.25, "controller.arrival_gain": 0.5})
    fc = FieldController(lv)
    pos = np.array([[5.0, 5.0], [5.0, 5.0], [5.0, 5.0]])
    tgt = np.array([[15.0, 5.0], [15.0, 5.0], [5.3, 5.0]])
    first = np.array([[0.4, 0.0], [0.4, 0.0], [0.1, 0.0]])
    np.testing.assert_array_equal(fc._smooth(first, pos, tgt), first)  # nothing to smooth yet
    fc._last = first.copy()
    step = np.array([[0.0, 0.4], [0.0, 0.4], [0.0, 0.0]])
    moved = tgt.copy()
    moved[1] = [5.0, 15.0]  # robot 1 has a new target
    out = fc._smooth(step, pos, moved)
    np.testing.assert_allclose(out[0], 0.25 * first[0] + 0.75 * step[0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(out[1], step[1])
    # robot 2: 0.25 * 0.1 = 0.025 along x, within 0.5 * 0.3 of its target
    np.testing.assert_allclose(out[2], [0.025, 0.0], rtol=0, atol=1e-15)
    fc._last = np.array([[0.0, 0.0], [0.0, 0.0], [0.5, 0.0]])
    out = fc._smooth(np.array([[0.0, 0.0], [0.0, 0.0], [0.5, 0.0]]), pos, moved)
    assert np.hypot(*out[2]) == pytest.approx(0.5 * 0.3, rel=1e-12)  # the arrival limit again


def test_smoothing_leaves_escapes_at_full_speed_and_skips_a_stale_command(make_level):
    """An escaping robot near its target keeps its escape's full max_step (the arrival limit is for
    the field's own step), and a command from before steps the field controller did not make (the
    simulation was given other commands) is not blended in."""
    from pfarena.controllers.field import FieldController

    lv = make_level({"controller.smoothing": 0.5, "controller.arrival_gain": 0.1})
    fc = FieldController(lv)
    pos = np.array([[5.0, 5.0], [5.0, 5.0]])
    tgt = np.array([[7.0, 5.0], [7.0, 5.0]])
    fc._smooth(np.zeros((2, 2)), pos, tgt, np.zeros(2, bool), 0)
    fc._last = np.array([[0.0, 0.5], [0.0, 0.5]])
    escape = np.array([[0.5, 0.0], [0.5, 0.0]])  # both robots' steps are max_step
    out = fc._smooth(escape, pos, tgt, np.array([True, False]), 1)
    np.testing.assert_allclose(out[0], [0.25, 0.25], rtol=0, atol=1e-15)  # blended, not clipped
    assert np.hypot(*out[1]) == pytest.approx(0.1 * 2.0, rel=1e-12)  # the field's step: clipped
    fc._last = np.array([[0.0, 0.5], [0.0, 0.5]])
    out = fc._smooth(escape, pos, tgt, np.zeros(2, bool), 5)  # steps 2-4 came from elsewhere
    np.testing.assert_array_equal(out, escape)


def test_brake_matrix_and_pair_paths_agree(make_level):
    """The small-team matrix brake and the pair-list brake give the same safe velocities."""
    rng = np.random.default_rng(9)
    robots = [{"id": f"r{i}", "x": float(x), "y": float(y), "radius": 0.2, "battery": 100}
              for i, (x, y) in enumerate([(3, 3), (3.7, 3.2), (4.1, 5), (10, 10.5), (10.6, 10), (19.5, 19.4)])]
    obstacles = [{"id": "o1", "x": 5.0, "y": 3.5, "radius": 0.7}, {"id": "o2", "x": 11.0, "y": 12.0, "radius": 1.2}]
    lv = make_level({}, robots=robots, obstacles=obstacles)
    c = Controller(lv, accel=30.0)
    pos = np.array([[r["x"], r["y"]] for r in robots])
    a_pos, k, w = c.attractors(np.tile([1.0, 19.0], (len(pos), 1)), None, np.full(len(pos), 100.0),
                               np.zeros(len(pos), bool))
    v = rng.uniform(-5, 5, size=(len(pos), 2))
    assert c.matrix
    g1, _ = c.gradients(pos, a_pos, k, w)
    v1 = c.safe_velocity(v)
    c.matrix = False
    g2, _ = c.gradients(pos, a_pos, k, w)
    v2 = c.safe_velocity(v)
    np.testing.assert_allclose(g1, g2, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(v1, v2, rtol=1e-9, atol=1e-12)
    assert not np.allclose(v1, v)  # the brake did act in this scene


def test_navgrid_distances_and_headings(make_level):
    """On an empty world the grid distance is close to the straight line; behind a wall of obstacles
    it is longer, and following the headings from any free start reaches the target."""
    from pfarena.navgrid import NavGrid

    lv = make_level({}, obstacles=[{"id": f"w{k}", "x": 10.0, "y": 4.0 + 1.6 * k, "radius": 0.8} for k in range(8)])
    g = NavGrid(lv)
    target = np.array([16.0, 10.0])
    dist = g.distance_to(target)
    j, i = g.cell_of(np.array([[16.0, 3.0]]))
    assert dist[j[0], i[0]] == pytest.approx(7.0, rel=0.12)  # open ground: about the straight line
    j, i = g.cell_of(np.array([[4.0, 10.0]]))
    assert dist[j[0], i[0]] > 12.0 * 1.2  # the obstacle wall forces a detour
    for start in ([4.0, 10.0], [3.0, 17.0], [12.0, 2.0]):
        p = np.array([start])
        for _ in range(400):
            p = p + 0.2 * g.downhill(p, target[None])
            if np.hypot(*(p[0] - target)) < 0.5:
                break
        assert np.hypot(*(p[0] - target)) < 0.5, start


@pytest.mark.slow
def test_fast_elastic_crowd_never_enters_obstacles():
    """500 elastic robots in a 24 x 24 world with an unlimited actuator and the literal controller
    (no brake): contacts push robots far beyond max_step/dt, the substeps follow the real peak
    speed, and no robot centre ever gets inside an obstacle. (With the substep count fixed at the
    level's own, a centre does get 0.055 inside on this scene.)"""
    from pfarena.generate import random_level

    lv = random_level(500, 10, 1, size=(24, 24)).with_overrides(
        {**PAPER_LITERAL, "field.obstacle_amplitude": 0.0, "physics.elasticity": 1.0, "physics.max_force": 1e9})
    sim = Simulation(lv)
    obs = np.array([[o.x, o.y, o.radius] for o in lv.obstacles])
    v_top = lv.controller.max_step / lv.run.dt
    fastest = 0.0
    for _ in range(300):
        sim.step()
        p = sim.positions
        d = np.hypot(p[:, None, 0] - obs[None, :, 0], p[:, None, 1] - obs[None, :, 1]) - obs[None, :, 2]
        assert d.min() > 0.0, d.min()
        assert np.isfinite(p).all()
        fastest = max(fastest, float(np.hypot(*sim.velocities.T).max()))
    assert fastest > 2 * v_top  # the scene really is faster than the base substep rule assumes
