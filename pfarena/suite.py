"""The navigation suite: a fixed set of generated levels that says whether navigation works on
levels nobody tuned it on.

The default set is 20, 50 and 200 robots x 10 and 40 obstacles x seeds 0-9, 3,000 steps each
(60 runs), built by :func:`pfarena.generate.random_level`. Each run is judged by:

* ``trips_per_robot``: completed goal -> home trips per robot;
* ``no_trip_pct``: % of robots that completed no trip;
* ``stalled_pct``: % of robot-steps spent in the stalled mode;
* ``stuck``: robots with no arrival and no charge in the last ``stuck_window`` steps (a flat
  robot counts as stuck);
* ``contacts_*_per_1k``: contact episodes per 1,000 robot-steps, by kind;
* ``depleted``: robots whose battery ran flat;
* ``check``: whether ``pfarena check`` (no contact, no depletion, a trip for every robot) passes.

:func:`run_suite` runs the tasks on the sweep's executors (inline, a process pool, or Dask) and
:func:`table` folds the runs into one row per size. ``tools/suite.py`` is the command line.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

#: The suite's sizes: (robots, obstacles).
SIZES = ((20, 10), (20, 40), (50, 10), (50, 40), (200, 10), (200, 40))
SEEDS = tuple(range(10))
STEPS = 3000
#: Robots with no arrival and no charge in this many final steps count as stuck.
STUCK_WINDOW = 1000

CONTACT_KINDS = ("robot_robot", "robot_obstacle", "robot_wall")
#: Per-run columns, in CSV order.
RUN_COLUMNS = ("robots", "obstacles", "seed", "steps", "status", "error", "trips", "trips_per_robot", "no_trip",
               "no_trip_pct", "stalled_steps", "stalled_pct", "stuck", *(f"contacts_{k}" for k in CONTACT_KINDS),
               *(f"contacts_{k}_per_1k" for k in CONTACT_KINDS), "depleted", "charges", "min_battery", "check",
               "wall_s")
#: Per-size columns of :func:`table`, in print order, with their headings.
TABLE_COLUMNS = (
    ("size", "robots x obstacles"), ("runs", "runs"), ("trips_per_robot", "trips/robot"),
    ("no_trip_pct", "% no trip"), ("stalled_pct", "% stalled"), ("stuck", "stuck robots"),
    ("stuck_pct", "% stuck"), ("contacts_robot_robot_per_1k", "r-r /1k"),
    ("contacts_robot_obstacle_per_1k", "r-o /1k"), ("contacts_robot_wall_per_1k", "r-w /1k"),
    ("depleted", "depleted"), ("check_pct", "% check"),
)


@dataclass(frozen=True)
class SuiteTask:
    """One run of the suite: a generated level, a seed, a step count, and parameter overrides
    (``{"physics.substeps": 10}``) applied on top of the generated level's parameters."""

    robots: int
    obstacles: int
    seed: int
    steps: int = STEPS
    overrides: tuple[tuple[str, Any], ...] = ()
    stuck_window: int = STUCK_WINDOW

    @property
    def key(self) -> str:
        o = ",".join(f"{k}={v}" for k, v in self.overrides)
        return f"r{self.robots}-o{self.obstacles}-s{self.seed}-n{self.steps}" + (f"-{o}" if o else "")


def tasks(sizes: Iterable[tuple[int, int]] = SIZES, seeds: Iterable[int] = SEEDS, steps: int = STEPS,
          overrides: Mapping[str, Any] | None = None, stuck_window: int = STUCK_WINDOW) -> list[SuiteTask]:
    """The suite's runs, size-major then seed."""
    ov = tuple(sorted((overrides or {}).items()))
    return [SuiteTask(int(r), int(o), int(s), int(steps), ov, int(stuck_window)) for r, o in sizes for s in seeds]


def build_level(task: SuiteTask):
    """The task's level: :func:`pfarena.generate.random_level` plus the overrides."""
    from .generate import random_level
    from .level import parse_level

    level = random_level(task.robots, task.obstacles, task.seed)
    if not task.overrides:
        return level
    d = level.to_dict()
    for dotted, value in task.overrides:
        section, key = dotted.split(".", 1)
        d.setdefault(section, {})[key] = value
    return parse_level(d)


def run_one(task: SuiteTask) -> dict:
    """Run one task headless; never raises for a failing run (``status="error"``)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"robots": task.robots, "obstacles": task.obstacles, "seed": task.seed,
                           "steps": task.steps, "status": "ok", "error": ""}
    try:
        from .metrics import story_ok
        from .sim import Simulation

        level = build_level(task)
        sim = Simulation(level, seed=task.seed)
        n = sim.n
        index = {rid: i for i, rid in enumerate(sim.robot_ids)}
        last_progress = np.zeros(n, dtype=np.int64)  # step of each robot's last arrival or charge
        for _ in range(task.steps):
            snap = sim.step()
            for ev in snap.events:
                if ev.kind in ("goal", "home", "charge", "charged"):
                    last_progress[index[ev.robot]] = snap.step
        m = sim.metrics()
        tot = m["totals"]
        trips = np.array([r["trips"] for r in m["robots"].values()])
        depleted = np.array([r["depleted"] for r in m["robots"].values()])
        cutoff = task.steps - task.stuck_window
        stuck = (last_progress <= cutoff) | depleted
        robot_steps = n * task.steps
        row.update({
            "trips": int(tot["trips"]), "trips_per_robot": tot["trips"] / n,
            "no_trip": int(np.count_nonzero(trips == 0)), "no_trip_pct": 100.0 * np.count_nonzero(trips == 0) / n,
            "stalled_steps": int(tot["stalled_steps"]), "stalled_pct": 100.0 * tot["stalled_steps"] / robot_steps,
            "stuck": int(np.count_nonzero(stuck)),
            **{f"contacts_{k}": int(m["contacts"][k]) for k in CONTACT_KINDS},
            **{f"contacts_{k}_per_1k": 1000.0 * m["contacts"][k] / robot_steps for k in CONTACT_KINDS},
            "depleted": int(tot["depleted"]), "charges": int(tot["charges"]),
            "min_battery": float(tot["min_battery"]), "check": bool(story_ok(m)[0]),
        })
    except Exception as e:  # a failed run is a row, the suite goes on
        row.update({"status": "error", "error": " ".join(f"{type(e).__name__}: {e}".split())})
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


def execute(task_list: Sequence[SuiteTask], *, workers: int = 1, dask: str | None = None,
            progress: Callable[[int, int], None] | None = None) -> Iterator[tuple[SuiteTask, dict]]:
    """Yield ``(task, row)`` as runs finish: inline (``workers=1``), on a process pool, or on Dask
    (``dask="local"`` or a scheduler address), with the sweep's executors."""
    from . import sweep

    if dask:
        it = sweep.run_dask(task_list, dask, workers, runner=run_one)
    elif workers > 1:
        it = sweep.run_process_pool(task_list, workers, runner=run_one)
    else:
        it = sweep.run_inline(task_list, runner=run_one)
    for k, (t, row) in enumerate(it, 1):
        if row.get("status") != "ok" and "robots" not in row:  # an executor's own error row
            row = {"robots": t.robots, "obstacles": t.obstacles, "seed": t.seed, "steps": t.steps,
                   "status": "error", "error": row.get("error", "")}
        if progress is not None:
            progress(k, len(task_list))
        yield t, row


def run_suite(task_list: Sequence[SuiteTask], **kw) -> list[dict]:
    """All rows, in task order."""
    order = {t.key: k for k, t in enumerate(task_list)}
    rows = [(order[t.key], row) for t, row in execute(task_list, **kw)]
    return [row for _, row in sorted(rows, key=lambda kr: kr[0])]


def table(rows: Sequence[dict]) -> list[dict]:
    """One row per size (in first-seen order): means over seeds, except ``stuck`` and
    ``depleted`` (totals over seeds) and the percentages (of all robots / robot-steps / runs)."""
    groups: dict[tuple[int, int], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["robots"], r["obstacles"]), []).append(r)
    out = []
    for (nr, no), rs in groups.items():
        ok = [r for r in rs if r["status"] == "ok"]
        t: dict[str, Any] = {"size": f"{nr} x {no}", "robots": nr, "obstacles": no, "runs": len(rs),
                             "errors": len(rs) - len(ok)}
        if ok:
            robots = nr * len(ok)
            robot_steps = sum(nr * r["steps"] for r in ok)
            t["trips_per_robot"] = sum(r["trips"] for r in ok) / robots
            t["no_trip_pct"] = 100.0 * sum(r["no_trip"] for r in ok) / robots
            t["stalled_pct"] = 100.0 * sum(r["stalled_steps"] for r in ok) / robot_steps
            t["stuck"] = sum(r["stuck"] for r in ok)
            t["stuck_pct"] = 100.0 * t["stuck"] / robots
            for k in CONTACT_KINDS:
                t[f"contacts_{k}_per_1k"] = 1000.0 * sum(r[f"contacts_{k}"] for r in ok) / robot_steps
                t[f"contacts_{k}"] = sum(r[f"contacts_{k}"] for r in ok)
            t["depleted"] = sum(r["depleted"] for r in ok)
            t["check_pct"] = 100.0 * sum(bool(r["check"]) for r in ok) / len(ok)
        out.append(t)
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if v == 0:
            return "0"
        return f"{v:.2f}" if abs(v) < 100 else f"{v:.0f}"
    return str(v)


def markdown(trows: Sequence[dict]) -> str:
    """The per-size table as Markdown."""
    heads = [h for _, h in TABLE_COLUMNS]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for t in trows:
        lines.append("| " + " | ".join(_fmt(t.get(k, "")) for k, _ in TABLE_COLUMNS) + " |")
    return "\n".join(lines)


def write_csv(rows: Sequence[dict], path, columns: Sequence[str]) -> None:
    """Rows as CSV (written whole, then renamed into place)."""
    import csv
    import os

    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (round(v, 6) if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)


def plot(trows: Sequence[dict], path, title: str = "navigation suite", baseline: Sequence[dict] | None = None) -> None:
    """Bar charts, one panel per measure, one bar group per size; ``baseline`` (an earlier
    table) is drawn beside the current bars for comparison."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    panels = [("trips_per_robot", "trips per robot", None), ("stalled_pct", "% of robot-steps stalled", 5.0),
              ("stuck_pct", "% of robots stuck (last 1,000 steps)", 1.0),
              ("contacts_robot_robot_per_1k", "robot-robot contacts / 1k robot-steps", None),
              ("contacts_robot_obstacle_per_1k", "robot-obstacle contacts / 1k robot-steps", None),
              ("contacts_robot_wall_per_1k", "robot-wall contacts / 1k robot-steps", None)]
    sizes = [t["size"] for t in trows]
    x = np.arange(len(sizes))
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), constrained_layout=True)
    w = 0.38 if baseline else 0.7
    for ax, (key, label, target) in zip(axes.ravel(), panels):
        cur = [t.get(key, math.nan) for t in trows]
        if baseline:
            base = {b["size"]: b.get(key, math.nan) for b in baseline}
            ax.bar(x - w / 2, [base.get(s, math.nan) for s in sizes], w, color="#bbbbbb", label="before")
            ax.bar(x + w / 2, cur, w, color="#3b6fb6", label="now")
        else:
            ax.bar(x, cur, w, color="#3b6fb6")
        if target is not None:
            ax.axhline(target, color="#c0392b", lw=1, ls="--", label=f"target < {target:g}")
        shown = cur + ([base.get(s, math.nan) for s in sizes] if baseline else [])
        if all(v == 0 for v in shown):  # nothing to draw: say so instead of an empty axis
            ax.set_ylim(0.0, 1.0)
            ax.text(0.5, 0.5, "0 in every row", transform=ax.transAxes, ha="center", va="center", fontsize=11,
                    color="#3b6fb6")
        ax.set_title(label, fontsize=10)
        ax.set_xticks(x, sizes, rotation=30, fontsize=8)
        ax.set_xlabel("robots x obstacles", fontsize=8)
        if baseline or target is not None:
            ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def dumps_table(trows: Sequence[dict]) -> str:
    return json.dumps(list(trows), indent=1, sort_keys=True)


__all__ = ["SIZES", "SEEDS", "STEPS", "SuiteTask", "tasks", "build_level", "run_one", "execute", "run_suite",
           "table", "markdown", "write_csv", "plot"]
