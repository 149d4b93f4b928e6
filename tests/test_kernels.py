"""The compiled grid kernels give the numpy versions' answers bit for bit (pfarena.kernels)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pfarena import kernels
from pfarena.generate import random_level
from pfarena.navgrid import NavGrid

pytestmark = pytest.mark.skipif(not kernels.enabled(), reason="numba is not installed")


@pytest.fixture()
def numpy_only(monkeypatch):
    """Within the test, the numpy versions run instead of the kernels."""

    def use_numpy():
        monkeypatch.setattr(kernels, "kernel", lambda name: None)

    return use_numpy


def _segments(grid: NavGrid, rng, k: int):
    w, h = grid.nx * grid.h, grid.ny * grid.h
    a = rng.uniform(-1.0, 1.0, (k, 2)) * [w + 2, h + 2] * 0.6 + [w / 2, h / 2]
    b = rng.uniform(-1.0, 1.0, (k, 2)) * [w + 2, h + 2] * 0.6 + [w / 2, h / 2]
    b[: k // 5] = a[: k // 5] + rng.normal(0.0, 0.4, (k // 5, 2))  # short ones, around `skip`
    b[k // 5: k // 4] = a[k // 5: k // 4]  # zero length
    return a, b


def _scene(seed: int, k: int):
    """A random level's grid, ``k`` points around it (as :func:`_segments`) and a place per point."""
    lv = random_level(30, 25, seed)
    grid = NavGrid(lv)
    rng = np.random.default_rng(seed)
    p, _ = _segments(grid, rng, k)
    places = np.array([[q.x, q.y] for q in (*lv.homes, *lv.goals, *lv.chargers)])
    return grid, rng, p, places, places[rng.integers(0, len(places), len(p))]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_line_blocked_matches_numpy(seed, numpy_only):
    lv = random_level(30, 25, seed)
    grid = NavGrid(lv)
    rng = np.random.default_rng(seed)
    a, b = _segments(grid, rng, 20_000)
    fast = grid.line_blocked(a, b)
    skip_fast = grid.line_blocked(a, b, skip=0.0)
    numpy_only()
    slow = grid.line_blocked(a, b)
    assert 0.2 < slow.mean() < 0.9  # both answers occur
    np.testing.assert_array_equal(fast, slow)
    np.testing.assert_array_equal(skip_fast, grid.line_blocked(a, b, skip=0.0))


@pytest.mark.parametrize("seed", [0, 3])
def test_downhill_matches_numpy(seed, numpy_only):
    grid, _, p, _, t = _scene(seed, 5_000)
    fast = grid.downhill(p, t)
    numpy_only()
    slow = grid.downhill(p, t)
    assert np.count_nonzero(np.any(slow != 0.0, axis=1)) > len(p) // 2
    assert fast.tobytes() == slow.tobytes()


_RUN = """
import hashlib, json, sys
import numpy as np
from pfarena.generate import random_level
from pfarena.level import load_level
from pfarena.sim import Simulation
lv = load_level(sys.argv[1]) if sys.argv[1].endswith(".json") else random_level(*map(int, sys.argv[1].split("x")), 1)
sim = Simulation(lv, seed=0)
h = hashlib.sha256()
for _ in range(int(sys.argv[2])):
    s = sim.step()
    h.update(np.ascontiguousarray(s.positions).tobytes())
m = sim.metrics()
print(json.dumps({"hash": h.hexdigest(), "trips": m["totals"]["trips"]}))
"""


@pytest.mark.parametrize("level, steps", [("levels/paper.json", 600), ("20x40", 400), ("200x40", 200)])
def test_runs_are_the_same_without_numba(level, steps):
    """A whole run, its every position bit for bit, with the kernels and with numpy alone."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = []
    for flag in ("1", "0"):
        env = dict(os.environ, PFARENA_NUMBA=flag)
        r = subprocess.run([sys.executable, "-c", _RUN, level, str(steps)], cwd=root, env=env,
                           capture_output=True, text=True, check=True)
        out.append(json.loads(r.stdout))
    assert out[0] == out[1]


def test_switch_off(monkeypatch):
    monkeypatch.setattr(kernels, "_state", {})
    monkeypatch.setenv("PFARENA_NUMBA", "0")
    assert not kernels.enabled()
    assert kernels.kernel("line_blocked") is None


@pytest.mark.parametrize("seed", [0, 4])
def test_guide_points_match_numpy(seed, numpy_only):
    grid, rng, p, _, t = _scene(seed, 5_000)
    rows = np.sort(rng.choice(len(p), len(p) * 3 // 4, replace=False))
    base = rng.normal(size=(len(p), 2))
    fast, slow = base.copy(), base.copy()
    n_fast = grid.guide_points(p, t, rows, fast)
    numpy_only()
    n_slow = grid.guide_points(p, t, rows, slow)
    assert n_fast == n_slow > len(p) // 3
    assert fast.tobytes() == slow.tobytes()


@pytest.mark.parametrize("overrides", [
    {},
    {"field.obstacle_form": "centre"},
    {"field.target_zone": 0.0, "controller.keep_right": 0.0},
    {"controller.safety": "none", "field.robot_amplitude_factor": 0.0},
    {"field.wall_factor": 0.0, "field.obstacle_sigma": 0.4},
])
@pytest.mark.parametrize("size", [(1, 0), (6, 3), (20, 40)])
def test_small_team_field_matches_numpy(overrides, size):
    """The compiled matrix field (gradient, repulsion, the brake's speeds and the braked velocity)
    against the numpy one, robots anywhere (inside obstacles and walls too)."""
    from pfarena.controller import Controller

    lv = random_level(*size, seed=len(overrides)).with_overrides(overrides)
    rng = np.random.default_rng(7)
    ctrl = Controller(lv, accel=3.0)
    n = len(lv.robots)
    for trial in range(4):
        p = rng.uniform(-0.5, [lv.width + 0.5, lv.height + 0.5], (n, 2))
        if trial == 1 and len(lv.obstacles):  # right on obstacle centres, and two robots on one point
            p[0] = (lv.obstacles[0].x, lv.obstacles[0].y)
            if n > 2:
                p[2] = p[1]
        att = rng.uniform(0, lv.width, (n, 2, 2))
        k, w = rng.uniform(0, 1, (n, 2)), rng.uniform(0, 2, (n, 2))
        v = rng.normal(0.0, 4.0, (n, 2))
        assert ctrl._gradients_matrix(p, att, k, w, att[:, 0]) is not None and ctrl._kernels is not None
        fast = [a.copy() for a in ctrl.gradients(p, att, k, w)]
        fast_v = ctrl.safe_velocity(v).copy()
        fast_allowed = None if ctrl._matrix is None else ctrl._matrix.copy()
        kept, ctrl._kernels = ctrl._kernels, None
        slow = ctrl.gradients(p, att, k, w)
        slow_v = ctrl.safe_velocity(v)
        for a, b in zip(fast, slow):
            assert a.tobytes() == b.tobytes()
        assert fast_v.tobytes() == slow_v.tobytes()
        if fast_allowed is not None:
            assert fast_allowed.tobytes() == ctrl._matrix.tobytes()
        ctrl._kernels = kept


@pytest.mark.parametrize("seed", [0, 5])
def test_path_lengths_match_numpy(seed, numpy_only):
    grid, rng, p, places, t = _scene(seed, 4_000)
    p[:3] = [[np.nan, 1.0], [2.0, np.nan], [np.inf, 3.0]]  # not a robot's, but the same answers too
    fast, fast_each = grid.path_lengths(p, t), grid.path_lengths_to_each(p, places)
    numpy_only()
    with np.errstate(invalid="ignore"):  # numpy's cast of the NaN to a cell
        slow, slow_each = grid.path_lengths(p, t), grid.path_lengths_to_each(p, places)
    assert np.isfinite(slow).mean() > 0.5 and np.isinf(slow).any()  # reachable and cut-off points both
    assert fast.tobytes() == slow.tobytes() and fast_each.tobytes() == slow_each.tobytes()


def test_max_sq_matches_numpy():
    rng = np.random.default_rng(3)
    fast = kernels.kernel("max_sq")
    for _ in range(50):
        a, b = rng.normal(0, 10, (int(rng.integers(1, 40)), 2)), rng.normal(0, 10, (int(rng.integers(1, 40)), 2))
        want = max(float(np.einsum("ij,ij->i", a, a).max()), float(np.einsum("ij,ij->i", b, b).max()))
        assert fast(a, b) == want  # bit for bit: the substep count must not depend on numba
    a[0, 1] = np.nan
    assert np.isnan(fast(a, b))


@pytest.mark.parametrize("overrides", [{}, {"field.wall_factor": 0.0}, {"field.robot_amplitude_factor": 0.0}])
def test_big_team_brake_matches_numpy(overrides):
    """The brake on pair lists (teams too big for the matrix path) against the numpy one."""
    from pfarena import controller as C

    lv = random_level(120, 60, seed=2).with_overrides(overrides)
    ctrl = C.Controller(lv, accel=2.0)
    assert not ctrl.matrix
    rng = np.random.default_rng(1)
    n = len(lv.robots)
    for trial in range(4):
        p = rng.uniform(-0.3, [lv.width + 0.3, lv.height + 0.3], (n, 2))
        p[1] = p[0] + [0.3, 0.0] if trial else p[1]  # two robots nearly touching
        att = rng.uniform(0, lv.width, (n, 1, 2))
        ctrl.gradients(p, att, np.full((n, 1), 0.05), np.ones((n, 1)))
        v = rng.normal(0.0, 3.0, (n, 2))
        fast = ctrl.safe_velocity(v)
        kernel, C.kernels.kernel = C.kernels.kernel, (lambda name: None)
        try:
            slow = ctrl.safe_velocity(v)
        finally:
            C.kernels.kernel = kernel
        assert not np.array_equal(slow, v) and fast.tobytes() == slow.tobytes()


def test_a_signal_during_compilation_is_held_until_the_kernel_is_built():
    """Ctrl-C in the middle of numba's compiler is delivered once the kernel is built: the command
    then stops as usual, and the kernel works (unheld, it was left half-built)."""
    import signal

    import numba

    disp = numba.njit(kernels._max_sq)
    real = disp._compile_for_args

    def compiling(*args, **kws):
        os.kill(os.getpid(), signal.SIGINT)  # lands while compiling
        return real(*args, **kws)

    disp._compile_for_args = kernels._deferring(compiling)
    a, b = np.ones((3, 2)), -2.0 * np.ones((2, 2))
    with pytest.raises(KeyboardInterrupt):
        disp(a, b)
    assert disp(a, b) == 8.0 and len(disp.signatures) == 1  # (-2, -2): 4 + 4


@pytest.mark.parametrize("seed", [1, 6])
def test_escape_guide_matches_numpy(seed, numpy_only):
    """The path guide in one compiled call (line test and guide points together) against the
    numpy line test plus guide points, for every robot and for a subset."""
    from pfarena.escape import Escape

    lv = random_level(400, 40, seed).with_overrides({"controller.escape": "path"})
    rng = np.random.default_rng(seed)
    esc = Escape(lv, rng)
    esc._grid = NavGrid(lv)
    n = len(lv.robots)
    p = rng.uniform(-0.3, [lv.width + 0.3, lv.height + 0.3], (n, 2))
    places = np.array([[q.x, q.y] for q in (*lv.homes, *lv.goals, *lv.chargers)])
    t = places[rng.integers(0, len(places), n)]
    t[:5] = p[:5]  # at the target: nothing to guide
    moving = rng.random(n) < 0.7
    fast = [esc.guide(p, t), esc.guide(p, t, moving), esc.guide(p, t, np.ones(n, dtype=bool))]
    numpy_only()
    slow = [esc.guide(p, t), esc.guide(p, t, moving), esc.guide(p, t, np.ones(n, dtype=bool))]
    assert all(s is not None for s in slow) and (slow[0] != t).any(axis=1).sum() > n // 10
    for a, b in zip(fast, slow):
        assert a.tobytes() == b.tobytes()
    assert esc.guide(p, t, np.zeros(n, dtype=bool)) is None


def _steps(rng, n):
    """Steps, positions and targets around a 0.1-unit step, with the edge cases: a zero step, a
    robot on its target, a huge step and a tiny one."""
    step = rng.normal(0.0, 0.1, (n, 2))
    pos = rng.uniform(0.0, 10.0, (n, 2))
    tgt = pos + rng.normal(0.0, 0.3, (n, 2))
    step[0] = 0.0
    tgt[1] = pos[1]
    step[2] *= 1e6
    step[3] *= 1e-300
    return step, pos, tgt


def test_settle_and_smoothing_match_numpy(numpy_only):
    """The step's clip (settle) and the controller's tail (clip, smoothing, busy robots, units/s),
    compiled against numpy: targets that changed since the last step, robots escaping (their step
    clipped already), busy robots, and the edge cases of :func:`_steps`."""
    from types import SimpleNamespace

    from pfarena.controllers.field import FieldController

    lv = random_level(40, 10, 3).with_overrides({"controller.smoothing": 0.6})
    n = len(lv.robots)
    rng = np.random.default_rng(11)
    calls = []
    for k in range(6):
        step, pos, tgt = _steps(rng, n)
        esc = None
        if k % 2:
            esc = rng.random(n) < 0.2
            esc[1] = True
        calls.append((step, pos, tgt, esc, k + 1))
    moved = calls[3][2].copy()
    for k in range(2, 6):  # the same targets as the step before, but for a few
        calls[k] = (calls[k][0], calls[k][1], calls[k - 1][2] if k != 3 else moved, calls[k][3], k + 1)
    calls[3][2][:4] += 0.5
    calls[5][1][1] = calls[5][2][1]  # robot 1 escaping on its target: the clip would stop it

    busy = rng.random(n) < 0.2

    def run():
        fc = FieldController(lv)
        out = [fc.field.settle(s, p, t) for s, p, t, _, _ in calls]
        for k, (s, p, t, esc, no) in enumerate(calls):
            state = SimpleNamespace(step=no, busy=busy)
            settled = esc is not None  # an escaping step comes clipped (and steered)
            out.append(fc._tail(fc.field.settle(s, p, t) if settled else s.copy(), settled, esc, p, t, state,
                                int(k % 3 == 0)))
            out.append(fc._last.copy())  # the step the smoothing keeps
        return out

    fast = run()
    numpy_only()
    slow = run()
    assert not np.array_equal(slow[-1], calls[-1][0])  # smoothed, not the step as given
    for a, b in zip(fast, slow):
        assert a.tobytes() == b.tobytes()


def test_lead_matches_numpy(numpy_only):
    """The drive's lead (World._lead) compiled against numpy: nobody far (the command itself),
    some robots far, and robots held by a contact."""
    from pfarena.physics import World

    lv = random_level(30, 10, 4)
    rng = np.random.default_rng(2)
    world = World(lv)
    n = world.n
    lead = world._lead_dv
    cases = []
    for held in (None, np.array([0, 3, 7])):
        for spread in (0.0, 1.0, 50.0):
            v = rng.normal(0.0, 1.0, (n, 2))
            cases.append((v, v + rng.normal(0.0, spread, (n, 2)) * lead[:, None], held))

    def run():
        out = []
        for v, c, held in cases:
            world._vel = v
            full = np.zeros(n, dtype=bool)
            if held is not None:
                full[held] = True
            world._full = full
            world._hold = lambda held=held: held
            out.append(world._lead(c))
        return out

    fast = run()
    numpy_only()
    slow = run()
    assert fast[0] is cases[0][1]  # nobody far, nobody held: the command itself
    for a, b in zip(fast, slow):
        assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("level", ["paper.json", "paper-sum.json", None])
def test_step_motion_matches_numpy(level, numpy_only):
    """What a step's motion does (odometer, battery drain and energy used, near the charger, at the
    target, still over the stall window), compiled against numpy, with robots queued, busy,
    stalled, running flat, and at the arrival radius's edge; ``None``: a level without chargers."""
    from pathlib import Path

    from pfarena.level import load_level, parse_level
    from pfarena.sim import Simulation

    if level:
        lv = load_level(Path(__file__).resolve().parent.parent / "levels" / level)
    else:
        d = random_level(25, 5, 1).to_dict()
        d["chargers"] = []
        lv = parse_level(d)
    sim = Simulation(lv)
    for _ in range(20):
        sim.step()
    rng = np.random.default_rng(5)
    n = sim.n
    r = lv.controller.arrival_radius
    new = sim._pos + rng.normal(0.0, 0.05, sim._pos.shape)
    new[1] = sim._task_pos[1] + [r, 0.0]  # on the edge (up to rounding)
    new[2] = sim._task_pos[2] + [0.5 * r, 0.0]
    if sim.has_chargers:
        new[3] = sim.place_pos[sim.charger_of[3]] + [0.0, 0.5 * r]
    then = sim._history[3].copy()
    then[4] = new[4]  # has not moved: still
    sim._queued = rng.random(n) < 0.3
    sim.stalled = rng.random(n) < 0.3
    busy = rng.random(n) < 0.3
    sim.battery = sim.battery.copy()
    sim.battery[0] = 1e-9  # runs flat
    odo, used = sim.odometer.copy(), sim.energy_used.copy()

    def run():
        sim.odometer, sim.energy_used = odo.copy(), used.copy()
        return sim._motion(new, then, busy), sim.odometer, sim.energy_used

    (fast, fast_odo, fast_used) = run()
    numpy_only()
    (slow, slow_odo, slow_used) = run()
    assert (fast[0] is None) == (slow[0] is None) == (not sim.has_chargers)
    assert list(fast[4]) == list(slow[4]) and slow[4][0] >= 1 and slow[4][2] >= 1 and slow[4][3] >= 1
    assert not sim.has_chargers or slow[4][1] >= 1
    for a, b in zip(fast[:4] + (fast_odo, fast_used), slow[:4] + (slow_odo, slow_used)):
        assert (a is None and b is None) or (a.dtype == b.dtype and a.tobytes() == b.tobytes())
    assert not np.array_equal(slow_odo, odo) and not np.array_equal(slow_used, used)


def test_labels_match_numpy(numpy_only):
    """Modes and targets (Simulation._labels) with the compiled check of the cached ones against
    numpy's: random flags, the cache kept while nothing changes and redone when one flag does."""
    from pfarena.sim import Simulation

    sim = Simulation(random_level(40, 5, 2))
    rng = np.random.default_rng(9)
    n = sim.n
    states = []
    for _ in range(6):
        flags = {k: rng.random(n) < 0.25 for k in ("heading_home", "to_charger", "stalled", "_queued", "charging",
                                                     "depleted")}
        flags["charger_of"] = sim.charger_idx[rng.integers(0, len(sim.charger_idx), n)]
        states.append(flags)

    def run():
        out = []
        sim._labels_cache = sim._label_key = None
        for flags in states:
            for k, v in flags.items():
                setattr(sim, k, v.copy())
            first = sim._labels()
            assert sim._labels() is first  # nothing changed: the cached arrays
            out.append(first)
            sim.stalled = ~sim.stalled  # one flag changes: new arrays
            assert sim._labels() is not first
        return out

    fast = run()
    numpy_only()
    slow = run()
    for (fm, ft), (sm, st) in zip(fast, slow):
        assert fm.tobytes() == sm.tobytes() and ft.tobytes() == st.tobytes()


@pytest.mark.parametrize("overrides", [
    {"controller.noise": 0.02, "controller.smoothing": 0.5},
    {"controller.smoothing": 0.0},
    {"controller.escape": "vortex", "controller.smoothing": 0.7},
])
def test_command_tail_runs_match_numpy(overrides, numpy_only):
    """The controller's compiled tail (clip, smoothing, busy robots, units/s) in whole runs, with
    noise, without smoothing and with an escape that is not the path guide: every position, battery
    and mode the same as numpy's, in one process."""
    from pfarena.sim import Simulation

    lv = random_level(12, 8, 4).with_overrides(overrides)

    def run():
        sim = Simulation(lv, seed=3)
        snaps = [sim.step() for _ in range(400)]
        return b"".join(s.positions.tobytes() + s.batteries.tobytes() + s.modes.tobytes() for s in snaps)

    fast = run()
    numpy_only()
    assert run() == fast


def test_command_tail_matches_numpy_with_busy_robots(numpy_only):
    """The compiled tail against numpy's on one command with busy (charging) robots and smoothing:
    the command and the step the smoothing keeps for the next step (zero for a busy robot)."""
    import copy

    from pfarena.sim import Simulation

    lv = random_level(12, 8, 4).with_overrides({"controller.smoothing": 0.5})
    sim = Simulation(lv, seed=3)
    for _ in range(30):
        sim.step()
    sim.charging = np.zeros(sim.n, dtype=bool)
    sim.charging[[1, 4, 7]] = True
    state = sim._team_state(sim.depleted | sim.charging)
    ctrl = copy.deepcopy(sim.controller)
    fast, fast_last = sim.controller.command(state), sim.controller._last
    numpy_only()
    slow, slow_last = ctrl.command(state), ctrl._last
    assert fast.tobytes() == slow.tobytes() and fast_last.tobytes() == slow_last.tobytes()
    assert not fast_last[[1, 4, 7]].any() and fast_last[[0, 2]].any()


def test_pair_gaussians_match_numpy(numpy_only):
    """The robot-pair Gaussians (Controller._accumulate with its near mask), compiled against numpy,
    on a big team's pair lists: the same gradient bit for bit."""
    from pfarena.controller import Controller

    lv = random_level(300, 30, 5)
    ctrl = Controller(lv, accel=2.0)
    rng = np.random.default_rng(4)
    p = rng.uniform(0.0, [lv.width, lv.height], (len(lv.robots), 2))
    ri, rj, rdiff, rd = ctrl._robot_pairs(p)
    near = rd <= ctrl.rob_cut
    assert near.sum() > 100 and (~near).any()
    g0 = rng.normal(size=(len(p), 2))
    fast, slow = g0.copy(), g0.copy()
    ctrl._accumulate(fast, ri, rdiff, ctrl.rob_amp, ctrl.rob_denom, near)
    numpy_only()
    ctrl._accumulate(slow, ri, rdiff, ctrl.rob_amp, ctrl.rob_denom, near)
    assert fast.tobytes() == slow.tobytes() and not np.array_equal(fast, g0)


def test_arguments_numpy_broadcasts_take_the_numpy_path():
    """A call whose arguments numpy would broadcast (one target for every robot, one velocity for
    every robot) gives numpy's answer, not a compiled read past the end of an array."""
    from pfarena.controller import Controller
    from pfarena.physics import World

    lv = random_level(3, 2, 1)
    ctrl = Controller(lv)
    pos = np.array([[5.0, 5.0], [6.0, 5.0], [7.0, 5.0]])
    step = np.full((3, 2), [0.3, 0.0])
    one = np.array([[5.05, 5.0]])
    want = step * np.minimum(1.0, np.minimum(ctrl.max_step, ctrl.arrival_gain * np.hypot(*(one - pos).T))
                             / np.hypot(*step.T))[:, None]
    assert np.array_equal(ctrl.settle(step, pos, one), want)
    world = World(lv)
    world._vel = np.zeros((3, 2))
    led = world._lead(np.array([[20.0, 0.0]]))
    assert led.shape == (3, 2) and np.allclose(led[:, 0], led[0, 0]) and led[0, 0] > 0.0


@pytest.mark.parametrize("overrides", [{}, {"field.obstacle_form": "centre"}, {"field.wall_factor": 0.0}])
def test_big_team_field_matches_numpy(overrides, numpy_only):
    """The pair-list field (teams too big for the matrix path): clearance profiles and robot-pair
    Gaussians compiled, against numpy, with robots inside obstacles and on obstacle centres."""
    from pfarena.controller import Controller

    lv = random_level(150, 60, seed=3).with_overrides(overrides)
    ctrl = Controller(lv, accel=2.0)
    assert not ctrl.matrix
    rng = np.random.default_rng(8)
    n = len(lv.robots)
    p = rng.uniform(0.0, [lv.width, lv.height], (n, 2))
    r = lv.robots[0].radius
    for k, (o, depth) in enumerate(zip(lv.obstacles, (0.002, 0.005, 0.05, 0.3, 1.0, None))):
        # just inside, deeper, on the centre
        p[k] = (o.x, o.y) if depth is None else (o.x + o.radius + r - depth, o.y)
    att = rng.uniform(0, lv.width, (n, 1, 2))
    att[:6, 0] = p[:6] + 0.05  # their targets close by: the obstacle potential's fade shows in the field
    args = (p, att, np.full((n, 1), 0.05), np.ones((n, 1)))
    fast = [a.copy() for a in ctrl.gradients(*args)]
    numpy_only()
    slow = ctrl.gradients(*args)
    for a, b in zip(fast, slow):
        assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("n", [2, 3, 400])
def test_robot_pair_lists_match_numpy(n, numpy_only):
    """The robot pairs of a big team (both orders, offsets, distances) compiled against numpy's,
    two robots on one point included."""
    from pfarena.controller import Controller

    lv = random_level(400, 20, seed=6)
    ctrl = Controller(lv)
    rng = np.random.default_rng(n)
    p = rng.uniform(0.0, [lv.width, lv.height], (n, 2))
    if n > 2:
        p[2] = p[1]
    else:
        p[1] = p[0] + [0.1, 0.0]
    ctrl.dense_rob = False  # the KD-tree path, whatever the size
    fast = [a.copy() for a in ctrl._robot_pairs(p)]
    ctrl._tree_of = None
    numpy_only()
    slow = ctrl._robot_pairs(p)
    assert len(slow[0]) >= 2
    for a, b in zip(fast, slow):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
