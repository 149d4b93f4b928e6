"""Parameter studies: the cartesian product of parameter values x seeds x levels, run headless.

The pieces, in the order the ``pfarena sweep`` command uses them:

* :func:`parse_set` / :func:`parse_seeds` read the value syntax (``field.beta=10:60:6``,
  ``field.obstacle_amplitude=5,10,20``, seeds ``0:8``), see docs/sweep.md;
* :func:`plan` builds one :class:`Task` per (level, combination, seed) and validates every
  combination through :meth:`pfarena.level.Level.with_overrides` before anything runs;
* :func:`run_sweep` runs the tasks on an executor (in process, a local process pool, or a Dask
  cluster), appends each finished row to an fsynced JSONL journal, skips tasks whose key the
  journal already holds, and rebuilds ``runs.csv`` (and ``runs.parquet``) atomically at the end,
  also when interrupted;
* :func:`plot_summary` draws a heatmap over two parameters and metric-vs-parameter lines.

A task's key is the SHA-256 of the canonical JSON of the level *after* the overrides (so it
contains them), the seed and the step count: the same run is never computed twice in one
output directory, whichever command asked for it.

This module never prints; the CLI (:mod:`pfarena.cli.sweep`) reports.
"""

from __future__ import annotations

import csv
import functools
import glob as _glob
import hashlib
import io
import itertools
import json
import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

from .level import PARAM_INDEX, SECTIONS, Level, LevelError, load_level, parse_level

JOURNAL = "journal.jsonl"
RUNS_CSV = "runs.csv"
RUNS_PARQUET = "runs.parquet"
SPEC_JSON = "sweep.json"
LOCK = ".sweep.lock"

#: Metric columns of a row, in table order. Counts are totals over the level's robots.
METRICS: tuple[str, ...] = (
    "trips",  # goal -> home round trips completed, all robots
    "goal_arrivals",
    "home_arrivals",
    "charges",  # charging sessions begun
    "depleted",  # robots whose battery ran flat
    "min_battery",  # lowest battery of any robot at any step, percent
    "contacts",  # physical contacts of all kinds (a robot-robot pair counts once)
    "contacts_robot_robot",
    "contacts_robot_obstacle",
    "contacts_robot_wall",
    "stalled_steps",  # robot-steps spent stalled
    "time_stalled",  # stalled_steps * dt, robot-seconds
    "distance",  # distance travelled, summed over robots, world units (as in `play --metrics`)
    "sim_time",  # simulated seconds
)
#: Metric columns renamed since a journal may have been written: new name -> old name.
RENAMED_FROM = {"distance": "path_length"}
#: Columns before the parameter columns.
ID_COLUMNS = ("key", "level", "level_file", "level_hash", "n_robots", "seed", "steps")
STATUS_COLUMNS = ("status", "error")

_MAX_VALUES = 100_000
#: Most runs one sweep may plan (levels x combinations x seeds), checked before the plan is built.
MAX_RUNS = 1_000_000
#: The names a sweep writes in its output directory (plots: ``heatmap_*.png``, ``lines_*.png``).
OWN_NAMES = (JOURNAL, RUNS_CSV, RUNS_PARQUET, SPEC_JSON, LOCK, "levels")
OWN_GLOBS = ("heatmap_*.png", "lines_*.png")


class SweepSpecError(ValueError):
    """A sweep specification that cannot be read (bad --set/--seeds syntax, no levels...)."""


# --------------------------------------------------------------------------------------------
# Value syntax
# --------------------------------------------------------------------------------------------


def _number(text: str) -> Any:
    """``"3"`` -> 3, ``"2.5"``/``"1e-3"`` -> float; anything else stays a string (the loader judges it)."""
    t = text.strip()
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        return t


def _tidy(v: float) -> Any:
    """Round away linspace noise (0.30000000000000004 -> 0.3); whole floats become ints."""
    v = float(f"{v:.12g}")
    return int(v) if v.is_integer() and abs(v) < 2**53 else v


def parse_values(key: str, text: str) -> list:
    """The values of one ``--set KEY=TEXT``.

    * ``a:b:n`` -- ``n`` evenly spaced values from ``a`` to ``b`` inclusive (numeric parameters);
    * ``a,b,c`` -- exactly these values;
    * ``a`` -- one value.

    Whole numbers come out as ``int`` (so ``physics.substeps=0:8:5`` gives 0, 2, 4, 6, 8). Values
    are not range-checked here: :func:`plan` hands them to the level loader, whose message is the
    one a user sees. Duplicates are dropped, order is kept.
    """
    p = PARAM_INDEX.get(key)
    text = text.strip()
    if not text:
        raise SweepSpecError(f"--set {key}=: no value given")
    if p is not None and p.kind == "choice":
        vals: list = [t.strip() for t in text.split(",")]
    elif ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise SweepSpecError(f"--set {key}={text}: a range is START:STOP:COUNT (COUNT values, both ends "
                                 f"included), got {len(parts)} part(s)")
        a, b, n = (_number(x) for x in parts)
        if isinstance(a, str) or isinstance(b, str):
            raise SweepSpecError(f"--set {key}={text}: START and STOP must be numbers")
        if not isinstance(n, int) or n < 1 or n > _MAX_VALUES:
            raise SweepSpecError(f"--set {key}={text}: COUNT must be a whole number from 1 to {_MAX_VALUES}, "
                                 f"got {parts[2]!r}")
        if not (math.isfinite(a) and math.isfinite(b)):
            raise SweepSpecError(f"--set {key}={text}: START and STOP must be finite")
        vals = [_tidy(a)] if n == 1 else [_tidy(a + (b - a) * i / (n - 1)) for i in range(n)]
    else:
        vals = [_number(t) for t in text.split(",")]
    if any(v == "" for v in vals):
        raise SweepSpecError(f"--set {key}={text}: empty value in the list")
    return list({(type(v), v): v for v in vals}.values())  # first of each (type, value), in order


def parse_set(text: str) -> tuple[str, list]:
    """``"field.beta=10:60:6"`` -> ``("field.beta", [10, 20, 30, 40, 50, 60])``."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SweepSpecError(f"--set {text!r}: expected SECTION.KEY=VALUES, e.g. field.beta=10:60:6")
    if key == "run.seed":
        raise SweepSpecError("--set run.seed: use --seeds to choose the seeds")
    return key, parse_values(key, value)


def parse_seeds(text: str) -> list[int]:
    """``"0:8"`` -> 0..7 (stop excluded, like ``range``); ``"1,5,9"`` -> those; ``"3"`` -> [3].

    The size of a range is checked before it is expanded: at most 100,000 seeds, each a valid
    ``run.seed``; anything else is a :class:`SweepSpecError` (one line)."""
    t = text.strip()
    p = PARAM_INDEX["run.seed"]
    lo, hi = int(p.minimum), int(p.maximum)
    shown = text if len(text) <= 60 else text[:60] + "..."
    if len(t) > 64 * _MAX_VALUES:
        raise SweepSpecError(f"--seeds: {len(t)} characters, more than {_MAX_VALUES} seeds can take")
    try:
        if ":" in t:
            a, b = (int(x) for x in t.split(":"))
            for s in (a, b - 1):
                if b > a and not lo <= s <= hi:
                    raise SweepSpecError(f"--seeds {shown}: seed {s} is outside {lo}..{hi}")
            if b - a > _MAX_VALUES:
                raise SweepSpecError(f"--seeds {shown}: {b - a} seeds, more than the limit of {_MAX_VALUES}")
            seeds = list(range(a, b))
        else:
            parts = t.split(",")
            if len(parts) > _MAX_VALUES:
                raise SweepSpecError(f"--seeds {shown}: {len(parts)} seeds, more than the limit of {_MAX_VALUES}")
            seeds = [int(x) for x in parts]
    except ValueError as e:
        if isinstance(e, SweepSpecError):
            raise
        raise SweepSpecError(f"--seeds {shown!r}: expected START:STOP (STOP excluded) or a,b,c of whole "
                             "numbers") from None
    if not seeds:
        raise SweepSpecError(f"--seeds {shown}: START:STOP gives no seed (STOP is excluded)")
    for s in seeds:
        if not lo <= s <= hi:
            raise SweepSpecError(f"--seeds {shown}: seed {s} is outside {lo}..{hi}")
    return list(dict.fromkeys(seeds))


# --------------------------------------------------------------------------------------------
# Levels
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LevelSource:
    """One level of a sweep: ``file`` is where it came from ("" for generated ones)."""

    level: Level
    file: str = ""


def load_sources(path: str | None = None, patterns: Sequence[str] = ()) -> list[LevelSource]:
    """LEVEL plus the files matched by each ``--levels`` glob (sorted, deduplicated).

    A bad file raises LevelError with ``.file`` set; a pattern matching nothing raises SweepSpecError.
    """
    files: list[str] = [path] if path else []
    for pat in patterns:
        hits = sorted(_glob.glob(pat))
        if not hits:
            raise SweepSpecError(f"--levels {pat!r}: matches no file")
        files.extend(h for h in hits if not os.path.isdir(h))  # a FIFO or device is refused by the reader
    out = []
    for f in dict.fromkeys(files):
        try:
            out.append(LevelSource(load_level(f), f))
        except LevelError as e:
            e.file = f
            raise
    return out


def random_sources(n: int, *, n_robots: int = 5, n_obstacles: int = 6, seed: int = 0,
                   size: float | None = None, base: Level | None = None) -> list[LevelSource]:
    """``n`` random layouts from :func:`pfarena.generate.random_level`, with seeds ``seed .. seed+n-1``.

    With ``base``, every layout takes base's parameter sections (field, controller, battery,
    physics, run), so a sweep judges base's parameters on many layouts. Raises
    :class:`pfarena.generate.GenerateError` when the layout does not fit.
    """
    from .generate import random_level

    bd = base.to_dict() if base is not None else None
    out = []
    for k in range(n):
        lv = random_level(n_robots, n_obstacles, seed + k, size=size)
        if bd is not None:
            d = lv.to_dict()
            for sec in SECTIONS:
                d[sec] = bd[sec]
            lv = parse_level(d)
        out.append(LevelSource(lv, ""))
    return out


# --------------------------------------------------------------------------------------------
# Planning
# --------------------------------------------------------------------------------------------


def canonical_json(level: Level) -> str:
    """The level as compact JSON with sorted keys: equal levels give equal text."""
    return json.dumps(level.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Task:
    """One run: a level (after overrides) and a seed, for ``steps`` control steps.

    ``level_json`` is the canonical JSON of the level with the overrides applied; ``params`` the
    swept ``(section.key, value)`` pairs as validated by the loader (``10`` for a float parameter
    becomes ``10.0``); ``key`` the SHA-256 hex digest that identifies the run in the journal.
    """

    key: str
    level_json: str
    level_name: str
    level_file: str
    level_hash: str
    n_robots: int
    params: tuple[tuple[str, Any], ...]
    seed: int
    steps: int
    controller: str = ""  # MODULE:CLASS or /abs/FILE.py:CLASS; "" is the level's field controller

    def ident(self) -> dict:
        """The row's identifying columns (everything but the metrics and status)."""
        d = {"key": self.key, "level": self.level_name, "level_file": self.level_file,
             "level_hash": self.level_hash, "n_robots": self.n_robots, "seed": self.seed, "steps": self.steps}
        if self.controller:
            d["controller"] = self.controller
        d.update(self.params)
        return d


def task_key(level_json: str, seed: int, steps: int, controller: str = "") -> str:
    """SHA-256 of (level JSON after overrides, seed, steps, pfarena version, and the controller
    with its file's contents when one is given): a resumed sweep never reuses results computed by
    another version of the simulator or of the controller."""
    from . import __version__

    d = {"level": level_json, "seed": int(seed), "steps": int(steps), "pfarena": __version__}
    if controller:
        d["controller"] = controller
        where = controller.rpartition(":")[0]
        if where.endswith(".py") and os.path.isfile(where):
            with open(where, "rb") as fh:
                d["controller_sha256"] = hashlib.sha256(fh.read()).hexdigest()
    return _sha(json.dumps(d, sort_keys=True))


def grid_size(grid: Sequence[tuple[str, Sequence]]) -> int:
    return math.prod(len(v) for _, v in grid)


def plan(sources: Sequence[LevelSource], grid: Sequence[tuple[str, Sequence]], seeds: Sequence[int] | None = None,
         steps: int | None = None, controller: str = "") -> list[Task]:
    """Every (level, combination, seed) as a Task, in a fixed order (levels, then combinations
    with the last ``--set`` varying fastest, then seeds).

    Every combination is applied to every level with ``Level.with_overrides`` first, so an unknown
    key ("did you mean ...?") or a value out of range raises :class:`pfarena.level.LevelError` (with ``.file``
    naming the offending ``--set``) before any run starts. ``seeds=None`` uses each level's
    ``run.seed``; ``steps=None`` each (overridden) level's ``run.steps``. ``controller``
    (``MODULE:CLASS`` or an absolute ``FILE.py:CLASS``) drives every run instead of the field.
    """
    keys = [k for k, _ in grid]
    if "run.seed" in keys:
        raise SweepSpecError("--set run.seed: use --seeds to choose the seeds")
    dup = {k for k in keys if keys.count(k) > 1}
    if dup:
        raise SweepSpecError(f"--set {sorted(dup)[0]}: given more than once (list all values in one --set)")
    if not sources:
        raise SweepSpecError("no level to sweep: give LEVEL, --levels or --random")
    total = len(sources) * grid_size(grid) * (len(seeds) if seeds is not None else 1)
    if total > MAX_RUNS:
        raise SweepSpecError(f"{total:,} runs planned ({len(sources)} level(s) x {grid_size(grid):,} combination(s) "
                             f"x {len(seeds) if seeds is not None else 1:,} seed(s)), over the limit of "
                             f"{MAX_RUNS:,} runs per sweep; split the sweep")
    tasks: list[Task] = []
    seen: set[str] = set()
    combos = list(itertools.product(*(v for _, v in grid)))
    for src in sources:
        base = src.level
        base_hash = _sha(canonical_json(base))[:12]
        for combo in combos:
            ov = dict(zip(keys, combo))
            try:
                lv = base.with_overrides(ov) if ov else base
            except LevelError as e:
                e.file = "--set" if e.path in ov else (src.file or base.name)
                raise
            params = tuple((k, getattr(getattr(lv, k.split(".")[0]), k.split(".")[1])) for k in keys)
            text = canonical_json(lv)
            n = lv.run.steps if steps is None else int(steps)
            for seed in (seeds if seeds is not None else [lv.run.seed]):
                key = task_key(text, seed, n, controller)
                if key in seen:  # e.g. --set 1,1.0 or a level listed twice
                    continue
                seen.add(key)
                tasks.append(Task(key, text, base.name, src.file, base_hash, len(base.robots), params,
                                  int(seed), n, controller))
    return tasks


# --------------------------------------------------------------------------------------------
# Running one task (in a worker)
# --------------------------------------------------------------------------------------------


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
        from .sim import Simulation

        level = levels.get(task.level_json) if levels is not None else None
        if level is None:
            level = parse_level(json.loads(task.level_json))
            if levels is not None:
                levels[task.level_json] = level
        controller = None
        if task.controller:
            from .controllers.loader import make_controller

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


_WORKER_GRIDS = None  # a worker process's grids, kept across the chunks it runs


def run_chunk(chunk: "Chunk", runner: Runner | None = None) -> list[dict]:
    """Run a chunk of tasks one after another in this process and return their rows in order.

    With the default runner the runs share each distinct level's parsing and each geometry's
    free-space grid (:mod:`pfarena.batch`), also across the chunks one worker process runs; a
    custom ``runner`` is called per task. Rows are the same as :func:`run_task` gives one by one."""
    global _WORKER_GRIDS
    if runner is not None and runner is not run_task:
        rows = []
        for t in chunk.tasks:
            try:
                rows.append(runner(t))
            except Exception as e:  # a runner other than run_task may raise: that run's error row only
                rows.append(_error_row(t, e))
        return rows
    from .batch import GridPool

    if _WORKER_GRIDS is None:
        _WORKER_GRIDS = GridPool()
    levels: dict = {}
    return [run_task(t, levels, _WORKER_GRIDS) for t in chunk.tasks]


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


# --------------------------------------------------------------------------------------------
# Executors: each yields (task, row) as runs finish
# --------------------------------------------------------------------------------------------

Runner = Callable[[Task], dict]


def run_inline(tasks: Sequence[Task], runner: Runner = run_task) -> Iterator[tuple[Task, dict]]:
    """In this process, one after another (``--workers 1``)."""
    for t in tasks:
        try:
            row = runner(t)
        except Exception as e:  # a runner other than run_task may raise
            row = _error_row(t, e)
        yield t, row


def run_process_pool(tasks: Sequence[Task], workers: int, runner: Runner = run_task,
                     max_restarts: int = 3) -> Iterator[tuple[Task, dict]]:
    """On a local ``concurrent.futures.ProcessPoolExecutor`` of ``workers`` processes
    (forkserver start method where available), at most ``2 * workers`` runs submitted at a time.

    Workers ignore SIGINT and exit by themselves when this process dies (even by SIGKILL, see
    ``_exit_with_parent``); when the consumer stops (Ctrl-C, an error) queued runs are cancelled
    and the workers terminated. A worker process that dies (a crash in native code, the OOM
    killer) breaks the pool: the runs in flight at that moment get error rows (the culprit cannot
    be told from its neighbours; ``--retry-errors`` runs them again) and a new pool takes the rest,
    up to ``max_restarts`` times, after which the remaining runs get error rows too.
    """
    import multiprocessing as mp
    from collections import deque
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    methods = mp.get_all_start_methods()
    ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")

    def new_pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_exit_with_parent,
                                   initargs=(os.getpid(),))

    window = 2 * workers
    queue = deque(tasks)
    inflight: dict = {}
    ex = new_pool()
    restarts = 0
    broken = False
    clean = False
    try:
        while queue or inflight:
            while queue and len(inflight) < window and not broken:
                t = queue.popleft()
                try:
                    inflight[ex.submit(runner, t)] = t
                except BrokenProcessPool:
                    queue.appendleft(t)
                    broken = True
            if broken and not inflight:
                ex.shutdown(wait=True)
                restarts += 1
                if restarts > max_restarts:
                    err = RuntimeError(f"worker processes died {restarts} times; not restarting the pool")
                    while queue:
                        t = queue.popleft()
                        yield t, _error_row(t, err)
                    break
                ex, broken = new_pool(), False
                continue
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for f in done:
                t = inflight.pop(f)
                try:
                    row = f.result()
                except BrokenProcessPool as e:
                    broken = True
                    row = _error_row(t, RuntimeError(f"a worker process died while this run was in flight ({e})"))
                except Exception as e:  # the result or the task did not pickle, ...
                    row = _error_row(t, e)
                yield t, row
        clean = True
    finally:
        if clean:
            ex.shutdown(wait=True)
        else:
            procs = dict(getattr(ex, "_processes", None) or {})  # shutdown() forgets them
            ex.shutdown(wait=False, cancel_futures=True)
            for p in list(procs.values()):
                try:
                    p.terminate()
                except Exception:  # already gone
                    pass
            for p in list(procs.values()):
                p.join(timeout=5)


class _Closing:
    """An iterator that also closes the executor stream it reads (``run_sweep`` closes it at once on
    Ctrl-C, so queued runs are cancelled and workers stopped)."""

    def __init__(self, it: Iterator, inner: Iterable):
        self._it, self._inner = it, inner

    def __iter__(self):
        return self

    def __next__(self):
        return next(self._it)

    def close(self) -> None:
        for s in (self._it, self._inner):
            close = getattr(s, "close", None)
            if close:
                close()


class _sigint_ignored:
    """Ignore SIGINT inside the block (main thread only; elsewhere a no-op)."""

    def __enter__(self):
        import threading

        self.old = None
        if threading.current_thread() is threading.main_thread():
            self.old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        return self

    def __exit__(self, *exc) -> bool:
        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)
        return False


def dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


class DaskMissing(RuntimeError):
    """dask.distributed is not installed."""


def run_dask(tasks: Sequence[Task], address: str, workers: int | None = None,
             runner: Runner = run_task, info: dict | None = None) -> Iterator[tuple[Task, dict]]:
    """On a Dask cluster: ``address="local"`` starts a LocalCluster on 127.0.0.1 (``workers``
    processes, default the CPU count, one thread each, no dashboard) for the sweep; any other
    address (``tcp://host:8786``) connects to a running scheduler whose workers can import pfarena."""
    try:
        import logging

        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise DaskMissing("--dask needs dask.distributed: pip install 'pfarena[dask]'") from None
    cluster = None
    client = None
    futs: list = []
    try:
        if address == "local":
            # The worker processes inherit an ignored SIGINT (it survives exec), so Ctrl-C reaches
            # only this process, which then cancels the runs and closes the cluster.
            with _sigint_ignored():
                cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                       processes=True, host="127.0.0.1", dashboard_address=None,
                                       silence_logs=logging.CRITICAL)
            client = Client(cluster)
        else:
            try:
                client = Client(address, timeout="10s")
            except (OSError, TimeoutError) as e:
                raise RuntimeError(f"--dask {address}: cannot reach the scheduler ({_one_line(e)})") from None
        if info is not None:
            try:
                sched = client.scheduler_info(n_workers=-1)  # newer dask lists only 5 by default
            except TypeError:
                sched = client.scheduler_info()
            n = len(sched.get("workers", {}))
            info["executor"] = f"dask {client.scheduler.address} ({n} worker{'s' if n != 1 else ''})"
        by_key = {t.key: t for t in tasks}
        futs = client.map(runner, list(tasks), key=[f"pfarena-run-{t.key}" for t in tasks], pure=False)
        for f in as_completed(futs):
            t = by_key[f.key[len("pfarena-run-"):]]
            try:
                row = f.result()
            except Exception as e:  # a worker died, or the task could not be deserialised
                row = _error_row(t, e)
            yield t, row
    finally:
        if client is not None:
            try:
                if futs:
                    client.cancel(futs)
                client.close()
            except Exception:
                pass
        if cluster is not None:
            try:
                cluster.close()
            except Exception:
                pass


# --------------------------------------------------------------------------------------------
# The journal and the tables
# --------------------------------------------------------------------------------------------


class Journal:
    """Append-only JSONL of finished rows in ``DIR/journal.jsonl``; each line fsynced.

    A line cut short by a crash is ignored on reading; for a key written twice the last line wins.
    """

    def __init__(self, out_dir: str | os.PathLike):
        self.path = Path(out_dir) / JOURNAL
        self.rows: dict[str, dict] = {}
        self.bad_lines = 0
        if os.path.lexists(self.path):
            with _open_own(self.path, os.O_RDONLY, "rb") as fh:
                for raw in fh:
                    try:
                        row = json.loads(raw)
                        self.rows[row["key"]] = row
                    except (ValueError, KeyError, TypeError):
                        self.bad_lines += 1
        self._fh = None

    def append(self, row: dict) -> None:
        from .output import signals_deferred

        # Ctrl-C between the write and the bookkeeping would leave a row on disk that the final
        # table leaves out: the signal waits until both are done.
        with signals_deferred():
            self._append(row)

    def _append(self, row: dict) -> None:
        try:
            if self._fh is None:
                self._fh = _open_own(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT, "a+b")
                # a torn last line from a crash must not swallow the next row
                end = self._fh.seek(0, os.SEEK_END)
                if end > 0:
                    self._fh.seek(end - 1)
                    if self._fh.read(1) != b"\n":
                        self._fh.write(b"\n")
            self._fh.write(json.dumps(row, sort_keys=True, allow_nan=False).encode("utf-8") + b"\n")
            self._fh.flush()
            os.fsync(self._fh.fileno())
        except OSError as e:
            if e.filename is None:  # a full disk: name the journal
                e.filename = str(self.path)
            raise
        self.rows[row["key"]] = row

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def table_rows(tasks: Sequence[Task], done: Mapping[str, dict]) -> list[dict]:
    """The finished rows of ``tasks``, in plan order: ident columns, parameters, status, metrics."""
    out = []
    for t in tasks:
        r = done.get(t.key)
        if r is None:
            continue
        row = t.ident()
        row["status"] = r.get("status", "error")
        row["error"] = r.get("error", "")
        for k in METRICS:
            row[k] = r.get(k, r.get(RENAMED_FROM.get(k, "")))  # journals of older versions
        out.append(row)
    return out


def columns(param_keys: Sequence[str]) -> list[str]:
    return [*ID_COLUMNS, *param_keys, *STATUS_COLUMNS, *METRICS]


def _csv_cell(v: Any) -> str:
    """Numbers as ``repr``; text (level names, file names, ids, errors) through
    :func:`pfarena.textsafe.csv_text`, so a spreadsheet never runs it as a formula."""
    from .textsafe import csv_text

    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return csv_text(v)
    return str(v)


def write_tables(rows: Sequence[dict], param_keys: Sequence[str], out_dir: str | os.PathLike) -> list[Path]:
    """Write ``runs.csv`` (and ``runs.parquet`` when pyarrow imports) atomically; returns the paths."""
    from .output import AtomicFile

    out = Path(out_dir)
    cols = columns(param_keys)
    if any("controller" in r for r in rows):  # a sweep of a --controller: which one, after the ids
        cols.insert(len(ID_COLUMNS), "controller")
    buf = io.StringIO(newline="")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_csv_cell(r.get(c)) for c in cols])
    with AtomicFile(out / RUNS_CSV, "w", newline="", confined=True) as fh:
        fh.write(buf.getvalue())
    paths = [out / RUNS_CSV]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return paths
    data = {c: [r.get(c) for r in rows] for c in cols}
    for c in (*param_keys, *METRICS):  # a column of mixed ints and floats is a float column
        if any(isinstance(v, float) for v in data[c]) and all(isinstance(v, (int, float)) or v is None
                                                                for v in data[c]):
            data[c] = [None if v is None else float(v) for v in data[c]]
    table = pa.table(data)
    with AtomicFile(out / RUNS_PARQUET, "wb", confined=True) as fh:
        pq.write_table(table, fh)
    paths.append(out / RUNS_PARQUET)
    return paths


def read_csv_rows(path: str | os.PathLike) -> list[dict]:
    """runs.csv back as dicts of strings (empty string for missing values)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


# --------------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------------


@dataclass
class SweepResult:
    """What a sweep did: ``total`` runs planned, ``skipped`` already in the journal, ``ran`` now,
    ``errors`` rows with status error among the plan, ``interrupted`` if Ctrl-C stopped it."""

    total: int
    skipped: int
    ran: int
    errors: int
    rows: list[dict]
    tables: list[Path]
    interrupted: bool = False
    wall_s: float = 0.0
    executor: str = ""


class _DirLock:
    """An exclusive advisory lock on ``DIR/.sweep.lock`` (POSIX), so two sweeps never share a journal."""

    def __init__(self, out_dir: Path):
        self.path = out_dir / LOCK
        self.fh = None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:  # not POSIX: no lock
            return self
        self.fh = _open_own(self.path, os.O_RDWR | os.O_CREAT, "r+b")
        try:
            fcntl.flock(self.fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.close()
            self.fh = None
            raise RuntimeError(f"{self.path.parent}: another sweep is writing there now") from None
        return self

    def __exit__(self, *exc) -> bool:
        if self.fh is not None:
            self.fh.close()
        return False


def check_out(out_dir: str | os.PathLike) -> Path:
    """Check, without writing anything, that ``out_dir`` can take a sweep's output.

    Accepted: a path that does not exist yet (its first existing parent must be a directory), an
    empty directory, or a directory holding ``journal.jsonl`` (an earlier sweep's, to resume).
    Refused with :class:`pfarena.output.OutputError` (exit 2): a file, and a non-empty directory
    without a journal, so that a sweep never mixes its tables and plots into unrelated files.
    """
    from .output import OutputError

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a directory")
    if out.is_dir():
        names = set(OWN_NAMES)
        for pat in OWN_GLOBS:
            names.update(os.path.basename(p) for p in _glob.glob(os.path.join(_glob.escape(str(out)), pat)))
        for name in sorted(names):
            p = out / name
            if os.path.islink(p):
                raise OutputError(f"{p}: is a symbolic link; a sweep writes only real files inside its --out "
                                  "directory (remove the link)")
            if name != "levels" and p.exists() and not p.is_file():
                raise OutputError(f"{p}: is not a regular file; a sweep writes its own {name} there")
        if not (out / JOURNAL).is_file() and any(out.iterdir()):
            raise OutputError(f"{out}: not empty and not a sweep output directory (no {JOURNAL}); "
                              "choose another --out")
        return out
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{out}: cannot create it: {parent} is a file, not a directory")
            break
    return out


def prepare_out(out_dir: str | os.PathLike) -> Path:
    """Create the output directory after :func:`check_out`, with an empty ``journal.jsonl`` when it
    has none, so the directory is recognised as a sweep's (to resume) even if no run finished."""
    out = check_out(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _open_own(out / JOURNAL, os.O_RDONLY | os.O_CREAT, "rb").close()
    return out


def _open_own(path: Path, flags: int, mode: str):
    """Open a file the sweep owns in its output directory: never through a symbolic link, never a
    FIFO or device (no blocking open). Raises OutputError for either."""
    import stat

    from .output import OutputError

    try:
        fd = os.open(path, flags | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
                     | getattr(os, "O_CLOEXEC", 0), 0o666)
    except OSError as e:
        if e.errno == getattr(__import__("errno"), "ELOOP", -1) or os.path.islink(path):
            raise OutputError(f"{path}: is a symbolic link; a sweep writes only real files inside its --out "
                              "directory (remove the link)") from None
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OutputError(f"{path}: is not a regular file")
    if hasattr(os, "set_blocking"):
        os.set_blocking(fd, True)
    return open(fd, mode)


def pending_tasks(tasks: Sequence[Task], journal: Journal, retry_errors: bool = False) -> list[Task]:
    """The tasks whose key the journal lacks (or holds as an error, with ``retry_errors``)."""
    out = []
    for t in tasks:
        r = journal.rows.get(t.key)
        if r is None or (retry_errors and r.get("status") != "ok"):
            out.append(t)
    return out


def run_sweep(tasks: Sequence[Task], out_dir: str | os.PathLike, *, workers: int | None = None,
              dask: str | None = None, retry_errors: bool = False, runner: Runner = run_task,
              on_start: Callable[[int, int], None] | None = None,
              on_row: Callable[[Task, dict], None] | None = None, batch: int | None = None) -> SweepResult:
    """Run the tasks not yet in ``out_dir``'s journal and write the tables.

    ``workers``: 1 runs in this process, N > 1 on a local process pool (default ``os.cpu_count()``);
    ``dask``: ``"local"`` or a scheduler address (then ``workers`` sizes a LocalCluster).
    ``batch``: runs per chunk sent to a worker (:func:`run_chunk`; default :func:`chunk_size`);
    ``1`` sends every run alone. The table is the same for every ``batch``.
    ``on_start(total, to_run)`` is called once before the first run, ``on_row(task, row)`` after
    each. On KeyboardInterrupt the finished rows are kept, the tables rebuilt, and the result
    returned with ``interrupted=True``.
    """
    out = prepare_out(out_dir)
    param_keys = [k for k, _ in tasks[0].params] if tasks else []
    t0 = time.perf_counter()
    with _DirLock(out):
        journal = Journal(out)
        todo = pending_tasks(tasks, journal, retry_errors)
        skipped = len(tasks) - len(todo)
        if on_start:
            on_start(len(tasks), len(todo))
        workers = workers or os.cpu_count() or 1
        info: dict = {"executor": "none (nothing to run)"}
        size = chunk_size(len(todo), 1 if workers == 1 and not dask else workers) if batch is None else int(batch)
        units: Sequence = todo
        unit_runner: Runner = runner
        if size > 1:
            units = make_chunks(todo, size)
            unit_runner = run_chunk if runner is run_task else functools.partial(run_chunk, runner=runner)
        if not todo:
            stream: Iterable = ()
        elif dask:
            stream = run_dask(units, dask, workers if dask == "local" else None, unit_runner, info)
        elif workers == 1 or len(units) == 1:
            stream = run_inline(units, unit_runner)
            info["executor"] = "this process"
        else:
            n = min(workers, len(units))
            stream = run_process_pool(units, n, unit_runner)
            info["executor"] = f"process pool ({n} workers)"
        note = ""
        if size > 1:
            note = f", batches of up to {size} runs"  # after the executor's name, which Dask sets once started
            stream = _Closing(_chunked(stream), stream)
        ran = 0
        interrupted = False
        try:
            for t, row in stream:
                journal.append(row)
                ran += 1
                if on_row:
                    on_row(t, row)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            close = getattr(stream, "close", None)
            if close:
                close()  # cancel and stop workers now, not at garbage collection
            journal.close()
            rows = table_rows(tasks, journal.rows)
            tables = write_tables(rows, param_keys, out)
    errors = sum(1 for r in rows if r["status"] != "ok")
    return SweepResult(len(tasks), skipped, ran, errors, rows, tables, interrupted, time.perf_counter() - t0,
                       info["executor"] + note)


def write_spec(out_dir: str | os.PathLike, spec: dict) -> Path:
    """``DIR/sweep.json``: what was asked for (levels, grid, seeds, steps, the command line)."""
    from .output import AtomicFile

    path = Path(out_dir) / SPEC_JSON
    with AtomicFile(path, "w", confined=True) as fh:
        json.dump(spec, fh, indent=2, allow_nan=False, default=str)
        fh.write("\n")
    return path


# --------------------------------------------------------------------------------------------
# Summaries and plots
# --------------------------------------------------------------------------------------------


def _fnum(v: Any) -> float | None:
    if v is None or v == "":
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def replicate_table(rows: Sequence[dict], by: Sequence[str], metric: str) -> dict[tuple, dict[tuple, float]]:
    """``{values of by: {replicate: mean metric}}`` over the ok rows.

    A replicate is one (level_hash, seed) pair: the spread across replicates is the spread across
    seeds (and layouts, for multi-level sweeps). Parameters not in ``by`` are averaged within a
    replicate.
    """
    acc: dict[tuple, dict[tuple, list[float]]] = {}
    for r in rows:
        if r.get("status") != "ok":
            continue
        v = _fnum(r.get(metric))
        if v is None:
            continue
        g = tuple(r.get(k) for k in by)
        rep = (r.get("level_hash"), r.get("seed"))
        acc.setdefault(g, {}).setdefault(rep, []).append(v)
    return {g: {rep: sum(vs) / len(vs) for rep, vs in reps.items()} for g, reps in acc.items()}


def _stats(values: Iterable[float]) -> tuple[float, float, float, float, int]:
    v = list(values)
    n = len(v)
    mean = sum(v) / n
    std = math.sqrt(sum((x - mean) ** 2 for x in v) / n) if n > 1 else 0.0
    return mean, std, min(v), max(v), n


def param_values(tasks_or_rows: Sequence, key: str) -> list:
    """The distinct values of a parameter, in plan order."""
    out: list = []
    for t in tasks_or_rows:
        v = dict(t.params)[key] if isinstance(t, Task) else t.get(key)
        if v not in out:
            out.append(v)
    return out


def best_combination(rows: Sequence[dict], param_keys: Sequence[str], metric: str,
                     maximize: bool = True) -> tuple[dict, float, int] | None:
    """The combination with the best mean metric over its replicates: (params, mean, n)."""
    table = replicate_table(rows, param_keys, metric)
    if not table:
        return None
    pick = max if maximize else min
    g = pick(table, key=lambda g: _stats(table[g].values())[0])
    mean, _, _, _, n = _stats(table[g].values())
    return dict(zip(param_keys, g)), mean, n


@dataclass(frozen=True)
class Best:
    """The best mean of a metric over the combinations of the swept parameters.

    ``combos``: every combination whose mean equals the best (plan order), as ``{key: value}``;
    ``mean``: that mean; ``n``: the distinct replicate counts of those combinations (sorted);
    ``n_combos``: combinations with at least one finished run; ``all_equal``: every one of those
    (two or more) has the same mean, so none is better than another.
    """

    combos: tuple[dict, ...]
    mean: float
    n: tuple[int, ...]
    n_combos: int
    all_equal: bool


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)


def best_combinations(rows: Sequence[dict], param_keys: Sequence[str], metric: str,
                      maximize: bool = True) -> Best | None:
    """Like :func:`best_combination`, but keeps ties: every combination whose mean equals the best
    (within 1e-12, relative), and whether all combinations have the same mean. None without ok rows."""
    table = replicate_table(rows, param_keys, metric)
    if not table:
        return None
    means = {g: _stats(reps.values())[0] for g, reps in table.items()}
    top = (max if maximize else min)(means.values())
    tied = [g for g in means if _same(means[g], top)]
    return Best(tuple(dict(zip(param_keys, g)) for g in tied), top,
                tuple(sorted({len(table[g]) for g in tied})), len(means),
                len(means) > 1 and len(tied) == len(means))


def seeds_are_identical(sources: Sequence[LevelSource], grid: Sequence[tuple[str, Sequence]],
                        seeds: Sequence[int] | None) -> bool:
    """True when more than one seed is asked for but every run has ``controller.noise == 0``: the
    seed only drives the controller noise, so the seeds of a combination give identical runs."""
    if seeds is None or len(seeds) < 2:
        return False
    swept = dict(grid).get("controller.noise")
    if swept is not None:
        try:
            return all(float(v) == 0 for v in swept)
        except (TypeError, ValueError):
            return False
    return all(src.level.controller.noise == 0 for src in sources)


def _label(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def fixed_settings(rows: Sequence[dict], param_keys: Sequence[str]) -> str:
    """The settings every plotted run shares, as one line for the plots' footer: the level, the
    step count and each ``--set`` parameter with a single value; the rest are the level's own."""
    parts = []
    levels = sorted({str(r.get("level")) for r in rows})
    parts.append(f"level {levels[0]}" if len(levels) == 1 else f"{len(levels)} levels")
    steps = sorted({r.get("steps") for r in rows}, key=str)
    if len(steps) == 1:
        parts.append(f"{steps[0]} steps")
    for k in param_keys:
        vals = param_values(rows, k)
        if len(vals) == 1:
            parts.append(f"{k}={_label(vals[0])}")
    return "fixed: " + ", ".join(parts) + "; every other parameter as in the level file"


def plot_summary(rows: Sequence[dict], param_keys: Sequence[str], metric: str, out_dir: str | os.PathLike,
                 heatmap: tuple[str, str] | None = None, title: str = "") -> list[Path]:
    """Draw ``heatmap_<metric>.png`` (mean over replicates, two swept parameters) and, for every
    swept parameter with two or more values, ``lines_<metric>_<param>.png``: the mean metric
    against the parameter, one line per value of another swept parameter (when there is one with
    at most 8 values), a band for mean +- std and a lighter one for min..max across replicates.

    Rows must carry Python values (as :func:`run_sweep` returns them). Returns the written paths.
    matplotlib is imported here, with the Agg canvas (no display needed).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .output import AtomicFile
    from .textsafe import mpl_text

    out = Path(out_dir)
    title = mpl_text(title)  # a level name is shown as written, never parsed as mathtext
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return []
    swept = [k for k in param_keys if len(param_values(ok, k)) > 1]
    fixed = mpl_text(fixed_settings(ok, param_keys))
    floor = 0.0 if all((_fnum(r.get(metric)) or 0.0) >= 0 for r in ok) else None  # counts, distances, %
    n_reps = len({(r.get("level_hash"), r.get("seed")) for r in ok})
    n_levels = len({r.get("level_hash") for r in ok})
    rep_word = (f"{n_reps} seed{'s' if n_reps != 1 else ''}" if n_levels == 1
                else f"{n_reps} (level, seed) replicates")
    written: list[Path] = []

    def save(fig, name: str) -> None:
        FigureCanvasAgg(fig)
        path = out / name
        with AtomicFile(path, "wb", confined=True) as fh:
            fig.savefig(fh, format="png", dpi=110)
        written.append(path)

    # heatmap ---------------------------------------------------------------------------------
    pair = tuple(heatmap) if heatmap else (tuple(swept[:2]) if len(swept) >= 2 else None)
    if pair:
        kx, ky = pair
        xs, ys = param_values(ok, kx), param_values(ok, ky)
        try:
            xs, ys = sorted(xs), sorted(ys)
        except TypeError:
            pass
        table = replicate_table(ok, (kx, ky), metric)
        grid = [[math.nan] * len(xs) for _ in ys]
        for (x, y), reps in table.items():
            grid[ys.index(y)][xs.index(x)] = _stats(reps.values())[0]
        fig = Figure(figsize=(max(5.0, 0.7 * len(xs) + 3), max(4.0, 0.5 * len(ys) + 2.5)))
        ax = fig.add_subplot()
        import numpy as np

        arr = np.ma.masked_invalid(np.array(grid, dtype=float))
        cmap = __import__("matplotlib").colormaps["viridis"].with_extremes(bad="#bbbbbb")
        im = ax.imshow(arr, origin="lower", aspect="auto", cmap=cmap, interpolation="nearest")
        ax.set_xticks(range(len(xs)), [_label(x) for x in xs], rotation=45 if len(xs) > 8 else 0)
        ax.set_yticks(range(len(ys)), [_label(y) for y in ys])
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
        if len(xs) * len(ys) <= 144:
            finite = arr.compressed()
            mid = (finite.min() + finite.max()) / 2 if finite.size else 0.0
            for j, row in enumerate(grid):
                for i, v in enumerate(row):
                    if math.isfinite(v):
                        ax.text(i, j, f"{v:.3g}", ha="center", va="center", fontsize=8,
                                color="black" if v > mid else "white")
        fig.colorbar(im, ax=ax, label=f"{metric} (mean)")
        fig.text(0.01, 0.005, fixed, fontsize=7, color="#444", va="bottom", wrap=True)
        rest = [k for k in swept if k not in pair]
        also = f"\n(averaged over {', '.join(rest)})" if rest else ""
        ax.set_title(f"{title + ': ' if title else ''}{metric}, mean over {rep_word}{also}", fontsize=10)
        fig.tight_layout(rect=(0, 0.05, 1, 1))
        save(fig, f"heatmap_{metric}.png")

    # lines -----------------------------------------------------------------------------------
    colors = __import__("matplotlib").colormaps["tab10"]
    for kx in swept:
        xs = param_values(ok, kx)
        try:
            xs = sorted(xs)
        except TypeError:
            pass
        numeric = all(isinstance(x, (int, float)) for x in xs)
        others = [k for k in swept if k != kx and len(param_values(ok, k)) <= 8]
        kl = others[0] if others else None
        groups = param_values(ok, kl) if kl else [None]
        try:
            groups = sorted(groups)
        except TypeError:
            pass
        one = len(groups) == 1
        # a categorical axis gets points with whiskers, dodged per group; a numeric one lines and bands
        dodge = 0.0 if numeric else min(0.6 / len(groups), 0.15)
        pos = {x: (float(x) if numeric else float(i)) for i, x in enumerate(xs)}
        fig = Figure(figsize=(6.4, 4.2))
        ax = fig.add_subplot()
        table = replicate_table(ok, (kx, kl) if kl else (kx,), metric)
        for gi, gv in enumerate(groups):
            pts = []
            for x in xs:
                reps = table.get((x, gv) if kl else (x,))
                if reps:
                    pts.append((pos[x] + dodge * (gi - (len(groups) - 1) / 2), *_stats(reps.values())))
            if not pts:
                continue
            px, mean = [p[0] for p in pts], [p[1] for p in pts]
            lo_sd, hi_sd = [p[1] - p[2] for p in pts], [p[1] + p[2] for p in pts]
            if floor is not None:  # a metric that cannot be negative: the band stops at 0
                lo_sd = [max(floor, v) for v in lo_sd]
            lo, hi = [p[3] for p in pts], [p[4] for p in pts]
            c = colors(gi % 10)
            label = f"{kl} = {_label(gv)}" if kl else "mean"
            if numeric:
                if one:
                    ax.fill_between(px, lo, hi, color=c, alpha=0.13, linewidth=0, label="min–max")
                ax.fill_between(px, lo_sd, hi_sd, color=c, alpha=0.3, linewidth=0,
                                label="± std" if one else None)
                ax.plot(px, mean, "o-", color=c, ms=4, lw=1.6, label=label)
            else:
                ax.vlines(px, lo, hi, color=c, lw=1, alpha=0.6)
                ax.errorbar(px, mean, yerr=[[m - v for m, v in zip(mean, lo_sd)], [v - m for m, v in zip(mean, hi_sd)]],
                            fmt="o", color=c, ms=5, lw=2.2, capsize=4, label=label)
        if not numeric:
            ax.set_xticks(range(len(xs)), [_label(x) for x in xs])
            ax.set_xlim(-0.5, len(xs) - 0.5)
        ax.set_xlabel(kx)
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        clip = " (not below 0)" if floor is not None else ""
        if numeric:
            spread = f"bands: ± std{clip} and min–max" if one else f"bands: ± std{clip}"
        else:
            spread = f"thick bar: ± std{clip}, thin line: min–max"
        rest = [k for k in swept if k not in (kx, kl)]
        also = f"; averaged over {', '.join(rest)}" if rest else ""
        ax.set_title(f"{title + ': ' if title else ''}{metric} vs {kx}\nmean, {spread} over {rep_word}{also}",
                     fontsize=9)
        fig.text(0.01, 0.005, fixed, fontsize=7, color="#444", va="bottom", wrap=True)
        fig.tight_layout(rect=(0, 0.05, 1, 1))
        save(fig, f"lines_{metric}_{kx}.png")
    return written
