"""The background thread of big teams' steps (pfarena.background, Controller.prefetch): it finds
what the step would have found itself, so runs are the same bit for bit with it and without it."""

import multiprocessing as mp
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from pfarena import background
from pfarena import controller as C
from pfarena.generate import random_level
from pfarena.sim import Simulation


def _level():
    lv = random_level(300, 60, 3)  # pair lists for obstacles (300 x 60) and robots (300 x 300)
    return lv


def _trace(steps: int = 25):
    sim = Simulation(_level(), seed=3)
    out = []
    for _ in range(steps):
        s = sim.step()
        out.append((s.positions.copy(), s.batteries.copy(), s.modes.copy()))
    return sim, out, sim.metrics()


def test_prefetched_runs_are_the_runs_without_it(monkeypatch):
    monkeypatch.setattr(C, "PREFETCH_MIN", 2)
    monkeypatch.setattr(background, "available", lambda: True)
    calls, used = [], []
    real = C.Controller._search

    class Found(dict):  # what the step takes from the thread's searches
        def get(self, key, default=None):
            used.append(key)
            return super().get(key, default)

    def spy(self, pos, obs_tree):
        calls.append(len(pos))
        tree, found = real(self, pos, obs_tree)
        return tree, Found(found)

    monkeypatch.setattr(C.Controller, "_search", spy)
    sim, with_bg, m_bg = _trace()
    ctrl = sim.controller.field
    assert not ctrl.dense_obs and not ctrl.dense_rob and not ctrl.matrix
    assert len(calls) == 25  # every step's searches ran on the thread ...
    assert used.count("sdm") == 25 and used.count("pairs") == 25  # ... and the steps took them
    monkeypatch.setattr(background, "available", lambda: False)
    _, alone, m_alone = _trace()
    assert len(calls) == 25  # ... and none without it
    for a, b in zip(with_bg, alone):
        for x, y in zip(a, b):
            assert np.array_equal(x, y)
    assert m_bg == m_alone


def test_searches_for_other_positions_are_not_taken(monkeypatch):
    """A prefetch at positions the step does not use (here: moved after it) is dropped, and the
    pairs are those of a fresh search."""
    monkeypatch.setattr(C, "PREFETCH_MIN", 2)
    monkeypatch.setattr(background, "available", lambda: True)
    sim = Simulation(_level(), seed=3)
    ctrl = sim.controller.field
    p = np.array(sim.world.positions)
    ctrl.prefetch(p)
    q = p + 0.37
    got = ctrl._robot_pairs(q), ctrl._obstacle_pairs(q)
    assert ctrl._pending is None
    assert ctrl._found == {}  # the searches were this thread's own

    def fresh(x):
        ctrl._tree = ctrl._tree_of = None
        ctrl._found = {}
        return ctrl._robot_pairs(x), ctrl._obstacle_pairs(x)

    for g, w in zip(got, fresh(q)):
        for x, y in zip(g, w):
            assert np.array_equal(x, y)
    r = q - 0.21
    ctrl.prefetch(r)  # and at the positions used: taken
    assert ctrl._pending is not None
    again = ctrl._robot_pairs(r), ctrl._obstacle_pairs(r)
    assert ctrl._pending is None and set(ctrl._found) == {"pairs", "sdm"}
    for g, w in zip(again, fresh(r)):
        for x, y in zip(g, w):
            assert np.array_equal(x, y)


def test_small_teams_do_not_use_the_thread(monkeypatch):
    monkeypatch.setattr(background, "available", lambda: True)
    sim = Simulation(random_level(300, 60, 3), seed=3)
    assert len(sim.level.robots) < C.PREFETCH_MIN
    sim.step()
    assert sim.controller.field._pending is None and sim.controller.field._found == {}


def test_switched_off_by_the_environment(monkeypatch):
    for v in ("0", "1", "off"):
        monkeypatch.setenv("PFARENA_THREADS", v)
        assert not background.available()
    monkeypatch.setenv("PFARENA_THREADS", "")
    monkeypatch.setattr(background.os, "sched_getaffinity", lambda pid: {0})
    assert not background.available()
    monkeypatch.setattr(background.os, "sched_getaffinity", lambda pid: {0, 1})
    assert background.available()


def _child(q):
    q.put(background.submit(lambda: 6 * 7).result(timeout=30))


@pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs fork")
def test_a_forked_child_gets_its_own_thread():
    assert background.submit(lambda: 1).result(timeout=30) == 1  # the parent's thread is running
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_child, args=(q,))
    p.start()
    p.join(60)
    assert p.exitcode == 0
    assert q.get(timeout=5) == 42


def _slow_search(real):
    def slow(self, pos, obs_tree):
        time.sleep(1.0)
        return real(self, pos, obs_tree)
    return slow


def _child_pairs(ctrl, p, q):
    q.put([np.asarray(x).tolist() for x in ctrl._robot_pairs(p)])


@pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs fork")
def test_a_forked_child_does_not_wait_for_the_parents_search(monkeypatch):
    """A search started before a fork is the parent's: the child searches itself instead of
    waiting for a thread it does not have."""
    monkeypatch.setattr(C, "PREFETCH_MIN", 2)
    monkeypatch.setattr(background, "available", lambda: True)
    monkeypatch.setattr(C.Controller, "_search", _slow_search(C.Controller._search))
    sim = Simulation(_level(), seed=3)
    ctrl = sim.controller.field
    p = np.array(sim.world.positions)
    ctrl.prefetch(p)
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    child = ctx.Process(target=_child_pairs, args=(ctrl, p, q))
    child.start()
    child.join(30)
    if child.is_alive():  # waiting for the parent's search (which its thread would never finish)
        child.kill()
        child.join()
    assert child.exitcode == 0
    got = q.get(timeout=5)
    want = ctrl._robot_pairs(p)  # the parent's own, from its thread
    assert got == [np.asarray(x).tolist() for x in want]


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=60)


def test_work_can_be_handed_over_while_python_shuts_down():
    """A step may run in another thread after the main thread has finished (or from an atexit
    handler), when Python's own thread pools refuse new work."""
    r = _python("""
        import threading
        from pfarena import background

        def late():
            threading.main_thread().join()
            print(background.submit(lambda: 6 * 7).result(timeout=20))

        threading.Thread(target=late).start()
    """)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["42"]


def test_the_process_does_not_wait_for_the_thread_at_exit():
    r = _python("""
        import time
        from pfarena import background

        background.submit(time.sleep, 120)
        print("submitted")
    """)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["submitted"]  # (a wait of 120 s would have hit the 60 s timeout)
