"""Batched runs (pfarena.batch, sweep --batch): every run of a batch is bit-identical to the same
level and seed run alone, a sweep's table is the same with and without batching on every executor,
and big levels: the entity limit and the up-front memory check."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pfarena import sweep as sw
from pfarena.batch import Batch, GridPool
from pfarena.cli import main
from pfarena.generate import random_level
from pfarena.level import MAX_ENTITIES, load_level, parse_level
from pfarena.sim import LevelTooLarge, Simulation

REPO = Path(__file__).resolve().parent.parent
PAPER = str(REPO / "levels" / "paper.json")
STEPS = 400


def _trace(snaps) -> dict[str, np.ndarray]:
    return {name: np.array([getattr(s, name) for s in snaps])
            for name in ("positions", "velocities", "batteries", "modes", "targets", "odometer", "energy")}


def _alone(level, seed, steps):
    sim = Simulation(level, seed=seed)
    return _trace([sim.step() for _ in range(steps)]), sim.metrics()


@pytest.fixture(scope="module")
def mixed_runs():
    """paper.json at two seeds and two betas, and a generated level (energy rule, path escape, so the
    runs use the free-space grid) at two seeds and two noise levels: one batch of six."""
    paper = load_level(PAPER)
    gen = random_level(24, 8, 3).with_overrides({"controller.escape": "path", "controller.noise": 0.03})
    return [(paper.with_overrides({"controller.noise": 0.02}), 0), (paper.with_overrides({"field.beta": 2.5}), 7),
            (gen, 1), (gen.with_overrides({"controller.noise": 0.08}), 2), (gen, 5),
            (paper.with_overrides({"controller.noise": 0.02}), 3)]


def test_every_run_of_a_batch_is_bit_identical_to_running_it_alone(mixed_runs):
    b = Batch(mixed_runs)
    per_run = [[] for _ in mixed_runs]
    for snaps in b.run(STEPS):
        for k, s in enumerate(snaps):
            per_run[k].append(s)
    assert len(b.grids) == 2  # paper.json's geometry and the generated one: one grid each
    metrics = b.metrics()
    for k, (level, seed) in enumerate(mixed_runs):
        trace, m = _alone(level, seed, STEPS)
        got = _trace(per_run[k])
        for name, arr in trace.items():
            assert np.array_equal(got[name], arr), (k, name)
        assert metrics[k] == m, k
    # the runs differ from one another (the comparison above is not between identical runs)
    assert not np.array_equal(_trace(per_run[2])["positions"], _trace(per_run[4])["positions"])
    assert metrics[0] != metrics[1]


def test_a_batch_steps_runs_of_different_lengths(mixed_runs):
    b = Batch(mixed_runs[:2])
    out = list(b.run([5, 3]))
    assert len(out) == 5 and out[4][1] is None and out[2][1].step == 3
    assert [s.step_count for s in b.sims] == [5, 3]
    with pytest.raises(ValueError, match="2 counts for 1 runs"):
        list(Batch(mixed_runs[:1]).run([1, 2]))


def test_a_shared_grid_pool_keeps_the_most_recent_geometries():
    pool = GridPool(keep=2)
    levels = [random_level(4, 2, s) for s in range(3)]
    g0 = pool(levels[0])
    assert pool(levels[0]) is g0
    pool(levels[1])
    pool(levels[2])
    assert len(pool) == 2 and pool(levels[0]) is not g0  # the oldest was dropped and is built anew


# --------------------------------------------------------------------------------------------
# sweeps
# --------------------------------------------------------------------------------------------


def _tasks():
    paper = load_level(PAPER)
    gen = random_level(12, 6, 4)
    grid = [("field.beta", [1.0, 2.0]), ("controller.noise", [0.0, 0.05])]
    return sw.plan([sw.LevelSource(paper, PAPER), sw.LevelSource(gen, "")], grid, [0, 1], 60)


def test_sweep_table_is_the_same_with_and_without_batching(tmp_path):
    tasks = _tasks()
    assert len(tasks) == 16
    base = sw.run_sweep(tasks, tmp_path / "one", workers=1, batch=1)
    assert base.errors == 0 and "batches" not in base.executor
    want = (tmp_path / "one" / "runs.csv").read_bytes()
    inline = sw.run_sweep(tasks, tmp_path / "inline", workers=1, batch=5)
    assert "batches of up to 5 runs" in inline.executor
    assert (tmp_path / "inline" / "runs.csv").read_bytes() == want
    pool = sw.run_sweep(tasks, tmp_path / "pool", workers=2, batch=3)
    assert pool.executor == "process pool (2 workers), batches of up to 3 runs"
    assert (tmp_path / "pool" / "runs.csv").read_bytes() == want
    default = sw.run_sweep(tasks, tmp_path / "default", workers=1)  # batching is the default
    assert "batches of up to 4 runs" in default.executor
    assert (tmp_path / "default" / "runs.csv").read_bytes() == want


def test_sweep_batches_on_dask(tmp_path):
    pytest.importorskip("distributed")
    tasks = _tasks()[:8]
    sw.run_sweep(tasks, tmp_path / "one", workers=1, batch=1)
    res = sw.run_sweep(tasks, tmp_path / "dask", dask="local", workers=2, batch=3)
    assert res.executor.endswith("batches of up to 3 runs") and res.executor.startswith("dask tcp://127.0.0.1:")
    assert (tmp_path / "dask" / "runs.csv").read_bytes() == (tmp_path / "one" / "runs.csv").read_bytes()


def test_a_failing_run_in_a_batch_is_its_own_error_row(tmp_path):
    tasks = _tasks()[:4]
    bad = sw.Task(**{**tasks[1].__dict__, "level_json": '{"format": "pfarena-level"}', "key": "f" * 64})
    res = sw.run_sweep([tasks[0], bad, *tasks[2:]], tmp_path / "out", workers=1, batch=4)
    status = [r["status"] for r in res.rows]
    assert status == ["ok", "error", "ok", "ok"], status


def test_cli_batch_option(tmp_path, capsys):
    args = ["sweep", PAPER, "--set", "field.beta=1,2", "--set", "controller.noise=0.02", "--seeds", "0:3",
            "--steps", "30", "--no-plots", "--workers", "1"]
    assert main([*args, "--out", str(tmp_path / "a"), "--batch", "4"]) == 0
    assert "batches of up to 4 runs" in capsys.readouterr().out
    assert main([*args, "--out", str(tmp_path / "b"), "--batch", "1"]) == 0
    assert "batches" not in capsys.readouterr().out
    assert (tmp_path / "a" / "runs.csv").read_bytes() == (tmp_path / "b" / "runs.csv").read_bytes()
    assert main([*args, "--out", str(tmp_path / "c"), "--batch", "0"]) == 2
    assert "--batch" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# big levels
# --------------------------------------------------------------------------------------------


def test_levels_beyond_the_old_20000_entity_limit_load():
    assert MAX_ENTITIES >= 100_000
    data = load_level(PAPER).to_dict()
    r = data["robots"][0]
    data["obstacles"] = []
    data["robots"] = [{**r, "id": f"r{k}", "x": 5.0 + (k % 125) * 0.08, "y": 4.0 + (k // 125) * 0.06,
                       "radius": 0.025} for k in range(25_000)]
    assert len(parse_level(data).robots) == 25_000


def test_a_level_too_large_for_memory_is_refused_in_one_line_before_anything_is_built(monkeypatch, capsys):
    import pfarena.sim as S

    built = []
    monkeypatch.setattr(S, "memory_available", lambda: 10 * 1024 * 1024)
    monkeypatch.setattr(S, "World", lambda *a, **k: built.append(1))
    with pytest.raises(LevelTooLarge) as e:
        Simulation(load_level(PAPER))
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("level: 5 robots and 5 obstacles need about") and "GiB" in msg
    assert not built
    assert main(["play", PAPER, "--steps", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "more than the 0.0 GiB available" in err
