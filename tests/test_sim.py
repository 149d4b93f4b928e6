"""Simulation (pfarena.sim): the switch at B = beta/alpha, charging, battery drain and depletion,
the goal/home shuttle, finiteness, the paper's story and the sum-mode stall, through metrics."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pfarena import field as F
from pfarena.level import PAPER_LITERAL, load_level
from pfarena.metrics import story_ok
from pfarena.sim import MODES, Simulation

LEVELS = Path(__file__).resolve().parent.parent / "levels"

# The base level (conftest): robot r1 at (5, 10), home (3, 10), goal (17, 10), charger (10, 3).
# The paper's diversion rule (controller.divert = threshold): these tests are about the switch at beta/alpha.
QUIET = {"field.obstacle_amplitude": 0.0, "field.alpha": 0.05, "field.beta": 1.5,
         "controller.divert": "threshold"}  # threshold 30
#: The paper's literal controller (pfarena.level.PAPER_LITERAL), for tests of the paper's own dynamics.
LITERAL = PAPER_LITERAL
NO_DRAIN = {"battery.drain_per_unit": 0.0, "battery.drain_per_second": 0.0}


def robot(battery, x=5.0, y=10.0, rid="r1", radius=0.2):
    return {"id": rid, "x": x, "y": y, "radius": radius, "battery": battery}


def place(sim, pid):
    return sim.place_ids.index(pid)


def mode(sim, i=0):
    return sim.mode_names()[i]


def run_until(sim, pred, limit):
    """Step until ``pred(snap)``; return the snapshot (fails after ``limit`` steps)."""
    for _ in range(limit):
        snap = sim.step()
        if pred(snap):
            return snap
    pytest.fail(f"condition not met within {limit} steps")


# -- the switch at B = beta/alpha ----------------------------------------------------------------


def test_switch_threshold_is_beta_over_alpha(make_level):
    assert make_level(QUIET).switch_threshold == pytest.approx(30.0)
    assert Simulation(make_level({**QUIET, "field.beta": 3.0})).threshold == pytest.approx(60.0)


def test_just_above_threshold_heads_for_goal(make_level):
    sim = Simulation(make_level({**QUIET, **NO_DRAIN}, robots=[robot(30.001)]))
    goal = place(sim, "goal")
    p0 = sim.positions[0]
    snap = sim.step()
    assert snap.targets[0] == goal and MODES[snap.modes[0]] == "to_goal"
    step = snap.positions[0] - p0
    # Straight at the goal, a whole max_step from rest: the drive's lead gives the robot its
    # commanded velocity before pymunk's first position update (see test_physics).
    assert step[0] == pytest.approx(0.5, abs=1e-9) and abs(step[1]) < 1e-9
    events = [e for s in sim.run(100) for e in s.events]
    assert [(e.kind, e.other) for e in events][:1] == [("goal", "goal")]
    assert not any(e.kind == "charge" for e in events)


def test_just_below_threshold_diverts_to_charger_recharges_and_resumes(make_level):
    sim = Simulation(make_level({**QUIET, **NO_DRAIN}, robots=[robot(29.999)]))
    goal, charger = place(sim, "goal"), place(sim, "charger")
    snap = sim.step()
    assert snap.targets[0] == charger and MODES[snap.modes[0]] == "to_charger"
    d0 = np.linalg.norm(np.array([5.0, 10.0]) - sim.place_pos[charger])
    first = 0.5  # from rest, see above
    assert np.linalg.norm(snap.positions[0] - sim.place_pos[charger]) == pytest.approx(d0 - first, abs=1e-6)
    snap = run_until(sim, lambda s: any(e.kind == "charge" for e in s.events), 100)
    ev = [e for e in snap.events if e.kind == "charge"][0]
    assert (ev.robot, ev.other) == ("r1", "charger")
    assert np.linalg.norm(snap.positions[0] - sim.place_pos[charger]) <= sim.level.controller.arrival_radius
    # Instant charging: full at once, and back on the task in the same step.
    assert snap.batteries[0] == 100.0
    assert any(e.kind == "charged" for e in snap.events)
    assert snap.targets[0] == goal and MODES[snap.modes[0]] == "to_goal"
    snap = run_until(sim, lambda s: any(e.kind == "goal" for e in s.events), 200)
    assert snap.batteries[0] == 100.0


def test_latch_happens_the_step_after_battery_crosses_threshold(make_level):
    """With drain, a robot starting at 31% heads for its goal until its battery is below 30%, then
    for the charger (the switch), held even though it moves away from the goal."""
    lv = make_level({**QUIET, "battery.drain_per_unit": 0.5, "battery.drain_per_second": 0.0},
                    robots=[robot(31.0)])
    sim = Simulation(lv)
    goal, charger = place(sim, "goal"), place(sim, "charger")
    prev_battery = sim.batteries[0]
    crossed = None
    for snap in sim.run(80):
        if crossed is None:
            assert snap.targets[0] == goal
            if prev_battery < 30.0:
                pytest.fail("did not switch after the battery fell below the threshold")
            if snap.batteries[0] < 30.0:
                crossed = snap.step
        elif snap.step == crossed + 1:
            assert snap.targets[0] == charger and MODES[snap.modes[0]] == "to_charger"
        elif not any(e.kind == "charge" for e in snap.events) and sim.batteries[0] < 30.0:
            assert snap.targets[0] == charger  # held until charged
        prev_battery = snap.batteries[0]
    # 1% at 0.5%/unit is 2 units: 0.4 in the first step (from rest), then 0.5 a step -> step 5.
    assert crossed == 5


def test_switch_picks_and_keeps_the_nearest_charger(make_level):
    chargers = [{"id": "far", "x": 18.0, "y": 18.0}, {"id": "near", "x": 5.0, "y": 4.0}]
    sim = Simulation(make_level({**QUIET, **NO_DRAIN}, robots=[robot(10.0)], chargers=chargers))
    snap = sim.step()
    assert sim.place_ids[snap.targets[0]] == "near"
    snap = run_until(sim, lambda s: any(e.kind == "charge" for e in s.events), 100)
    assert [e.other for e in snap.events if e.kind == "charge"] == ["near"]


def test_sum_mode_has_no_latch(make_level):
    """sum mode: a low battery adds the charger term but never latches the charger as target."""
    lv = make_level({**QUIET, **NO_DRAIN, "controller.mode": "sum"}, robots=[robot(20.0)])
    sim = Simulation(lv)
    goal, home = place(sim, "goal"), place(sim, "home")
    for snap in sim.run(200):
        assert snap.targets[0] in (goal, home)
        assert MODES[snap.modes[0]] in ("to_goal", "to_home", "stalled")


# -- charging at a rate --------------------------------------------------------------------------


def test_rate_charging_takes_the_expected_steps(make_level):
    rate, dt = 20.0, 0.1  # 2 % per step
    lv = make_level({**QUIET, "battery.drain_per_unit": 0.0, "battery.drain_per_second": 0.5,
                     "battery.charging": "rate", "battery.charge_rate": rate, "run.dt": dt},
                    robots=[robot(20.5)])
    sim = Simulation(lv)
    charger, goal = place(sim, "charger"), place(sim, "goal")
    snap = run_until(sim, lambda s: any(e.kind == "charge" for e in s.events), 100)
    start_step = snap.step
    start_value = snap.batteries[0]
    before = 20.5 - 0.5 * dt * start_step  # time drain up to and including the arrival step
    assert start_value == pytest.approx(before + rate * dt, abs=1e-9)  # charging began in that step
    expected = int(np.ceil((100.0 - start_value) / (rate * dt) - 1e-9))
    values = [start_value]
    while True:
        snap = sim.step()
        if any(e.kind == "charged" for e in snap.events):
            break
        assert MODES[snap.modes[0]] == "charging" and snap.targets[0] == charger
        values.append(snap.batteries[0])
        assert snap.step - start_step < 200
    assert snap.step - start_step == expected
    # +2 % every step, no time drain while charging, capped at exactly 100.
    np.testing.assert_allclose(np.diff(values), rate * dt, atol=1e-9)
    assert snap.batteries[0] == 100.0
    assert snap.targets[0] == goal and MODES[snap.modes[0]] != "charging"
    p = snap.positions[0]
    snap = sim.step()
    assert MODES[snap.modes[0]] == "to_goal"
    assert np.linalg.norm(snap.positions[0] - sim.place_pos[goal]) < np.linalg.norm(p - sim.place_pos[goal]) - 0.2
    assert sim.metrics()["robots"]["r1"]["charges"] == 1


def test_no_spurious_stall_when_rate_charging_ends(make_level):
    # Charging takes ~155 steps, longer than the 40-step stall window.
    lv = make_level({**QUIET, **NO_DRAIN, "battery.charging": "rate", "battery.charge_rate": 5.0},
                    robots=[robot(20.5)])
    sim = Simulation(lv)
    kinds = [(e.kind, MODES[s.modes[0]]) for s in sim.run(250) for e in s.events]
    assert ("charged", "to_goal") in kinds
    assert not any(k == "stall" for k, _ in kinds)
    assert sim.metrics()["robots"]["r1"]["stalled_steps"] == 0


def test_stall_is_not_declared_before_a_full_window_after_charging(make_level):
    """A robot that leaves the charger slowly (sum mode: it sits in the charger's well) is only
    called stalled once a whole stall_window has passed since it charged, and does not flap."""
    lv = make_level({**LITERAL, "field.alpha": 0.05, "field.beta": 2.75, "field.obstacle_amplitude": 0.0,
                     "controller.mode": "sum", "battery.drain_per_unit": 0.0, "battery.drain_per_second": 1.0},
                    robots=[robot(50.0, x=5.0, y=3.0)], homes=[{"id": "home", "x": 5.0, "y": 3.0}],
                    goals=[{"id": "goal", "x": 15.0, "y": 15.0}], chargers=[{"id": "charger", "x": 3.0, "y": 17.0}])
    window = lv.controller.stall_window
    sim = Simulation(lv)
    events = [e for s in sim.run(1000) for e in s.events]
    charged = [e.step for e in events if e.kind == "charged"]
    stalls = [e.step for e in events if e.kind == "stall"]
    assert charged and stalls, "the scenario charges and then stalls"
    for c in charged:
        after = [st for st in stalls if st > c]
        assert not after or after[0] >= c + window, (c, after[:3])
    flips = [e.step for e in events if e.kind in ("stall", "unstall")]
    assert all(b - a > 1 for a, b in zip(flips, flips[1:])), "stall/unstall flapping step to step"


def test_min_battery_includes_the_low_point_of_an_instant_charge(make_level):
    """Drain and an instant refill happen in one step; the battery a robot arrived with is in the
    charge event and in min_battery, below every snapshot's battery."""
    lv = make_level({**QUIET, "battery.drain_per_unit": 0.5, "battery.drain_per_second": 0.0},
                    robots=[robot(31.0, x=10.0, y=8.0)])
    sim = Simulation(lv)
    seen = []
    ev = None
    for s in sim.run(200):
        seen.append(float(s.batteries[0]))
        ev = ev or next((e for e in s.events if e.kind == "charge"), None)
    assert ev is not None
    assert ev.value < 30.0 and ev.value < min(seen)
    assert sim.metrics()["robots"]["r1"]["min_battery"] == pytest.approx(ev.value)


def test_robot_robot_contact_counted_once_per_pair_and_once_per_robot(make_level):
    """Two robots driven head-on at each other (no repulsion) touch once: one pair contact, and
    one contact in each robot's own count."""
    lv = make_level({**LITERAL, **QUIET, **NO_DRAIN, "field.robot_amplitude_factor": 0.0},
                    robots=[robot(100.0, x=6.0, y=10.0, rid="a"), robot(100.0, x=14.0, y=10.0, rid="b")],
                    homes=[{"id": "home", "x": 2.0, "y": 10.0}, {"id": "home2", "x": 18.0, "y": 10.0}],
                    goals=[{"id": "goal", "x": 17.0, "y": 10.0}, {"id": "goal2", "x": 3.0, "y": 10.0}])
    d = lv.to_dict()
    d["robots"][1]["goal"], d["robots"][1]["home"] = "goal2", "home2"
    from pfarena.level import parse_level

    sim = Simulation(parse_level(d))
    for _ in sim.run(30):
        pass
    m = sim.metrics()
    assert m["contacts"]["robot_robot"] == 1
    assert m["robots"]["a"]["contacts"]["robot"] == 1 and m["robots"]["b"]["contacts"]["robot"] == 1
    assert m["totals"]["contacts"] == 1


# -- battery drain and depletion -----------------------------------------------------------------


def test_battery_drains_with_distance_and_time(make_level):
    u, s, dt = 0.3, 0.7, 0.1
    lv = make_level({**QUIET, "battery.drain_per_unit": u, "battery.drain_per_second": s, "field.beta": 0.01},
                    robots=[robot(100.0)])
    sim = Simulation(lv)
    prev = sim.positions
    odo = 0.0
    for snap in sim.run(300):
        odo += np.linalg.norm(snap.positions[0] - prev[0])
        prev = snap.positions
        assert snap.odometer[0] == pytest.approx(odo, rel=1e-12)
        assert snap.batteries[0] == pytest.approx(100.0 - u * odo - s * dt * snap.step, abs=1e-9)
    assert odo > 20  # it shuttled: distance drain really was exercised
    assert sim.metrics()["robots"]["r1"]["distance"] == pytest.approx(odo, abs=1e-5)


def test_robot_at_zero_stops_and_counts_as_depleted(make_level):
    lv = make_level({**QUIET, "battery.drain_per_unit": 1.0, "battery.drain_per_second": 0.0},
                    robots=[robot(2.0, y=16.0), robot(100.0, x=5.0, y=4.0, rid="r2")], chargers=[])
    sim = Simulation(lv)
    snap = run_until(sim, lambda s: any(e.kind == "depleted" for e in s.events), 20)
    dead = snap.step
    assert [e.robot for e in snap.events if e.kind == "depleted"] == ["r1"]
    assert snap.batteries[0] == 0.0 and MODES[snap.modes[0]] == "depleted"
    # Commanded to zero from the next step: it coasts for at most one substep, then stands still.
    h_max = sim.world.h * lv.controller.max_step / lv.run.dt
    p_dead = snap.positions[0]
    snap = sim.step()
    assert np.linalg.norm(snap.positions[0] - p_dead) <= h_max + 1e-12
    p_still = snap.positions[0]
    for snap in sim.run(50):
        assert snap.positions[0].tolist() == p_still.tolist()
        assert snap.batteries[0] == 0.0 and MODES[snap.modes[0]] == "depleted"
        assert not any(e.robot == "r1" for e in snap.events)
    assert snap.velocities[0].tolist() == [0.0, 0.0]
    assert MODES[snap.modes[1]] != "depleted"  # the other robot is fine
    m = sim.metrics()
    assert m["robots"]["r1"]["depleted"] is True and m["robots"]["r1"]["depleted_at_step"] == dead
    assert m["robots"]["r2"]["depleted"] is False
    assert m["totals"]["depleted"] == 1
    ok, reasons = story_ok(m)
    assert not ok and any("r1" in r and "flat" in r for r in reasons)


# -- the shuttle ---------------------------------------------------------------------------------


def test_goal_arrival_switches_target_to_home_and_back(make_level):
    sim = Simulation(make_level({**QUIET, **NO_DRAIN}, robots=[robot(100.0)]))
    goal, home = place(sim, "goal"), place(sim, "home")
    assert sim.targets[0] == goal and mode(sim) == "to_goal"
    arrivals = []
    for snap in sim.run(400):
        for e in snap.events:
            if e.kind in ("goal", "home"):
                arrivals.append(e.kind)
                where = sim.place_pos[goal if e.kind == "goal" else home]
                assert np.linalg.norm(snap.positions[0] - where) <= sim.level.controller.arrival_radius
                assert snap.targets[0] == (home if e.kind == "goal" else goal)
                assert MODES[snap.modes[0]] == ("to_home" if e.kind == "goal" else "to_goal")
    assert len(arrivals) >= 6
    assert arrivals == ["goal", "home"] * (len(arrivals) // 2) + ["goal"] * (len(arrivals) % 2)
    m = sim.metrics()["robots"]["r1"]
    assert m["goal_arrivals"] == arrivals.count("goal") and m["trips"] == arrivals.count("home")


@pytest.mark.parametrize("where", ["goal", "home", "charger"])
@pytest.mark.parametrize("ctrl_mode", ["switch", "sum"])
def test_robot_starting_exactly_on_a_place_gets_a_finite_command(make_level, where, ctrl_mode):
    xy = {"goal": (17.0, 10.0), "home": (3.0, 10.0), "charger": (10.0, 3.0)}[where]
    lv = make_level({**QUIET, "controller.mode": ctrl_mode, "field.epsilon": 1e-3},
                    robots=[robot(20.0 if where == "charger" else 80.0, *xy)],
                    obstacles=[{"id": "o", "x": 19.0, "y": 19.0, "radius": 0.3}])
    sim = Simulation(lv)
    # An obstacle near one of the query points keeps Simulation.potential/gradient off the int64
    # bug (see tests/test_field.py::test_gaussian_potential_dtype_without_pairs).
    g = sim.gradient(0, np.array([xy, xy, [19.0, 19.0]]))
    assert np.isfinite(g).all()
    assert np.isfinite(sim.potential(0, np.array([xy, [10.0, 10.0], [19.0, 19.0]]))).all()
    # The robot's own first command, from the field at its own position.
    pos, k, w = sim._terms()
    cmd = sim.ctrl.command(sim.ctrl.team_gradient(sim.positions, pos, k, w))
    assert np.isfinite(cmd).all()
    for snap in sim.run(30):
        assert np.isfinite(snap.positions).all() and np.isfinite(snap.velocities).all()
        assert np.isfinite(snap.batteries).all()
    if where == "goal":
        assert sim.metrics()["robots"]["r1"]["goal_arrivals"] >= 1


# -- paper.json: the story ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_run():
    """paper.json for its default run; every snapshot checked for NaN on the way."""
    lv = load_level(LEVELS / "paper.json")
    sim = Simulation(lv)
    bat = [sim.batteries]
    tgt = [sim.targets]
    for snap in sim.run():
        for a in (snap.positions, snap.velocities, snap.batteries, snap.odometer):
            assert np.isfinite(a).all(), f"non-finite state at step {snap.step}"
        bat.append(snap.batteries)
        tgt.append(snap.targets)
    return lv, sim, np.array(bat), np.array(tgt), sim.metrics()


def test_paper_story_through_metrics(paper_run):
    lv, sim, _, _, m = paper_run
    assert m["steps"] == lv.run.steps
    assert set(m["robots"]) == {r.id for r in lv.robots}
    for rid, r in m["robots"].items():
        assert r["trips"] >= 1, rid
        assert r["goal_arrivals"] >= 1 and r["home_arrivals"] >= 1, rid
        assert r["charges"] >= 1, rid
        assert r["depleted"] is False and r["min_battery"] > 0, rid
        assert r["contacts"] == {"robot": 0, "obstacle": 0, "wall": 0}, rid
        # It diverted because it was low, not by chance: the battery went below beta/alpha.
        assert r["min_battery"] < lv.switch_threshold, rid
    assert m["contacts"] == {"robot_robot": 0, "robot_obstacle": 0, "robot_wall": 0}
    assert story_ok(m) == (True, [])
    json.dumps(m, allow_nan=False)


def test_paper_robots_divert_when_below_threshold(paper_run):
    """Whenever a robot's battery is below beta/alpha its attractor is the charger (after the step
    that crossed it), and it is above the threshold after every charge."""
    lv, sim, bat, tgt, _ = paper_run
    charger = sim.place_ids.index(lv.chargers[0].id)
    low = bat[:-1] < lv.switch_threshold  # state after step t ...
    assert low.any(axis=0).all()  # every robot got low at some point
    charged_next = bat[1:] == 100.0  # (unless it reached the charger in step t+1 and is full again)
    assert np.all(tgt[1:][low & ~charged_next] == charger)  # ... means the charger is the target at t+1
    assert np.all(bat[1:][low & charged_next] == 100.0)
    assert bat.max() <= 100.0 and bat.min() > 0.0


def test_paper_sum_is_the_same_scene_in_sum_mode():
    """paper-sum.json is paper.json with eq. 9 summed and the paper's literal controller."""
    path = LEVELS / "paper-sum.json"
    if not path.exists():
        pytest.skip("levels/paper-sum.json not present")
    a = load_level(LEVELS / "paper.json").with_overrides(PAPER_LITERAL).to_dict()
    b = load_level(path).to_dict()
    assert b["controller"]["mode"] == "sum" and a["controller"]["mode"] == "switch"
    for d in (a, b):
        d.pop("name"), d.pop("description", None), d.pop("notes", None), d["controller"].pop("mode")
    assert a == b


def _paper_sum():
    path = LEVELS / "paper-sum.json"
    if path.exists():
        return load_level(path)
    return load_level(LEVELS / "paper.json").with_overrides({"controller.mode": "sum"})


def test_sum_mode_stalls_on_the_paper_scene(paper_run):
    """docs/paper-notes.md (3) on the paper scene: with goal and charger summed (eq. 9), robots stall.

    Asserted: over the same 3000 steps, (a) sum mode spends over half of all robot-steps stalled
    and more than 20x the stalled steps of switch mode; (b) it completes fewer than a tenth of the
    switch-mode trips and never charges (no robot reaches the charger, so the switch at
    B = beta/alpha never happens); (c) at the end at least 4 of 5 robots are stalled, each more
    than the arrival radius from both its task target and the charger, with the two pulling in
    opposite directions (it sits between them) and the field there nearly flat (a local minimum)."""
    lv_sw, _, _, _, m_sw = paper_run
    lv = _paper_sum()
    sim = Simulation(lv)
    for _ in sim.run(lv_sw.run.steps):
        pass
    m = sim.metrics()
    n, steps = sim.n, m["steps"]
    assert m["totals"]["stalled_steps"] > 0.5 * n * steps
    assert m["totals"]["stalled_steps"] > 20 * max(m_sw["totals"]["stalled_steps"], 1)
    assert m["totals"]["trips"] < m_sw["totals"]["trips"] / 10
    assert m["totals"]["charges"] == 0 and m_sw["totals"]["charges"] >= n
    assert m["totals"]["depleted"] == 0 and m["totals"]["contacts"] == 0
    stalled = [i for i, s in enumerate(sim.mode_names()) if s == "stalled"]
    assert len(stalled) >= 4
    charger = sim.place_pos[sim.charger_idx[0]]
    r_arr = lv.controller.arrival_radius
    for i in stalled:
        p = sim.positions[i]
        task = sim.place_pos[sim.task_targets[i]]
        assert np.linalg.norm(p - task) > r_arr and np.linalg.norm(p - charger) > r_arr
        assert np.dot(task - p, charger - p) < 0  # target and charger on opposite sides
        q = np.vstack([p, sim.ctrl.obstacles[0]])
        assert np.linalg.norm(sim.gradient(i, q)[0]) < 0.05  # vs 2*alpha*d ~ 1 when travelling


@pytest.mark.parametrize("ctrl_mode", ["sum", "switch"])
def test_analysis_stall_through_the_simulator(make_level, ctrl_mode):
    """docs/paper-notes.md (3)'s case gamma/alpha = 1.1, now with physics: goal (15,15), charger (3,17),
    start (5,3). Battery 50 and beta = 2.75 give gamma/alpha = 2.75/50/0.05 = 1.1, and a switch
    threshold of 55 > 50. sum mode stalls at the table's distances (6.39 to the goal, 5.78 to the
    charger); switch mode goes to the charger, charges and then reaches the goal."""
    lv = make_level({**LITERAL, **NO_DRAIN, "field.obstacle_amplitude": 0.0, "field.alpha": 0.05, "field.beta": 2.75,
                     "field.epsilon": 1e-3, "controller.mode": ctrl_mode},
                    robots=[robot(50.0, 5.0, 3.0)], homes=[{"id": "home", "x": 1.0, "y": 1.0}],
                    goals=[{"id": "goal", "x": 15.0, "y": 15.0}], chargers=[{"id": "charger", "x": 3.0, "y": 17.0}])
    sim = Simulation(lv)
    events = [e.kind for s in sim.run(400) for e in s.events]
    p = sim.positions[0]
    dg, dc = np.linalg.norm(p - [15.0, 15.0]), np.linalg.norm(p - [3.0, 17.0])
    if ctrl_mode == "sum":
        # The pure-field descent reproduces the table to < 1e-3; the physics follows the command
        # exactly when unclipped (test_physics), so the same 0.01 tolerance applies.
        assert dg == pytest.approx(6.39, abs=0.01) and dc == pytest.approx(5.78, abs=0.01)
        assert "charge" not in events and "goal" not in events
        assert mode(sim) == "stalled"
        g = F.attractor_gradient([p], [15, 15], 0.05, 1.0, 1e-3) + F.attractor_gradient([p], [3, 17], 0.055, 1.0, 1e-3)
        assert np.linalg.norm(g) < 1e-6
    else:
        assert events.index("charge") < events.index("goal")
        assert sim.metrics()["robots"]["r1"]["charges"] == 1


def test_metrics_counts_are_current_at_every_step():
    """The collector adds per-mode counts once per run of equal modes: read at any step they are
    the steps counted so far (stalled, and off task at a charger), as in result()."""
    from pfarena.generate import random_level
    from pfarena.modes import CHARGING, DEPLETED, QUEUED, STALLED, TO_CHARGER

    sim = Simulation(random_level(40, 30, 2), seed=2)
    m = sim._metrics
    stalled = np.zeros(sim.n, dtype=np.int64)
    off = np.zeros(sim.n, dtype=np.int64)
    snap = m.last  # the collector counts the state before the first step too
    for k in range(600):
        stalled += snap.modes == STALLED
        off += np.isin(snap.modes, [TO_CHARGER, QUEUED, CHARGING, DEPLETED])
        if k % 37 == 0:
            assert np.array_equal(m.stalled_steps, stalled) and np.array_equal(m.downtime_steps, off)
        snap = sim.step()
    assert stalled.sum() > 0 and off.sum() > 0
    res = sim.metrics()
    assert res["totals"]["stalled_steps"] == int(m.stalled_steps.sum())
