"""The controller protocol: the field behind it, external commands, the checks before physics."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from pfarena.controller import Controller  # the old import keeps working
from pfarena.controllers import CommandError, ControllerError, FieldController, TeamState, check_command
from pfarena.controllers.loader import ControllerSpecError, make_controller
from pfarena.sense import nearest
from pfarena.sim import Simulation


def digest(sim, steps, drive=None):
    h = hashlib.sha256()
    for _ in range(steps):
        snap = sim.step(drive(sim) if drive else None)
        for a in (snap.positions, snap.velocities, snap.batteries, snap.modes):
            h.update(a.tobytes())
    return h.hexdigest()


class Never:
    def command(self, state):
        raise AssertionError("step(command) must not call the controller")


@pytest.mark.parametrize("over", [{}, {"controller.noise": 0.05, "controller.escape": "random"},
                                  {"controller.noise": 0.05, "controller.escape": "vortex"},
                                  {"controller.noise": 0.05, "controller.escape": "virtual"},
                                  {"controller.mode": "sum", "controller.safety": "none"}], ids=str)
def test_the_field_through_the_protocol_and_from_outside_is_bit_identical(paper_level, over):
    lv = paper_level.with_overrides(over) if over else paper_level
    default = digest(Simulation(lv, seed=4), 400)
    assert digest(Simulation(lv, seed=4, controller=FieldController()), 400) == default
    # the same controller run outside the simulation, its commands given to step(command)
    outside = FieldController(lv, np.random.default_rng(4))
    sim = Simulation(lv, seed=4, controller=Never())
    assert digest(sim, 400, lambda s: outside.command(s.team_state())) == default


def test_the_field_controller_is_still_a_controller_and_a_field():
    assert hasattr(Controller, "gradients")
    fc = FieldController()
    with pytest.raises(RuntimeError, match="not set up"):
        fc.command(None)


def test_check_command_bounds_speed_and_keeps_direction():
    cmd = np.array([[30.0, 40.0], [0.3, 0.4], [-1.0, 0.0]])
    out = check_command(cmd, 3, max_speed=5.0)
    assert np.allclose(out[0], [3.0, 4.0]) and np.array_equal(out[1:], cmd[1:])
    assert cmd[0, 0] == 30.0  # the caller's array is never changed
    assert check_command([[1, 2]], 1, 5.0).dtype == np.float64  # ints are fine


@pytest.mark.parametrize("bad, message", [
    (np.array([[0.0, np.nan], [0.0, 0.0]]), r"robot 'a' has a non-finite velocity \(nan\)"),
    (np.array([[0.0, 0.0], [np.inf, 0.0]]), r"robot 'b' has a non-finite velocity \(inf\)"),
    (np.zeros((3, 2)), r"expected shape \(2, 2\)"),
    (np.zeros(4), r"expected shape \(2, 2\)"),
    (np.zeros((2, 2), dtype=complex), "expected real numbers"),
    (np.zeros((2, 2), dtype=bool), "expected real numbers"),
    ([[0.0, 1.0], [2.0]], "not an array of numbers|expected real numbers"),
    ("fast", "expected real numbers"),
])
def test_check_command_refuses_what_physics_cannot_take(bad, message):
    with pytest.raises(CommandError, match=message):
        check_command(bad, 2, 1.0, robot_ids=("a", "b"))


class Const:
    def __init__(self, v):
        self.v = v

    def command(self, state):
        return np.tile(self.v, (state.n, 1))


def test_a_nan_command_is_a_clear_error_and_nothing_moves(paper_level):
    sim = Simulation(paper_level, controller=Const([np.nan, 0.0]))
    before = sim.positions
    with pytest.raises(CommandError, match="controller Const.command: robot 'r1' has a non-finite velocity"):
        sim.step()
    assert np.array_equal(sim.positions, before) and sim.step_count == 0
    with pytest.raises(CommandError, match=r"step\(command\): .*expected shape \(5, 2\)"):
        sim.step(np.zeros((2, 2)))
    with pytest.raises(CommandError, match="non-finite"):
        sim.step(np.full((5, 2), np.inf))
    sim.step(np.zeros((5, 2)))  # still usable
    assert sim.step_count == 1


def test_a_controller_that_raises_is_named_with_its_error(paper_level):
    class Boom:
        def command(self, state):
            return 1 / 0

    sim = Simulation(paper_level, controller=Boom())
    with pytest.raises(ControllerError, match=r"Boom.command raised at step 1: ZeroDivisionError") as e:
        sim.step()
    assert isinstance(e.value.__cause__, ZeroDivisionError)
    with pytest.raises(TypeError, match="has no command"):
        Simulation(paper_level, controller=object())


def test_external_commands_are_bounded_to_the_top_speed_and_busy_robots_stay(make_level):
    lv = make_level({"controller.safety": "none"})
    sim = Simulation(lv, controller=Const([1e6, 0.0]))
    snap = sim.step()
    top = lv.controller.max_step / lv.run.dt
    assert snap.velocities[0, 0] == pytest.approx(top, rel=1e-6)  # the drive servoed to the bound, not 1e6
    sim.depleted[:] = True
    p = sim.positions
    for _ in range(30):  # a depleted robot's command is replaced by zero: its drive stops it
        sim.step(np.array([[top, 0.0]]))
    assert abs(sim.velocities[0, 0]) < 1e-6 and sim.positions[0, 0] >= p[0, 0]


def test_team_state_is_read_only_and_what_a_controller_needs(paper_level):
    sim = Simulation(paper_level)
    st = sim.team_state()
    assert isinstance(st, TeamState) and st.n == 5 and st.max_speed == pytest.approx(5.0)
    for a in (st.positions, st.batteries, st.to_charger, st.busy, st.stalled, st.task_positions):
        assert not a.flags.writeable
    assert np.array_equal(st.target_positions, sim.place_pos[sim.targets])
    idx, off, dist = st.nearest_robots(2)
    assert idx.shape == (5, 2) and not np.any(idx == np.arange(5)[:, None])
    assert np.allclose(np.hypot(off[..., 0], off[..., 1]), dist)


def test_the_brake_is_opt_in_for_other_controllers(make_level):
    lv = make_level(obstacles=[{"id": "o", "x": 8.0, "y": 10.0, "radius": 0.5}],
                    **{"robots": [{"id": "r1", "x": 5.0, "y": 10.0, "radius": 0.2, "battery": 100}]})
    top = lv.controller.max_step / lv.run.dt

    def contacts(brake):
        sim = Simulation(lv, controller=Const([top, 0.0]), brake=brake)
        for _ in range(60):
            sim.step()
        return sim.metrics()["totals"]["contacts"], sim.positions[0, 0]

    n_plain, _ = contacts(False)
    n_brake, x = contacts(True)
    assert n_plain >= 1 and n_brake == 0
    assert 8.0 - 0.5 - 0.2 - x < 0.3  # it got close, and stopped short of the obstacle


def test_nearest_dense_and_tree_agree_with_brute_force():
    rng = np.random.default_rng(0)
    for n, m in ((30, 20), (300, 100)):  # dense matrix, then KD-tree
        p, q = rng.uniform(0, 50, (n, 2)), rng.uniform(0, 50, (m, 2))
        for others, excl in ((q, False), (None, True)):
            o = p if others is None else others
            d = np.hypot(*(o[None] - p[:, None]).transpose(2, 0, 1))
            if excl:
                np.fill_diagonal(d, np.inf)
            idx, off, dist = nearest(p, 5, others, exclude_self=excl)
            assert np.allclose(dist, np.sort(d, axis=1)[:, :5])
            assert np.allclose(off, o[idx] - p[:, None])
    pts = np.repeat(np.random.default_rng(1).uniform(0, 9, (20, 2)), 3, axis=0)  # triples of coincident points
    idx, off, dist = nearest(pts, 4, exclude_self=True)  # the KD-tree path (60 x 60 > DENSE_LIMIT)
    assert not np.any(idx == np.arange(60)[:, None]) and (dist[:, :2] == 0).all() and (dist[:, 2:] > 0).all()
    idx, off, dist = nearest(np.zeros((2, 2)), 3, exclude_self=True)  # fewer neighbours than asked
    assert idx.tolist() == [[1, -1, -1], [0, -1, -1]] and np.isinf(dist[:, 1:]).all() and not off[:, 1:].any()


def test_the_loader_finds_classes_in_files_and_modules(tmp_path, paper_level):
    f = tmp_path / "ctrl.py"
    f.write_text("import numpy as np\nclass WithLevel:\n    def __init__(self, level):\n        self.n = len(level.robots)\n"
                 "    def command(self, state):\n        return np.zeros((self.n, 2))\n"
                 "class Bare:\n    def command(self, state):\n        return np.zeros((state.n, 2))\n"
                 "class NoCommand:\n    pass\n")
    assert make_controller(f"{f}:WithLevel", paper_level).n == 5
    assert isinstance(make_controller(f"{f}:Bare", paper_level).command(Simulation(paper_level).team_state()),
                      np.ndarray)
    assert isinstance(make_controller("pfarena.controllers.field:FieldController", paper_level), FieldController)
    with pytest.raises(ControllerSpecError, match="has no 'Bar' \\(did you mean 'Bare'\\?\\)"):
        make_controller(f"{f}:Bar", paper_level)
    with pytest.raises(ControllerSpecError, match="no command"):
        make_controller(f"{f}:NoCommand", paper_level)
    with pytest.raises(ControllerSpecError, match="no such file"):
        make_controller(f"{tmp_path}/nope.py:X", paper_level)
    with pytest.raises(ControllerSpecError, match="no module named 'nope_mod'"):
        make_controller("nope_mod:X", paper_level)
    with pytest.raises(ControllerSpecError, match="expected MODULE:CLASS"):
        make_controller(str(f), paper_level)
    (tmp_path / "broken.py").write_text("import numpy as np\nraise ValueError('no config')\n")
    with pytest.raises(ControllerError, match="importing .*broken.py failed: ValueError: no config"):
        make_controller(f"{tmp_path}/broken.py:X", paper_level)



def test_a_field_controller_reused_for_a_new_run_starts_afresh():
    """One FieldController commanding two runs in turn (an environment's reset): the second run
    is the run a fresh controller makes, bit for bit; escapes and smoothing do not carry over."""
    from pfarena.controllers import FieldController
    from pfarena.generate import random_level

    lv = random_level(20, 40, 0)

    def run(fc, steps=300):
        sim = Simulation(lv)
        for _ in range(steps):
            sim.step(fc.command(sim.team_state()))
        return sim.positions

    reused = FieldController(lv, np.random.default_rng(0))
    run(reused)
    assert reused.escape.started > 0  # the first run left escape state behind
    reused.rng = reused.escape.rng = np.random.default_rng(0)  # the generator as a fresh one's
    again = run(reused)
    fresh = run(FieldController(lv, np.random.default_rng(0)))
    assert np.array_equal(again, fresh)
