"""Running one task, in whichever process runs it: this one, a pool worker or a Dask worker.

:func:`run_task` runs one :class:`~pfarena.sweep.spec.Task` headless and returns its row (an error
row when the run fails); :func:`run_chunk` runs a :class:`Chunk` of tasks (``--batch``), sharing
level parsing and free-space grids; :func:`chunk_size` and :func:`make_chunks` cut a plan into
chunks. The pool workers' initializer (ignore Ctrl-C, exit with the sweep's process) is here too.
The functions sent to worker processes are importable by their qualified names.
"""

from __future__ import annotations

import json
import os
import signal
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator, Sequence

from ..level import parse_level
from .spec import Task, _sha
from .tables import METRICS

Runner = Callable[[Task], dict]


def _one_line(e: BaseException) -> str:
    msg = " ".join(str(e).split()) or "(no message)"
    return f"{type(e).__name__}: {msg}"[:500]


def run_task(task: Task, levels: dict | None = None, grids=None) -> dict:
    """Run one task headless and return ``{"key", "status", "error", <METRICS>, "wall_s"}``.

    Never raises for a failing run: the exception becomes ``status="error"`` and a one-line
    ``error`` (the metrics are then None). KeyboardInterrupt is not caught. ``levels`` (level JSON
    -> parsed level) and ``grids`` (a :class:`pfarena.batch.GridPool`) let runs of a batch share
    what they can (:func:`run_chunk`); the row is the same either way.
    """
    t0 = time.perf_counter()
    try:
        from ..sim import Simulation

        level = levels.get(task.level_json) if levels is not None else None
        if level is None:
            level = parse_level(json.loads(task.level_json))
            if levels is not None:
                levels[task.level_json] = level
        controller = None
        if task.controller:
            from ..controllers.loader import make_controller

            controller = make_controller(task.controller, level)
        sim = Simulation(level, seed=task.seed, controller=controller,
                         grid=grids(level) if grids is not None else None)
        step = sim.step
        for _ in range(task.steps):
            step()
        m = sim.metrics()
        tot, con = m["totals"], m["contacts"]
        row = {"key": task.key, "status": "ok", "error": "",
               "trips": tot["trips"], "goal_arrivals": tot["goal_arrivals"], "home_arrivals": tot["home_arrivals"],
               "charges": tot["charges"], "depleted": tot["depleted"], "min_battery": tot["min_battery"],
               "contacts": tot["contacts"], "contacts_robot_robot": con["robot_robot"],
               "contacts_robot_obstacle": con["robot_obstacle"], "contacts_robot_wall": con["robot_wall"],
               "stalled_steps": tot["stalled_steps"],
               "time_stalled": round(tot["stalled_steps"] * level.run.dt, 9),
               "distance": tot["distance"], "sim_time": m["time"]}
    except Exception as e:  # a failed run is recorded, the sweep goes on
        row = {"key": task.key, "status": "error", "error": _one_line(e), **{k: None for k in METRICS}}
    row["wall_s"] = round(time.perf_counter() - t0, 4)
    return row


def run_chunk(chunk: "Chunk", runner: Runner | None = None) -> list[dict]:
    """Run a chunk of tasks one after another in this process and return their rows in order.

    With the default runner the runs share each distinct level's parsing and each geometry's
    free-space grid (:mod:`pfarena.batch`), also across the chunks one worker process runs; a
    custom ``runner`` is called per task. Rows are the same as :func:`run_task` gives one by one."""
    if runner is not None and runner is not run_task:
        rows = []
        for t in chunk.tasks:
            try:
                rows.append(runner(t))
            except Exception as e:  # a runner other than run_task may raise: that run's error row only
                rows.append(_error_row(t, e))
        return rows
    from .. import sweep as package  # the grids are kept in pfarena.sweep._WORKER_GRIDS
    from ..batch import GridPool

    if package._WORKER_GRIDS is None:
        package._WORKER_GRIDS = GridPool()
    levels: dict = {}
    return [run_task(t, levels, package._WORKER_GRIDS) for t in chunk.tasks]


@dataclass(frozen=True)
class Chunk:
    """Tasks that go to one worker together (``--batch``); ``key`` names the chunk for Dask."""

    tasks: tuple[Task, ...]

    @property
    def key(self) -> str:
        return _sha("".join(t.key for t in self.tasks))


def chunk_size(n_tasks: int, workers: int) -> int:
    """The default ``--batch``: about four chunks per worker (so the workers stay evenly busy and a
    Ctrl-C keeps most finished runs), at most 16 runs each."""
    return max(1, min(16, -(-n_tasks // (4 * max(1, workers)))))


def make_chunks(tasks: Sequence[Task], size: int) -> list[Chunk]:
    """``tasks`` in plan order, cut into chunks of ``size`` (the last may be shorter)."""
    size = max(1, int(size))
    return [Chunk(tuple(tasks[i:i + size])) for i in range(0, len(tasks), size)]


def _chunked(stream: Iterable) -> Iterator[tuple[Task, dict]]:
    """(chunk, rows) from an executor -> (task, row) per run. An executor's error row for a whole
    chunk (a worker died, the chunk did not pickle) becomes an error row for each of its runs."""
    for chunk, rows in stream:
        if isinstance(rows, dict):  # _error_row of the chunk
            for t in chunk.tasks:
                yield t, {**rows, "key": t.key}
        else:
            yield from zip(chunk.tasks, rows)


def _error_row(task: Task, e: BaseException) -> dict:
    return {"key": task.key, "status": "error", "error": _one_line(e), **{k: None for k in METRICS}, "wall_s": None}


def _ignore_sigint() -> None:  # pool worker initializer: Ctrl-C is the parent's business
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _exit_with_parent(parent_pid: int) -> None:
    """Pool worker initializer: ignore Ctrl-C (the parent's business) and exit as soon as the
    sweep's process ``parent_pid`` is gone, however it ended (SIGKILL included), so a pool never
    outlives its sweep. On Linux a pidfd wakes a watcher thread at once; elsewhere the thread
    checks every second."""
    import threading

    _ignore_sigint()

    def watch() -> None:
        fd = None
        try:
            fd = os.pidfd_open(parent_pid)
        except (AttributeError, OSError):
            pass
        if fd is not None:
            import select

            select.select([fd], [], [])  # readable when the process has ended
            os._exit(1)
        while True:
            try:
                os.kill(parent_pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except OSError:
                pass
            time.sleep(1.0)

    threading.Thread(target=watch, name="pfarena-parent-watch", daemon=True).start()
