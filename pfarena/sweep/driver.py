"""The sweep: :func:`run_sweep` and the output directory it writes into.

:func:`check_out` and :func:`prepare_out` accept or refuse the output directory before anything
is written, a lock keeps two sweeps out of one journal, and :func:`run_sweep` runs the tasks the
journal lacks on an executor, appends each row to the journal and rebuilds the tables, also when
interrupted. :func:`write_spec` records what was asked for in ``sweep.json``.
"""

from __future__ import annotations

import functools
import glob as _glob
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

from .executors import _Closing, run_dask, run_inline, run_process_pool
from .spec import Task
from .tables import JOURNAL, RUNS_CSV, RUNS_PARQUET, Journal, _open_own, table_rows, write_tables
from .task import Runner, _chunked, chunk_size, make_chunks, run_chunk, run_task

SPEC_JSON = "sweep.json"
LOCK = ".sweep.lock"
#: The names a sweep writes in its output directory (plots: ``heatmap_*.png``, ``lines_*.png``).
OWN_NAMES = (JOURNAL, RUNS_CSV, RUNS_PARQUET, SPEC_JSON, LOCK, "levels")
OWN_GLOBS = ("heatmap_*.png", "lines_*.png")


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
    from ..output import OutputError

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
    ``batch``: runs per chunk sent to a worker (:func:`~pfarena.sweep.task.run_chunk`; default
    :func:`~pfarena.sweep.task.chunk_size`); ``1`` sends every run alone. The table is the same for
    every ``batch``.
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
    from ..output import AtomicFile

    path = Path(out_dir) / SPEC_JSON
    with AtomicFile(path, "w", confined=True) as fh:
        json.dump(spec, fh, indent=2, allow_nan=False, default=str)
        fh.write("\n")
    return path
