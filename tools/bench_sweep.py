"""Sweep throughput: runs/s of a 64-run sweep of levels/paper.json with 1 and 2 workers.

    python tools/bench_sweep.py                  # 64 runs of 1,000 steps
    python tools/bench_sweep.py --runs 16 --steps 300

The sweep is 8 values of ``field.beta`` x 8 seeds (``controller.noise`` 0.02, so the seeds
differ), each run headless in a fresh output directory, timed end to end by
:func:`pfarena.sweep.run_sweep`: with 1 worker the runs go one after another in this process; with 2
workers on a local process pool, whose start-up (spawning and importing) is part of the time.
``speedup = runs_per_s_2 / runs_per_s_1``. Timings never appear in tests.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pfarena import sweep as sw  # noqa: E402
from pfarena.level import load_level  # noqa: E402


def _tasks(runs: int, steps: int) -> list:
    level = load_level(ROOT / "levels" / "paper.json")
    n_beta = max(1, int(math.sqrt(runs)))
    n_seeds = math.ceil(runs / n_beta)
    grid = [("field.beta", sw.parse_values("field.beta", f"1:2:{n_beta}")), ("controller.noise", [0.02])]
    return sw.plan([sw.LevelSource(level, "levels/paper.json")], grid, list(range(n_seeds)), steps)[:runs]


def bench_sweep(runs: int = 64, steps: int = 1000) -> dict:
    """Time the same ``runs``-run sweep (``steps`` control steps each) with 1 and 2 workers.

    Returns ``{"runs", "steps", "seconds_1", "seconds_2", "runs_per_s_1", "runs_per_s_2",
    "speedup"}`` (seconds are wall-clock for the whole sweep, pool start-up included).
    """
    tasks = _tasks(runs, steps)
    out: dict = {"runs": len(tasks), "steps": steps}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory(prefix="pfarena-bench-sweep-") as d:
            t0 = time.perf_counter()
            res = sw.run_sweep(tasks, d, workers=workers)
            dt = time.perf_counter() - t0
        if res.errors:
            raise RuntimeError(f"{res.errors} runs failed with {workers} worker(s)")
        out[f"seconds_{workers}"] = round(dt, 4)
        out[f"runs_per_s_{workers}"] = len(tasks) / dt
    out["speedup"] = out["runs_per_s_2"] / out["runs_per_s_1"]
    return out


def bench_batch(runs: int = 16, steps: int = 300, level: str = "paper", repeat: int = 3) -> dict:
    """Runs/s of the same sweep with 1 worker, batched (all runs in one batch) and with ``batch=1``.
    ``level``: ``"paper"`` (levels/paper.json, seeds and beta vary) or ``"random"`` (a generated
    50-robot level under the default energy rule, whose path fields a batch shares). Fastest of
    ``repeat``, the two interleaved. The tables must be identical (checked)."""
    if level == "paper":
        tasks = _tasks(runs, steps)
    else:
        from pfarena.generate import random_level

        lv = random_level(50, 10, 0)
        grid = [("field.beta", sw.parse_values("field.beta", "1:2:4")), ("controller.noise", [0.02])]
        tasks = sw.plan([sw.LevelSource(lv, "")], grid, list(range(math.ceil(runs / 4))), steps)[:runs]
    best = {1: math.inf, len(tasks): math.inf}
    tables = {}
    for _ in range(repeat):
        for b in best:
            sw._WORKER_GRIDS = None  # every measurement starts without the grids of the one before
            with tempfile.TemporaryDirectory(prefix="pfarena-bench-batch-") as d:
                t0 = time.perf_counter()
                res = sw.run_sweep(tasks, d, workers=1, batch=b)
                best[b] = min(best[b], time.perf_counter() - t0)
                tables[b] = (Path(d) / sw.RUNS_CSV).read_bytes()
            if res.errors:
                raise RuntimeError(f"{res.errors} runs failed")
    if tables[1] != tables[len(tasks)]:
        raise RuntimeError("batched and unbatched sweeps gave different tables")
    n = len(tasks)
    return {"runs": n, "steps": steps, "runs_per_s_batched": n / best[n], "runs_per_s_unbatched": n / best[1],
            "ratio": best[1] / best[n]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--json", action="store_true", help="print the result dict as JSON")
    a = ap.parse_args(argv)
    r = bench_sweep(a.runs, a.steps)
    if a.json:
        print(json.dumps(r, indent=2))
    else:
        print(f"sweep of paper.json: {r['runs']} runs x {r['steps']} steps")
        print(f"  1 worker : {r['seconds_1']:7.2f} s  {r['runs_per_s_1']:7.2f} runs/s")
        print(f"  2 workers: {r['seconds_2']:7.2f} s  {r['runs_per_s_2']:7.2f} runs/s")
        print(f"  speed-up : {r['speedup']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
