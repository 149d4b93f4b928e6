"""Physics (pfarena.physics): no tunnelling, real contacts, force-driven motion, substeps."""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch as pb
import pytest

from pfarena import physics as P
from pfarena.level import PAPER_LITERAL
from pfarena.sim import Simulation

THIN = {"id": "thin", "x": 10.0, "y": 10.0, "radius": 0.05}


def hard(make_level, max_step, robots=None, obstacles=(THIN,), top=None, **extra):
    """A level whose robot(s) can be driven at ``max_step`` units per control step with an
    effectively unlimited actuator (max_force 1e9)."""
    robots = robots or [{"id": "r1", "x": 2.0, "y": 10.0, "radius": 0.1, "battery": 100}]
    return make_level({"controller.max_step": max_step, "physics.max_force": 1e9, **extra},
                      robots=robots, obstacles=list(obstacles), **(top or {}))


# -- substeps -------------------------------------------------------------------------------------


@pytest.mark.parametrize("max_step,r_robot,r_obs", [(0.5, 0.2, 1.0), (5.0, 0.1, 0.05), (20.0, 0.1, 0.05),
                                                    (20.0, 0.1, 1.0), (0.5, 0.05, 1.0), (0.01, 0.2, 1.0)])
def test_safe_substeps_bound_travel_per_substep(make_level, max_step, r_robot, r_obs):
    lv = hard(make_level, max_step, [{"id": "r1", "x": 2.0, "y": 10.0, "radius": r_robot, "battery": 100}],
              [dict(THIN, radius=r_obs)])
    n = P.safe_substeps(lv)
    r_min = min(r_robot, r_obs, P.WALL_RADIUS)
    assert max_step / n <= P.TUNNEL_FRACTION * r_min * (1 + 1e-12)
    # ... and it is the smallest such count (no needless cost).
    assert n == 1 or max_step / (n - 1) > P.TUNNEL_FRACTION * r_min
    assert P.World(lv).substeps == n


def test_substeps_grow_with_max_step_over_r_min(make_level):
    counts = [P.safe_substeps(hard(make_level, ms)) for ms in (0.5, 1.0, 5.0, 20.0)]
    assert counts == sorted(counts) and counts[0] < counts[-1]
    assert counts[-1] == math.ceil(20.0 / (P.TUNNEL_FRACTION * 0.05))
    thinner = P.safe_substeps(hard(make_level, 5.0, obstacles=[dict(THIN, radius=0.025)]))
    assert thinner == 2 * counts[2]


def test_physics_substeps_may_raise_but_not_lower(make_level):
    safe = P.safe_substeps(hard(make_level, 5.0))
    assert P.safe_substeps(hard(make_level, 5.0, **{"physics.substeps": 1})) == safe
    assert P.safe_substeps(hard(make_level, 5.0, **{"physics.substeps": safe + 7})) == safe + 7


# -- no tunnelling --------------------------------------------------------------------------------


@pytest.mark.parametrize("max_step", [5.0, 20.0])
@pytest.mark.parametrize("r_obs", [0.05, 0.1])
@pytest.mark.parametrize("x0", [2.0, 2.0137])
def test_no_tunnelling_through_thin_obstacle(make_level, max_step, r_obs, x0):
    lv = hard(make_level, max_step, [{"id": "r1", "x": x0, "y": 10.0, "radius": 0.1, "battery": 100}],
              obstacles=[dict(THIN, radius=r_obs)])
    w = P.World(lv)
    # Contacts are found at the end of a substep, so a body can sink in by at most its travel per
    # substep (<= TUNNEL_FRACTION * r_min) before the solver pushes it out.
    sink = P.TUNNEL_FRACTION * min(0.1, r_obs)
    touch = 10.0 - (0.1 + r_obs)
    v = np.array([[max_step / lv.run.dt, 0.0]])  # head-on at the obstacle, every step
    for _ in range(8):
        w.step(v)
        x, y = w.positions[0]
        assert x <= touch + sink + 1e-9  # never past, nor deep inside, the obstacle
        assert y == 10.0
    assert x >= touch - 1e-6  # ... and it did get there: it is held against it
    # Exactly one episode, robot 0 against obstacle 0, still open: the drive holds it there. Its
    # impulse is the robot's momentum (elasticity 0, mass 1) plus the drive's full push in every
    # substep since it began: the joint's share (joint_force * h) in the step it began in, the
    # whole drive_force * h once it touches as a step begins (the drive leads no robot in contact).
    eps = w.contacts.episodes()
    assert [(e.kind, e.a, e.b, e.end_step) for e in eps] == [("robot-obstacle", 0, 0, None)]
    n = w.substeps
    h = lv.run.dt / n
    held = round(eps[0].duration / h) + 1  # substeps in contact, the first included
    first = n - round((eps[0].begin_time - (eps[0].begin_step - 1) * lv.run.dt) / h) + 1
    first = min(first, held)  # substeps of the first step in contact
    push = first * w.joint_force * h + (held - first) * w.drive_force * h
    assert eps[0].impulse == pytest.approx(lv.physics.robot_mass * max_step / lv.run.dt + push, rel=1e-6)
    assert eps[0].impact_speed == pytest.approx(max_step / lv.run.dt, rel=1e-9)


def test_without_substeps_the_same_drive_tunnels(make_level, monkeypatch):
    """Control for the test above: with one substep pymunk lets the robot jump through."""
    monkeypatch.setattr(P, "safe_substeps", lambda level: 1)
    monkeypatch.setattr(P.World, "substeps_for", lambda self, v: 1)
    w = P.World(hard(make_level, 20.0))
    for _ in range(3):
        w.step(np.array([[200.0, 0.0]]))
    assert w.positions[0, 0] > 10.0


@pytest.mark.parametrize("max_step", [5.0, 20.0])
@pytest.mark.parametrize("direction,wall", [((1, 0), 1), ((-1, 0), 0), ((0, 1), 3), ((0, -1), 2), ((1, 1), None)])
def test_no_tunnelling_through_walls(make_level, max_step, direction, wall):
    lv = hard(make_level, max_step, [{"id": "r1", "x": 10.0, "y": 12.0, "radius": 0.1, "battery": 100}], obstacles=())
    w = P.World(lv)
    d = np.array(direction, float) / np.linalg.norm(direction)
    for _ in range(6):
        w.step((max_step / lv.run.dt) * d[None])
        p = w.positions[0]
        # The centre stays inside the world and the disc overlaps a wall by less than half its
        # radius (pymunk tolerates a small penetration, its collision slop).
        assert np.all(p >= 0.05) and np.all(p <= 20.0 - 0.05), p
    contacts = w.contacts.episodes()
    kinds = {c.kind for c in contacts}
    assert kinds == {"robot-wall"}
    walls = sorted(c.b for c in contacts)
    assert walls == ([wall] if wall is not None else [1, 3])
    if wall is not None:
        axis = 0 if direction[0] else 1
        edge = 20.0 - 0.1 if direction[axis] > 0 else 0.1
        assert p[axis] == pytest.approx(edge, abs=P.TUNNEL_FRACTION * 0.1)


def test_robot_robot_contact_is_recorded(make_level):
    robots = [{"id": "a", "x": 6.0, "y": 10.0, "radius": 0.2, "battery": 100},
              {"id": "b", "x": 14.0, "y": 10.0, "radius": 0.2, "battery": 100}]
    lv = hard(make_level, 5.0, robots, obstacles=())
    w = P.World(lv)
    for _ in range(4):
        w.step(np.array([[50.0, 0.0], [-50.0, 0.0]]))
        pa, pb_ = w.positions
        # Never through each other. Two bodies closing head-on travel up to 2*TUNNEL_FRACTION*r_min
        # relative to each other per substep, which bounds how far they sink in before the contact.
        assert pb_[0] - pa[0] >= 0.4 - 2 * P.TUNNEL_FRACTION * 0.2 - 1e-9
    contacts = w.contacts.episodes()
    assert [(c.kind, c.a, c.b) for c in contacts] == [("robot-robot", 0, 1)]
    assert contacts[0].impulse > 0


def test_sim_records_contacts_as_events_and_metrics(make_level):
    """Through the Simulation: a robot pulled hard (alpha large, no obstacle repulsion) at a thin
    obstacle between it and its goal is stopped by it; the contact is an event and in metrics."""
    lv = hard(make_level, 20.0, **{**PAPER_LITERAL, "field.alpha": 10.0, "field.obstacle_amplitude": 0.0})
    sim = Simulation(lv)
    events = [e for s in sim.run(10) for e in s.events if e.kind == "contact"]
    assert sim.positions[0, 0] < 10.0
    assert [(e.robot, e.other, e.detail) for e in events] == [("r1", "thin", "robot-obstacle")]
    m = sim.metrics()
    assert m["contacts"]["robot_obstacle"] == 1
    assert m["robots"]["r1"]["contacts"] == {"robot": 0, "obstacle": 1, "wall": 0}


def test_sim_wall_contact_event(make_level):
    # The robot is pulled at 20 units/step toward a goal 0.05 from the right wall: it overshoots.
    lv = hard(make_level, 20.0, obstacles=(), top={"goals": [{"id": "goal", "x": 19.95, "y": 10.0}]},
              **{**PAPER_LITERAL, "field.alpha": 10.0})
    sim = Simulation(lv)
    events = [e for s in sim.run(5) for e in s.events if e.kind == "contact"]
    assert ("r1", "wall-right", "robot-wall") in [(e.robot, e.other, e.detail) for e in events]
    assert 0.0 < sim.positions[0, 0] <= 20.0 - 0.1 + 0.05
    assert sim.metrics()["robots"]["r1"]["contacts"]["wall"] >= 1


# -- motion comes from forces ---------------------------------------------------------------------


def test_unclipped_drive_obeys_the_commanded_velocity(make_level):
    """Dead-beat drive: after a control step the velocity is the command, and the step's travel is
    exactly command * dt: pymunk moves a substep's positions before it solves its joints, and the
    drive's lead gives the robot the command before the first one. (At 10 or 20 substeps the same
    level's drive needs more than the lead's share for these changes of command, and its travel is
    that of a ramp at the force limit: the test below.)"""
    lv = make_level({"physics.max_force": 1e9}, obstacles=[],
                    robots=[{"id": "r1", "x": 5.0, "y": 5.0, "radius": 0.2, "battery": 100}])
    w = P.World(lv)
    dt = lv.run.dt
    for v in ([3.0, 1.0], [3.0, 1.0], [-2.0, 4.0], [0.0, 0.0], [0.5, -0.5]):
        v = np.array([v])
        p0 = w.positions
        w.step(v)
        np.testing.assert_allclose(w.velocities, v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(w.positions - p0, dt * v, rtol=0, atol=1e-12)


def test_a_step_at_the_force_limit_travels_as_in_continuous_time(make_level):
    """A robot accelerating at its drive's limit for a whole step gains F dt / m and travels
    v_old dt + F dt^2 / (2 m), exactly, for every substep count (the drive's n + 1 equal parts)."""
    fmax, mass = 4.0, 2.0
    for substeps in (0, 10, 20, 37):
        lv = make_level({"physics.max_force": fmax, "physics.robot_mass": mass, "physics.substeps": substeps},
                        obstacles=[], robots=[{"id": "r1", "x": 5.0, "y": 5.0, "radius": 0.2, "battery": 100}])
        w = P.World(lv)
        dt, a = lv.run.dt, fmax / mass
        for k in range(3):
            p0, v0 = w.positions[0, 0], w.velocities[0, 0]
            w.step(np.array([[5.0, 0.0]]))
            assert w.velocities[0, 0] == pytest.approx(v0 + a * dt, rel=1e-9)
            assert w.positions[0, 0] - p0 == pytest.approx(v0 * dt + 0.5 * a * dt * dt, rel=1e-9)


def test_clipped_drive_accelerates_by_force_over_mass(make_level):
    """With a weak actuator the drive pushes with max_force in every substep: the velocity grows
    by max_force*dt/m per control step, for any substep count (the robot accelerates, it is not
    teleported)."""
    fmax, mass = 4.0, 2.0
    for substeps in (0, 10, 37):
        lv = make_level({"physics.max_force": fmax, "physics.robot_mass": mass, "physics.substeps": substeps},
                        obstacles=[], robots=[{"id": "r1", "x": 5.0, "y": 5.0, "radius": 0.2, "battery": 100}])
        w = P.World(lv)
        target = np.array([[5.0, 0.0]])
        speeds = []
        for _ in range(4):
            w.step(target)
            speeds.append(w.velocities[0, 0])
            assert w.velocities[0, 1] == 0.0
        np.testing.assert_allclose(np.diff([0.0, *speeds]), fmax * lv.run.dt / mass, rtol=1e-9)


def test_free_robot_speed_is_force_over_mass_times_time(make_level):
    """From rest, mass 2 and max_force 1: after 2 s the speed is (max_force/mass) * t = 1."""
    lv = make_level({"physics.max_force": 1.0, "physics.robot_mass": 2.0}, obstacles=[],
                    robots=[{"id": "r1", "x": 2.0, "y": 10.0, "radius": 0.2, "battery": 100}])
    w = P.World(lv)
    steps = round(2.0 / lv.run.dt)
    for _ in range(steps):
        w.step(np.array([[5.0, 0.0]]))
    speed = float(np.hypot(*w.velocities[0]))
    assert 0.8 * 1.0 <= speed <= 1.15 * 1.0


def test_momentum_carries_over_and_the_drive_brakes_at_max_force(make_level):
    """A coasting robot commanded to stop slows by max_force*dt/m per step: momentum is kept."""
    lv = make_level({"physics.max_force": 2.0, "physics.robot_mass": 1.0}, obstacles=[],
                    robots=[{"id": "r1", "x": 2.0, "y": 10.0, "radius": 0.2, "battery": 100}])
    w = P.World(lv)
    for _ in range(10):
        w.step(np.array([[5.0, 0.0]]))
    v0 = w.velocities[0, 0]
    assert v0 == pytest.approx(2.0, rel=1e-9)
    w.step(np.zeros((1, 2)))
    assert w.velocities[0, 0] == pytest.approx(v0 - 2.0 * lv.run.dt, rel=1e-9)


def test_a_robot_resists_a_push_up_to_its_max_force(make_level):
    """Robot b is told to stand still; robot a, touching it, is told to drive into it. With equal
    actuators the forces balance: after the first touch the pair does not accelerate at all (it
    keeps only the momentum of a's first substep). With a's actuator 4x stronger, b is shoved
    along at a's commanded speed."""
    def push(f_a_over_f_b):
        robots = [{"id": "a", "x": 9.6, "y": 10.0, "radius": 0.2, "battery": 100},
                  {"id": "b", "x": 10.0, "y": 10.0, "radius": 0.2, "battery": 100}]
        lv = make_level({"physics.max_force": 5.0}, robots=robots, obstacles=[])
        w = P.World(lv)
        w.set_drive_force(0, 5.0 * f_a_over_f_b)
        speeds = []
        for _ in range(20):
            w.step(np.array([[5.0, 0.0], [0.0, 0.0]]))
            speeds.append(w.velocities[1, 0])
        return speeds
    balanced = push(1.0)
    assert balanced[0] < 0.1
    np.testing.assert_allclose(balanced, balanced[0], rtol=0, atol=1e-9)
    assert push(4.0)[-1] == pytest.approx(5.0, rel=1e-6)


def test_robot_states_are_never_written_after_creation(make_level, monkeypatch):
    """The drive writes only the control bodies and the lead: the one bulk write per step hands the
    robots back exactly the positions pymunk gave (no teleport) and their velocities changed by at
    most the lead (toward the command), and nothing sets a body's position or velocity one by one."""
    lv = make_level({"physics.max_force": 1e9},
                    robots=[{"id": "r1", "x": 5.0, "y": 5.0, "radius": 0.2, "battery": 100},
                            {"id": "r2", "x": 8.0, "y": 5.0, "radius": 0.2, "battery": 100}])
    w = P.World(lv)
    writes = []
    for name in ("position", "velocity"):
        prop = pymunk.Body.__dict__[name]

        def setter(body, value, _name=name, _prop=prop):
            writes.append(_name)
            _prop.fset(body, value)

        monkeypatch.setattr(pymunk.Body, name, property(prop.fget, setter))
    real_set = pb.set_space_bodies

    def spy(space, flags, buf):
        before = [(tuple(b.position), np.array(b.velocity)) for b in w.bodies]
        real_set(space, flags, buf)
        assert [tuple(b.position) for b in w.bodies] == [p for p, _ in before]
        for b, (_, v) in zip(w.bodies, before):
            assert np.hypot(*(np.array(b.velocity) - v)) <= w.lead_dv * (1 + 1e-12)

    monkeypatch.setattr(P.pb, "set_space_bodies", spy)
    for _ in range(5):
        w.step(np.array([[1.0, 2.0], [-1.0, 0.5]]))
    assert writes == []


@pytest.mark.parametrize("numba", [True, False], ids=["compiled", "numpy"])
def test_a_nan_velocity_is_refused_before_it_reaches_pymunk(make_level, monkeypatch, numba):
    """``World.step`` with a NaN in the command (a caller that skipped Simulation's check) raises
    one clear ValueError, compiled kernels or not, and the space is left as it was."""
    lv = make_level(robots=[{"id": "r1", "x": 5.0, "y": 5.0, "radius": 0.2, "battery": 100},
                            {"id": "r2", "x": 8.0, "y": 5.0, "radius": 0.2, "battery": 100}])
    if not numba:
        monkeypatch.setattr(P.kernels, "kernel", lambda name: None)
    w = P.World(lv)
    w.step(np.array([[1.0, 0.0], [0.0, 1.0]]))
    before = w.positions
    for bad in ([[np.nan, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, np.nan]]):
        with pytest.raises(ValueError, match="must be finite"):
            w.step(np.array(bad))
        np.testing.assert_array_equal(w.positions, before)
        assert all(math.isfinite(c) for b in w.space.bodies for c in b.velocity)  # nothing written


# -- displacement per control step ----------------------------------------------------------------


def test_displacement_per_step_at_most_max_step_on_paper(paper_level):
    sim = Simulation(paper_level)
    prev = sim.positions
    worst = 0.0
    contacts = 0
    for snap in sim.run(1500):
        step = np.linalg.norm(snap.positions - prev, axis=1)
        worst = max(worst, step.max())
        assert step.max() <= paper_level.controller.max_step + 1e-9, (snap.step, step)
        contacts += sum(e.kind == "contact" for e in snap.events)
        prev = snap.positions
    assert contacts == 0  # a contact-free run: the bound is the controller's, not a wall's
    assert worst > 0.99 * paper_level.controller.max_step  # the bound is actually reached


def test_bare_c_steps_are_bare_steps_without_the_wrapper():
    """The bench's batch ceiling times chipmunk's own step; it must be the same physics."""
    from pathlib import Path

    from pfarena.level import load_level

    level = load_level(Path(__file__).resolve().parents[1] / "levels" / "paper.json")
    a, b = Simulation(level), Simulation(level)
    for _ in range(40):
        a.step()
        b.step()
    a.world.bare_steps(30)
    b.world.bare_steps(1)
    b.world.bare_c_steps(29)
    pa = np.array([tuple(x.position) for x in a.world.space.bodies])
    pb = np.array([tuple(x.position) for x in b.world.space.bodies])
    assert len(pa) and np.array_equal(pa, pb)
    assert not np.array_equal(pa, np.array([tuple(x.position) for x in Simulation(level).world.space.bodies]))
