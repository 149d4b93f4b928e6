"""Determinism: the same level and seed give bit-identical state, in one process and across two."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pfarena.level import load_level
from pfarena.sim import Simulation

PAPER = Path(__file__).resolve().parent.parent / "levels" / "paper.json"
STEPS = 500

# Runs in a fresh interpreter: prints one sha256 over positions, velocities and batteries (raw bytes)
# after every step, chained, so that any divergence at any step changes the digest.
SCRIPT = r"""
import hashlib, sys
from pfarena.level import load_level
from pfarena.sim import Simulation
level = load_level(sys.argv[1])
if sys.argv[4] != "-":
    level = level.with_overrides({"controller.noise": float(sys.argv[4])})
sim = Simulation(level, seed=int(sys.argv[3]))
h = hashlib.sha256()
for snap in sim.run(int(sys.argv[2])):
    for a in (snap.positions, snap.velocities, snap.batteries):
        h.update(a.tobytes())
print(h.hexdigest())
"""


def digest(level, seed, steps=STEPS):
    sim = Simulation(level, seed=seed)
    h = hashlib.sha256()
    for snap in sim.run(steps):
        for a in (snap.positions, snap.velocities, snap.batteries):
            h.update(a.tobytes())
    return h.hexdigest(), sim


def subprocess_digest(seed, noise="-", steps=STEPS):
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(PAPER), str(steps), str(seed), noise],
                         capture_output=True, text=True, timeout=120, check=True)
    return out.stdout.strip()


def test_same_seed_bit_identical_across_two_processes():
    a = subprocess_digest(0)
    b = subprocess_digest(0)
    assert len(a) == 64 and a == b
    # ... and equal to this process's run: nothing depends on the interpreter's state.
    assert digest(load_level(PAPER), 0)[0] == a


def test_same_seed_with_noise_bit_identical_across_processes():
    a = subprocess_digest(7, noise="0.05", steps=300)
    b = subprocess_digest(7, noise="0.05", steps=300)
    assert a == b


def test_same_seed_bit_identical_within_one_process():
    lv = load_level(PAPER)
    d1, s1 = digest(lv, 3)
    d2, s2 = digest(lv, 3)
    assert d1 == d2
    assert s1.positions.tobytes() == s2.positions.tobytes()
    assert s1.batteries.tobytes() == s2.batteries.tobytes()
    assert s1.metrics() == s2.metrics()


def test_different_seeds_differ_with_noise():
    lv = load_level(PAPER).with_overrides({"controller.noise": 0.05})
    d1, s1 = digest(lv, 1, 200)
    d2, s2 = digest(lv, 2, 200)
    d1b, _ = digest(lv, 1, 200)
    assert d1 != d2 and d1 == d1b
    assert np.abs(s1.positions - s2.positions).max() > 1e-3


def test_seed_none_uses_the_level_seed():
    lv = load_level(PAPER).with_overrides({"controller.noise": 0.05, "run.seed": 42})
    assert Simulation(lv).seed == 42
    assert digest(lv, None, 100)[0] == digest(lv, 42, 100)[0]


def test_without_noise_the_seed_does_not_matter():
    lv = load_level(PAPER)
    assert lv.controller.noise == 0.0
    assert digest(lv, 1, 200)[0] == digest(lv, 999, 200)[0]


@pytest.mark.slow
def test_full_default_run_identical_across_processes():
    steps = load_level(PAPER).run.steps
    assert subprocess_digest(0, steps=steps) == subprocess_digest(0, steps=steps)
