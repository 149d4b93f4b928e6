"""Contact episodes (pfarena.contacts, fed by pfarena.physics) on hand-built scenes whose answers
are known in advance: a head-on collision, a press held for K steps, a robot resting against a
wall, a bouncing robot, and a crowd pushed into an obstacle."""

from __future__ import annotations

import numpy as np
import pytest

from pfarena import physics as P
from pfarena.contacts import ContactBook
from pfarena.level import PAPER_LITERAL
from pfarena.sim import Simulation

#: The smallest drive force a level accepts: robots then coast (the drive's share of any impulse is
#: at most TINY * elapsed time, and every test below allows for it).
TINY = 1e-6


def robot(rid, x, y=10.0, radius=0.2):
    return {"id": rid, "x": x, "y": y, "radius": radius, "battery": 100}


def coasting_world(make_level, robots, **over):
    lv = make_level({"physics.max_force": TINY, **over}, robots=robots, obstacles=[])
    return lv, P.World(lv)


def run(w, steps, command=None):
    cmd = np.zeros((w.n, 2)) if command is None else command
    for _ in range(steps):
        w.step(cmd)


# -- head-on, inelastic ------------------------------------------------------------------------


@pytest.mark.parametrize("v", [1.0, 2.0, 4.5])
def test_head_on_inelastic_impulse_speed_point_and_step(make_level, v):
    """Two robots of mass m coast at each other, each at v (closing speed 2v), elasticity 0. The
    momentum each loses is the reduced mass times the closing speed, m/2 * 2v = m v; the contact
    point is the midpoint between them (by symmetry); the contact is found in the first substep
    whose positions overlap."""
    m, r, gap0 = 1.0, 0.2, 3.57
    lv, w = coasting_world(make_level, [robot("a", 10.0 - r - gap0 / 2, 10.5), robot("b", 10.0 + r + gap0 / 2, 10.5)])
    w.set_velocities([[v, 0.0], [-v, 0.0]])
    steps = 30
    run(w, steps)
    assert w.last_substeps == w.substeps  # speeds below max_step/dt: the level's count throughout
    h, n = lv.run.dt / w.substeps, w.substeps
    k = int(np.floor(gap0 / (2 * v * h))) + 1  # first substep with an overlap
    assert (k - 1) * 2 * v * h < gap0 < k * 2 * v * h
    eps = w.contacts.episodes()
    assert len(eps) == 1
    e = eps[0]
    assert (e.kind, e.a, e.b) == ("robot-robot", 0, 1)
    assert e.begin_step == -(-k // n) and e.begin_time == pytest.approx(k * h, rel=1e-12)
    assert e.end_step is None  # inelastic: they stay together
    exact = m * v
    drive = 2 * TINY * steps * lv.run.dt  # the drive's largest possible share
    assert abs(e.impulse - exact) <= 0.02 * exact and abs(e.impulse - exact) <= drive + 1e-9
    assert e.impact_speed == pytest.approx(2 * v, abs=drive)  # the tiny drive slowed them a little
    assert (e.x, e.y) == (pytest.approx(10.0, abs=1e-9), pytest.approx(10.5, abs=1e-9))
    assert e.peak_penetration == pytest.approx(k * 2 * v * h - gap0, abs=1e-4)
    # both robots stopped: the impulse took all their relative momentum
    assert np.allclose(w.velocities, 0.0, atol=1e-6)


def test_head_on_elastic_impulse_doubles(make_level):
    """Elasticity 1: each robot's momentum is reversed, so the impulse is 2 m v, and they part."""
    v = 3.0
    lv, w = coasting_world(make_level, [robot("a", 7.0), robot("b", 13.0)], **{"physics.elasticity": 1.0})
    w.set_velocities([[v, 0.0], [-v, 0.0]])
    run(w, 20)
    (e,) = w.contacts.episodes()
    assert e.impulse == pytest.approx(2 * v, rel=0.02)
    assert e.impact_speed == pytest.approx(2 * v, rel=1e-5)
    assert e.end_step is not None and e.end_step == e.begin_step  # parted within the step
    assert e.duration == pytest.approx(lv.run.dt / w.substeps, rel=1e-9)
    assert np.allclose(w.velocities, [[-v, 0.0], [v, 0.0]], rtol=1e-6)


# -- a press held for K steps --------------------------------------------------------------------


@pytest.mark.parametrize("K", [1, 7, 285])
def test_press_held_for_k_steps_is_one_episode_of_k_dt(make_level, K):
    """A robot 0.01 from the right wall moves into it at 1 u/s (so it touches in the first substep
    of step 1), its drive presses it there for K steps, and in step K+1 it is sent away fast enough
    to part in that step's first substep: one episode, steps 1 to K+1, lasting exactly K dt. Its
    impulse is the momentum it brought plus the drive's full push in every substep it was held: the
    joint's share in step 1, which it began untouched, and the whole drive force once it touches as
    a step begins (pfarena.physics: the drive leads no robot in contact)."""
    lv = make_level(robots=[robot("r1", 20.0 - 0.2 - 0.01)], obstacles=[])
    w = P.World(lv)
    w.set_velocities([[1.0, 0.0]])
    run(w, K, np.array([[1.0, 0.0]]))
    w.set_velocities([[-5.0, 0.0]])
    w.step(np.array([[-5.0, 0.0]]))
    run(w, 3, np.array([[-5.0, 0.0]]))
    eps = w.contacts.episodes()
    assert len(eps) == 1
    e = eps[0]
    assert (e.kind, e.a, e.b, e.begin_step, e.end_step) == ("robot-wall", 0, 1, 1, K + 1)
    assert e.duration == pytest.approx(K * lv.run.dt, rel=1e-9)
    assert e.impact_speed == pytest.approx(1.0, rel=1e-9)
    assert e.impulse == pytest.approx(1.0 * 1.0 + (w.joint_force + w.drive_force * (K - 1)) * lv.run.dt, rel=1e-6)
    assert e.x == pytest.approx(20.0, abs=0.02) and e.y == pytest.approx(10.0, abs=1e-9)
    assert 0.0 < e.peak_penetration < P.TUNNEL_FRACTION * 0.2


# -- resting against a wall ----------------------------------------------------------------------


def test_robot_resting_against_a_wall_is_one_open_episode(make_level):
    """A robot coasts into the left wall (inelastic) and then rests against it: one episode, still
    open when the run ends, lasting from the touch to the end, with the impulse that stopped it."""
    v = 2.0
    lv, w = coasting_world(make_level, [robot("r1", 1.0)])
    w.set_velocities([[-v, 0.0]])
    steps = 60
    run(w, steps)
    eps = w.contacts.episodes()
    assert len(eps) == 1
    e = eps[0]
    assert (e.kind, e.b, e.end_step) == ("robot-wall", 0, None)
    t_touch = (1.0 - 0.2) / v
    h = lv.run.dt / w.substeps
    assert t_touch <= e.begin_time <= t_touch + h + 1e-12
    assert e.end_time == pytest.approx(steps * lv.run.dt, rel=1e-12)
    assert e.impulse == pytest.approx(v, rel=0.02)
    assert e.x == pytest.approx(0.0, abs=0.02)
    assert 0.2 - 0.05 < w.positions[0, 0] <= 0.2 + 1e-9  # resting against the wall, barely overlapping
    assert w.contacts.touching == 1


# -- bouncing ------------------------------------------------------------------------------------


def test_bounces_are_counted_one_episode_each(make_level):
    """A robot at 5 u/s between the left and right walls, elasticity 1: it hits a wall every
    (20 - 2r) / v seconds, first at (20 - r - x0) / v. Each hit is one short episode, with impact
    speed v and impulse 2 m v, the walls alternating. (A hit is found up to a substep late, the
    robot then a little inside the wall, which delays each later hit by up to two substeps.)"""
    v, r, x0, steps = 5.0, 0.2, 10.0, 200
    lv, w = coasting_world(make_level, [robot("r1", x0)], **{"physics.elasticity": 1.0})
    w.set_velocities([[v, 0.0]])
    run(w, steps)
    first, period, T = (20.0 - r - x0) / v, (20.0 - 2 * r) / v, steps * lv.run.dt
    expected = int((T - first) // period) + 1
    eps = w.contacts.episodes()
    assert len(eps) == expected == 5
    assert [e.b for e in eps] == [1, 0, 1, 0, 1]
    h = lv.run.dt / w.substeps
    for j, e in enumerate(eps):
        assert e.kind == "robot-wall" and e.end_step is not None
        assert first + j * period <= e.begin_time <= first + j * period + (2 * j + 1) * h + 1e-9
        assert e.duration <= 2 * h + 1e-12
        assert e.impact_speed == pytest.approx(v, rel=1e-4)
        assert e.impulse == pytest.approx(2 * v, rel=0.02)


# -- a crowd pushed into an obstacle (through the Simulation) ------------------------------------


def crowd(make_level):
    """Eight robots pulled hard at a goal behind a post, with the paper's literal controller and no
    obstacle or robot repulsion: they pile into the post and each other."""
    robots = [robot(f"r{k}", 3.0 + 0.5 * (k % 4), 9.0 + 0.6 * (k // 4)) for k in range(8)]
    return make_level({**PAPER_LITERAL, "field.alpha": 10.0, "field.obstacle_amplitude": 0.0,
                       "field.robot_amplitude_factor": 0.0, "controller.max_step": 0.48},
                      robots=robots, obstacles=[{"id": "post", "x": 10.0, "y": 9.3, "radius": 1.0}],
                      goals=[{"id": "goal", "x": 17.0, "y": 9.3}])


def test_every_impact_above_0_1_has_an_impulse(make_level):
    sim = Simulation(crowd(make_level))
    for _ in sim.run(120):
        pass
    book = sim.contacts
    speed, imp, kind = book.column("impact_speed"), book.column("impulse"), book.column("kind")
    assert book.count >= 8 and {0, 1} <= set(kind.tolist())  # robot-robot and robot-post episodes
    assert np.isfinite(speed).all()
    hard = speed > 0.1
    assert hard.sum() >= 8
    assert (imp[hard] > 0).all(), imp[hard]


def test_metrics_and_events_agree_with_the_episodes(make_level):
    sim = Simulation(crowd(make_level))
    begins, ends = [], []
    for snap in sim.run(120):
        begins += [e for e in snap.events if e.kind == "contact"]
        ends += [e for e in snap.events if e.kind == "separate"]
        assert len(snap.contact_points) == len(snap.contact_new)
        assert snap.contact_new.sum() == sum(e.kind == "contact" for e in snap.events)
    eps = sim.contacts.episodes()
    m = sim.metrics()
    assert len(begins) == len(eps) == m["totals"]["contacts"]
    assert len(ends) == sum(e.end_step is not None for e in eps)
    for kind in ("robot-robot", "robot-obstacle", "robot-wall"):
        key = kind.replace("-", "_")
        mine = [e for e in eps if e.kind == kind]
        st = m["contact_episodes"][key]
        assert m["contacts"][key] == st["episodes"] == len(mine)
        assert st["contact_time"] == pytest.approx(sum(e.duration for e in mine), abs=1e-6)
        assert st["max_impulse"] == pytest.approx(max((e.impulse for e in mine), default=0.0), abs=1e-6)
        assert st["worst_penetration"] == pytest.approx(max((e.peak_penetration for e in mine), default=0.0),
                                                        abs=1e-6)
    # both robots of a robot-robot episode count it, and its time, in their own metrics
    ids = sim.robot_ids
    for i, rid in enumerate(ids):
        own = [e for e in eps if e.a == i or (e.kind == "robot-robot" and e.b == i)]
        r = m["robots"][rid]
        assert sum(r["contacts"].values()) == len(own)
        assert r["contact_time"] == pytest.approx(sum(e.duration for e in own), abs=1e-6)
    assert sum(m["robots"][rid]["contacts"]["robot"] for rid in ids) == 2 * m["contacts"]["robot_robot"]


def test_same_seed_same_episodes(make_level):
    def table():
        sim = Simulation(crowd(make_level))
        for _ in sim.run(80):
            pass
        b = sim.contacts
        return {c: b.column(c) for c in ("a", "b", "kind", "begin_step", "end_step", "begin_time", "end_time", "x",
                                         "y", "impact_speed", "peak_penetration", "impulse")}

    one, two = table(), table()
    for k in one:
        assert one[k].tobytes() == two[k].tobytes(), k


# -- the book itself -----------------------------------------------------------------------------


def test_book_ends_only_missing_pairs_and_grows():
    """Many pairs at once: pairs that stay keep their episode, missing ones end, new ones start,
    and the arrays grow past their first capacity."""
    book = ContactBook(n_robots=300, n_obstacles=0)
    lo = np.arange(0, 200, 2)
    hi = lo + 1
    z = np.zeros(len(lo))
    book.observe(lo, hi, np.ones(len(lo)), z, np.zeros((len(lo), 2)), time=0.1, step=1, impacts={})
    keep = slice(0, 50)
    lo2 = np.concatenate([lo[keep], [250]])
    hi2 = np.concatenate([hi[keep], [299]])
    z2 = np.zeros(len(lo2))
    book.observe(lo2[::-1].copy(), hi2[::-1].copy(), np.ones(len(lo2)), z2, np.zeros((len(lo2), 2)), time=0.2, step=2,
                 impacts={})
    assert book.count == 101 and book.touching == 51
    end = book.column("end_step")
    assert (end[:50] == -1).all() and (end[50:100] == 2).all() and end[100] == -1
    assert (book.column("impulse")[:50] == 2.0).all() and (book.column("impulse")[50:100] == 1.0).all()
    assert (book.column("a")[100], book.column("b")[100], book.column("kind")[100]) == (250, 299, 0)


def test_contacts_doctest():
    import doctest

    from pfarena import contacts

    res = doctest.testmod(contacts)
    assert res.attempted >= 3 and res.failed == 0


def test_a_touch_the_drives_part_within_the_substep_is_no_impact(make_level):
    """Two robots 0.02 apart close at 2 u/s each; in that same control step their drives are told to
    go back. The drive's lead (1.4 u/s with max_force 84) leaves them closing at 0.6 u/s each into the
    first substep, and its joints reverse them within it. The shapes overlap at the end of it
    (pymunk moves bodies before it solves), so there is an episode, but the contact needed no
    impulse: its impact speed, the closing speed the contact itself had to stop, is not positive."""
    lv = make_level({"physics.max_force": 84.0}, robots=[robot("a", 9.79), robot("b", 10.21)], obstacles=[])
    w = P.World(lv)
    w.set_velocities([[2.0, 0.0], [-2.0, 0.0]])
    w.step(np.array([[-3.0, 0.0], [3.0, 0.0]]))
    run(w, 2, np.array([[-3.0, 0.0], [3.0, 0.0]]))
    (e,) = w.contacts.episodes()
    assert e.kind == "robot-robot" and e.end_step == 1
    assert e.impulse == 0.0 and e.impact_speed <= 0.0
    assert np.allclose(w.velocities, [[-3.0, 0.0], [3.0, 0.0]])


def test_impacts_above_0_1_have_impulse_in_a_contact_heavy_paper_run(paper_level):
    """paper.json with the paper's literal controller and eq. 17's narrow robot Gaussian: robots
    collide, some touches are parted by the drives (impulse 0), and every episode whose impact
    speed is above 0.1 units/s has a positive impulse."""
    lv = paper_level.with_overrides({**PAPER_LITERAL, "field.robot_sigma_factor": 1 / 16})
    sim = Simulation(lv)
    for _ in sim.run(800):
        pass
    speed, imp = sim.contacts.column("impact_speed"), sim.contacts.column("impulse")
    assert len(speed) >= 50 and np.isfinite(speed).all()
    assert (imp[speed > 0.1] > 0).all()
    assert (speed > 0.1).sum() >= 40 and (imp == 0).any()


def test_episodes_per_robot_follows_every_new_episode(crowd):
    """The kept per-robot episode count (what an environment's contact reward reads every step)
    equals a fresh count after every step of a run full of contacts."""
    from pfarena.level import load_level

    sim = Simulation(load_level(crowd), seed=0)
    book = sim._metrics.book
    seen = set()
    for _ in range(300):
        sim.step()
        kept = book.episodes_per_robot()
        np.testing.assert_array_equal(kept, book.per_robot()[0].sum(axis=1))
        seen.add(int(kept.sum()))
    assert len(seen) > 5  # the count did move during the run
