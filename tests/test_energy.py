"""Energy (pfarena.energy through pfarena.sim): battery models per robot, charger slots and
first-come-first-served queues, the energy diversion rule, charger choice, reachability, and the
charger metrics."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pfarena.energy import Batteries, unreachable
from pfarena.level import load_level, parse_level
from pfarena.modes import CHARGING, QUEUED
from pfarena.sim import Simulation

LEVELS = Path(__file__).resolve().parent.parent / "levels"


def crowd_level(capacity=2, rate=10.0, n=12, divert="threshold", **battery):
    """n robots in a 20 x 20 world, all below the 30 % threshold at the start, one charger."""
    robots = [{"id": f"r{k}", "x": 2.0 + 1.2 * (k % 4), "y": 8.0 + 1.2 * (k // 4), "radius": 0.2,
               "battery": 20.0 + k} for k in range(n)]
    charger = {"id": "charger", "x": 10.0, "y": 10.0}
    if capacity is not None:
        charger["capacity"] = capacity
    if rate is not None:
        charger["rate"] = rate
    return parse_level({
        "format": "pfarena-level", "version": 1, "name": "crowd", "world": {"width": 20, "height": 20},
        "robots": robots, "homes": [{"id": "home", "x": 2.0, "y": 3.0}], "goals": [{"id": "goal", "x": 18.0, "y": 17.0}],
        "chargers": [charger], "field": {"alpha": 0.05, "beta": 1.5},
        "controller": {"divert": divert},
        "battery": {"drain_per_unit": 0.05, "drain_per_second": 0.0, "drain_idle": 0.01, **battery},
    })


@pytest.fixture(scope="module")
def crowd_run():
    """A crowded run, every step recorded: 12 robots diverting at once to one 2-slot charger."""
    sim = Simulation(crowd_level())
    cap = sim.chargers.capacity
    rec = {"charging": [], "holders": [], "queued_pos": [], "called": [], "events": [], "since": {}}
    prev_slot = sim.chargers.slot.copy()
    for snap in sim.run(1500):
        ch = sim.chargers
        rec["charging"].append(np.bincount(snap.targets[snap.modes == CHARGING] - sim.first_charger, minlength=1))
        rec["holders"].append(ch.holders.copy())
        rec["queued_pos"].append(snap.positions[snap.modes == QUEUED])
        for i in np.flatnonzero(ch.queued):
            rec["since"].setdefault(i, []).append(int(ch.since[i]))
        called = np.flatnonzero((ch.slot >= 0) & (prev_slot < 0))
        rec["called"] += [(snap.step, int(i), int(ch.slot[i])) for i in called]
        prev_slot = ch.slot.copy()
        rec["events"] += list(snap.events)
    return sim, cap, rec


def test_charging_robots_never_exceed_capacity_at_any_step(crowd_run):
    sim, cap, rec = crowd_run
    charging = np.array(rec["charging"])
    assert charging.shape == (1500, 1)
    assert (charging <= cap).all() and (np.array(rec["holders"]) <= cap).all()
    assert charging.max() == 2  # the charger was full, so the check was not vacuous
    kinds = [e.kind for e in rec["events"]]
    assert kinds.count("queue") >= 8 and kinds.count("charge") >= 10 and "depleted" not in kinds


def test_queue_is_first_come_first_served(crowd_run):
    sim, cap, rec = crowd_run
    joined = {sim.robot_ids.index(e.robot): e.step for e in rec["events"] if e.kind == "queue"}
    calls = [i for _, i, _ in rec["called"] if i in joined]
    assert len(calls) >= 8
    order = sorted(calls, key=lambda i: (joined[i], i))
    assert calls == order  # called in the order they joined (ties: robot order)
    # and a called robot is the one that charges: no robot starts charging before it is called,
    # and every robot called before the last few did start (the way through the crowd after the
    # call is navigation's part, and a robot may overtake one called just before it on the way)
    starts = {sim.robot_ids.index(e.robot): e.step for e in rec["events"] if e.kind == "charge"}
    called_at = {i: step for step, i, _ in rec["called"]}
    assert all(starts[i] >= called_at[i] for i in calls if i in starts)
    assert all(i in starts for i in order[:-int(cap.sum())])
    # ... and does not hog its slot: it gets there within 200 steps of its call (the slowest way in
    # through this crowd took 180 steps)
    assert all(starts[i] - called_at[i] <= 200 for i in calls if i in starts)


def test_queued_robots_never_touch(crowd_run):
    sim, cap, rec = crowd_run
    closest = np.inf
    for pts in rec["queued_pos"]:
        if len(pts) > 1:
            d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
            closest = min(closest, d[np.triu_indices(len(pts), 1)].min())
    assert closest > 2 * 0.2 + 0.1, closest  # bodies (radius 0.2) stay apart, with room to spare
    assert not [e for e in rec["events"] if e.kind == "contact"]
    pts = np.concatenate([p for p in sim.chargers.points if len(p)])
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    assert d[np.triu_indices(len(pts), 1)].min() >= sim.chargers.spacing - 1e-9


def test_queued_robots_drain_idle_rate(crowd_run):
    """While it waits, a robot's battery falls by drain_idle per second plus the distance it creeps."""
    sim = Simulation(crowd_level(drain_idle=0.5, drain_per_unit=0.0))
    seen = 0
    prev = sim.batteries
    for snap in sim.run(300):
        q = (snap.modes == QUEUED) & (sim.chargers.since < snap.step)
        if q.any():
            np.testing.assert_allclose(prev[q] - snap.batteries[q], 0.5 * sim.dt, rtol=1e-9)
            seen += int(q.sum())
        prev = snap.batteries
    assert seen > 100


def test_charger_metrics_add_up(crowd_run):
    sim, cap, rec = crowd_run
    m = sim.metrics()
    c = m["chargers"]["charger"]
    assert c["capacity"] == 2 and c["rate"] == 10.0
    assert c["charges"] == m["totals"]["charges"] == sum(r["charges"] for r in m["robots"].values())
    assert 0.0 < c["utilisation"] <= 1.0
    assert c["max_charging"] == 2
    queue, charging = sim._metrics.queue_series()
    assert c["max_queue"] == queue.max() >= 8
    assert c["max_wait"] >= c["mean_wait"] > 0
    assert m["totals"]["max_wait"] == c["max_wait"]
    r0 = m["robots"]["r0"]
    assert r0["downtime"] > 0 and m["totals"]["energy"] > 0


def test_unlimited_instant_charger_has_no_queue(make_level):
    """Without capacity (the paper's charger) every robot charges the step it arrives."""
    sim = Simulation(crowd_level(capacity=None, rate=None))
    kinds = [e.kind for s in sim.run(400) for e in s.events]
    assert "queue" not in kinds and kinds.count("charge") == 12
    assert sim.metrics()["chargers"]["charger"]["utilisation"] is None


def test_sum_mode_respects_capacity():
    lv = crowd_level(n=6).with_overrides({"controller.mode": "sum"})
    sim = Simulation(lv)
    for snap in sim.run(600):
        assert np.count_nonzero(snap.modes == CHARGING) <= 2


# -- battery models ------------------------------------------------------------------------------


def test_per_robot_drains_and_battery_capacity(make_level):
    robots = [{"id": "r1", "x": 5.0, "y": 10.0, "radius": 0.2, "battery": 100},
              {"id": "r2", "x": 5.0, "y": 12.0, "radius": 0.2, "battery": 100, "battery_capacity": 2.0},
              {"id": "r3", "x": 5.0, "y": 14.0, "radius": 0.2, "battery": 100, "drain_per_second": 3.0},
              {"id": "r4", "x": 5.0, "y": 16.0, "radius": 0.2, "battery": 100, "drain_per_unit": 1.0}]
    lv = make_level({"battery.drain_per_unit": 0.0, "battery.drain_per_second": 1.0}, robots=robots)
    b = Batteries(lv)
    np.testing.assert_allclose(b.per_second, [1.0, 0.5, 3.0, 1.0])
    np.testing.assert_allclose(b.per_unit, [0.0, 0.0, 0.0, 1.0])
    sim = Simulation(lv)
    for _ in sim.run(10):  # 1 s
        pass
    used = 100.0 - sim.batteries
    np.testing.assert_allclose(used[:3], [1.0, 0.5, 3.0], rtol=1e-9)
    assert used[3] == pytest.approx(1.0 + sim.odometer[3], rel=1e-9)
    np.testing.assert_allclose(sim.snapshot().energy[:3], [1.0, 0.5, 3.0], rtol=1e-9)  # own battery %
    # the team's energy in standard batteries: r2's 0.5 % of a battery twice the size counts 1 %
    assert sim.metrics()["totals"]["energy"] == pytest.approx(1.0 + 1.0 + 3.0 + used[3], rel=1e-6)


def test_v1_levels_round_trip_without_new_keys(paper_level):
    d = paper_level.to_dict()
    assert set(d["chargers"][0]) == {"id", "x", "y"}
    assert set(d["robots"][0]) == {"id", "x", "y", "radius", "battery", "goal", "home"}
    lv = crowd_level()
    assert lv.to_dict()["chargers"][0]["capacity"] == 2
    assert parse_level(lv.to_dict()) == lv


# -- diversion -----------------------------------------------------------------------------------


def corridor(divert, battery=60.0):
    """A 40 x 10 corridor: home and charger at the left, the goal 36 units away. A round trip costs
    about 66 %, so a robot at 60 % that sets off for the goal cannot come back."""
    return parse_level({
        "format": "pfarena-level", "version": 1, "name": "corridor", "world": {"width": 40, "height": 10},
        "robots": [{"id": "r1", "x": 2.0, "y": 5.0, "radius": 0.2, "battery": battery}],
        "homes": [{"id": "home", "x": 2.0, "y": 3.0}], "goals": [{"id": "goal", "x": 38.0, "y": 5.0}],
        "chargers": [{"id": "charger", "x": 2.0, "y": 8.0}],
        "field": {"alpha": 0.05, "beta": 1.0}, "controller": {"divert": divert},
        "battery": {"drain_per_unit": 0.9, "drain_per_second": 0.0},
    })


def test_energy_rule_never_strands_where_the_threshold_does():
    runs = {}
    for rule in ("threshold", "energy"):
        sim = Simulation(corridor(rule))
        for _ in sim.run(1500):
            pass
        runs[rule] = sim.metrics()["totals"]
    assert runs["threshold"]["depleted"] == 1  # diverts at 20 %, 16 units from the charger... too late
    assert runs["energy"]["depleted"] == 0 and runs["energy"]["trips"] >= 2 and runs["energy"]["charges"] >= 2


def test_energy_rule_diverts_at_once_when_the_leg_cannot_be_afforded():
    sim = Simulation(corridor("energy"))
    snap = sim.step()
    assert sim.mode_names()[0] == "to_charger" and sim.place_ids[snap.targets[0]] == "charger"
    sim = Simulation(corridor("energy", battery=100.0))
    sim.step()
    assert sim.mode_names()[0] == "to_goal"  # a full battery affords goal and back (about 66 % x 1.3 + 5)


def test_a_leg_no_battery_affords_is_driven_and_abandoned_in_time():
    """With 1.2 % per unit even a full battery cannot do goal and back: the robot does not sit at
    the (instant) charger re-charging every step, it sets off and turns back in time."""
    lv = corridor("energy", battery=100.0).with_overrides({"battery.drain_per_unit": 1.2})
    sim = Simulation(lv)
    far = 0.0
    for snap in sim.run(800):
        far = max(far, float(snap.positions[0, 0]))
    m = sim.metrics()["totals"]
    assert m["depleted"] == 0 and far > 20.0 and 1 <= m["charges"] <= 10


def test_least_time_choice_spreads_robots_over_chargers():
    d = crowd_level(n=8).to_dict()
    d["chargers"] = [{"id": "near", "x": 8.0, "y": 10.0, "capacity": 1, "rate": 2.0},
                     {"id": "far", "x": 12.0, "y": 14.0, "capacity": 1, "rate": 2.0}]
    got = {}
    for choice in ("nearest", "least_time"):
        d["controller"]["charger_choice"] = choice
        sim = Simulation(parse_level(d))
        sim.step()
        got[choice] = sorted(sim.place_ids[t] for t in sim.targets)
    assert set(got["nearest"]) == {"near"}
    assert {"near", "far"} <= set(got["least_time"])


def test_unreachable_chargers_are_named(make_level):
    ring = [{"id": f"w{k}", "x": 10.0 + 2.0 * np.cos(a), "y": 6.0 + 2.0 * np.sin(a), "radius": 0.8}
            for k, a in enumerate(np.linspace(0, 2 * np.pi, 12, endpoint=False))]
    lv = make_level(obstacles=ring, chargers=[{"id": "walled", "x": 10.0, "y": 6.0},
                                              {"id": "open", "x": 15.0, "y": 15.0}])
    assert unreachable(lv) == [("r1", "walled")]
    assert unreachable(load_level(LEVELS / "warehouse.json")) == []


def test_validate_reports_unreachable_chargers(make_level, tmp_path, capsys):
    from pfarena.cli import main

    ring = [{"id": f"w{k}", "x": 10.0 + 2.0 * np.cos(a), "y": 6.0 + 2.0 * np.sin(a), "radius": 0.8}
            for k, a in enumerate(np.linspace(0, 2 * np.pi, 12, endpoint=False))]
    lv = make_level(obstacles=ring, chargers=[{"id": "walled", "x": 10.0, "y": 6.0}])
    path = tmp_path / "walled.json"
    path.write_text(json.dumps(lv.to_dict()), encoding="utf-8")
    assert main(["validate", str(path)]) == 0
    out = capsys.readouterr()
    assert "robot 'r1' has no path to charger 'walled'" in out.out + out.err


# -- the levels' stories ---------------------------------------------------------------------------


@pytest.mark.slow
def test_warehouse_threshold_strands_and_energy_does_not():
    """levels/warehouse.json (its notes give the numbers): the paper's rule with the nearest charger
    overloads charger-1 and robots run flat in its queue; energy with least_time strands none, and
    waits far less."""
    base = load_level(LEVELS / "warehouse.json")
    paper = Simulation(base.with_overrides({"controller.divert": "threshold", "controller.charger_choice": "nearest"}))
    for _ in paper.run():
        pass
    ours = Simulation(base)
    assert base.controller.divert == "energy" and base.controller.charger_choice == "least_time"
    cap = ours.chargers.capacity
    for snap in ours.run():
        charging = np.bincount(snap.targets[snap.modes == CHARGING] - ours.first_charger, minlength=len(cap))
        assert (charging <= cap).all()
    p, o = paper.metrics()["totals"], ours.metrics()["totals"]
    assert p["depleted"] >= 1 and o["depleted"] == 0  # the paper's rule strands robots; energy none
    assert o["max_wait"] < 0.5 * p["max_wait"] and o["mean_wait"] < 0.5 * p["mean_wait"]
    assert o["contacts"] == 0


def test_level_set_edits_charger_and_robot_battery_fields(tmp_path, make_level):
    from pfarena.cli import main

    path = tmp_path / "lv.json"
    path.write_text(json.dumps(make_level().to_dict()), encoding="utf-8")
    assert main(["level", "set", str(path), "charger", "--capacity", "2", "--rate", "5"]) == 0
    assert main(["level", "set", str(path), "r1", "--battery-capacity", "2", "--drain-idle", "0.1"]) == 0
    lv = load_level(path)
    assert (lv.chargers[0].capacity, lv.chargers[0].rate) == (2, 5.0)
    assert (lv.robots[0].battery_capacity, lv.robots[0].drain_idle) == (2.0, 0.1)
    assert main(["level", "set", str(path), "charger", "--capacity", ""]) == 0
    assert load_level(path).chargers[0].capacity is None
    assert main(["level", "set", str(path), "charger", "--capacity", "1.5"]) == 2


def _two_chargers(robot_y=10.0):
    """One robot at 20 % heading for the nearer of two chargers (left one 4 units away, right one 8)."""
    return parse_level({
        "format": "pfarena-level", "version": 1, "name": "two-chargers", "world": {"width": 20, "height": 20},
        "robots": [{"id": "r0", "x": 8.0, "y": robot_y, "radius": 0.2, "battery": 20.0}],
        "homes": [{"id": "home", "x": 2.0, "y": 18.0}], "goals": [{"id": "goal", "x": 18.0, "y": 18.0}],
        "chargers": [{"id": "left", "x": 4.0, "y": 10.0}, {"id": "right", "x": 16.0, "y": 10.0}],
        "field": {"alpha": 0.05, "beta": 1.5}, "controller": {"charger_choice": "least_time"},
        "battery": {"drain_per_unit": 0.05, "drain_per_second": 0.0},
    })


def test_a_robot_that_makes_no_progress_to_its_charger_tries_another():
    """A robot whose way to its charger brings it no closer (a crowd it wanders in, not a stall) for
    NO_PROGRESS_STEPS control steps chooses again, leaving that charger out; one making progress
    keeps its choice."""
    from pfarena import sim as S

    sim = Simulation(_two_chargers())
    sim.step()
    left, right = sim.first_charger, sim.first_charger + 1
    assert sim.to_charger[0] and sim.charger_of[0] == left
    for _ in range(3):  # on its way (4 units at 0.5 a step), getting closer: no change
        sim.step()
    assert sim.to_charger[0] and not sim.charging[0]
    assert sim.charger_of[0] == left
    # now pretend the last time it came 1 unit closer was NO_PROGRESS_STEPS ago
    sim._charger_since[0] = sim.step_count + 1 - S.NO_PROGRESS_STEPS
    sim._charger_best[0] = 0.0  # ... and that it was at the charger's doorstep then
    sim.step()
    assert sim.charger_of[0] == right
    assert np.array_equal(sim.place_pos[sim.charger_of[0]], [16.0, 10.0])


def test_the_only_charger_is_kept_when_no_progress_is_made():
    """With nothing else within reach (one charger), the no-progress rule changes nothing."""
    lv = _two_chargers()
    d = lv.to_dict()
    d["chargers"] = d["chargers"][:1]
    sim = Simulation(parse_level(d))
    sim.step()
    sim._charger_since[0] = sim.step_count + 1 - 10_000
    sim.step()
    assert sim.charger_of[0] == sim.first_charger
