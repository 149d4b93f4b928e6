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

One module per concept, all re-exported here (``from pfarena.sweep import X`` is the API):

* :mod:`~pfarena.sweep.spec` -- the value syntax, the levels of a sweep, and planning
  (:class:`Task`, :func:`plan`);
* :mod:`~pfarena.sweep.task` -- running one task (or a chunk of them) in a worker, and the pool
  workers' initializer;
* :mod:`~pfarena.sweep.executors` -- the executors: in process, a local process pool, Dask;
* :mod:`~pfarena.sweep.tables` -- the columns of a row, the journal and the tables;
* :mod:`~pfarena.sweep.driver` -- the sweep: the output directory and :func:`run_sweep`;
* :mod:`~pfarena.sweep.plots` -- summaries (the best combinations) and plots.

This package never prints; the CLI (:mod:`pfarena.cli.sweep`) reports.
"""

from __future__ import annotations

from .driver import (  # noqa: F401
    LOCK,
    OWN_GLOBS,
    OWN_NAMES,
    SPEC_JSON,
    SweepResult,
    _DirLock,
    check_out,
    pending_tasks,
    prepare_out,
    run_sweep,
    write_spec,
)
from .executors import (  # noqa: F401
    DaskMissing,
    _Closing,
    _sigint_ignored,
    dask_available,
    run_dask,
    run_inline,
    run_process_pool,
)
from .plots import (  # noqa: F401
    Best,
    _fnum,
    _label,
    _same,
    _stats,
    best_combination,
    best_combinations,
    fixed_settings,
    param_values,
    plot_summary,
    replicate_table,
    seeds_are_identical,
)
from .spec import (  # noqa: F401
    _MAX_VALUES,
    MAX_RUNS,
    LevelSource,
    SweepSpecError,
    Task,
    _number,
    _sha,
    _tidy,
    canonical_json,
    grid_size,
    load_sources,
    parse_seeds,
    parse_set,
    parse_values,
    plan,
    random_sources,
    task_key,
)
from .tables import (  # noqa: F401
    ID_COLUMNS,
    JOURNAL,
    METRICS,
    RENAMED_FROM,
    RUNS_CSV,
    RUNS_PARQUET,
    STATUS_COLUMNS,
    Journal,
    _csv_cell,
    _open_own,
    columns,
    read_csv_rows,
    table_rows,
    write_tables,
)
from .task import (  # noqa: F401
    Chunk,
    Runner,
    _chunked,
    _error_row,
    _exit_with_parent,
    _ignore_sigint,
    _one_line,
    chunk_size,
    make_chunks,
    run_chunk,
    run_task,
)

_WORKER_GRIDS = None  # a worker process's grids, kept across the chunks it runs (task.run_chunk)

__all__ = [
    # the modules
    "spec", "task", "executors", "tables", "driver", "plots",
    # the API
    "MAX_RUNS",
    "SweepSpecError",
    "parse_values",
    "parse_set",
    "parse_seeds",
    "LevelSource",
    "load_sources",
    "random_sources",
    "canonical_json",
    "Task",
    "task_key",
    "grid_size",
    "plan",
    "Runner",
    "run_task",
    "run_chunk",
    "Chunk",
    "chunk_size",
    "make_chunks",
    "run_inline",
    "run_process_pool",
    "dask_available",
    "DaskMissing",
    "run_dask",
    "JOURNAL",
    "RUNS_CSV",
    "RUNS_PARQUET",
    "METRICS",
    "RENAMED_FROM",
    "ID_COLUMNS",
    "STATUS_COLUMNS",
    "Journal",
    "table_rows",
    "columns",
    "write_tables",
    "read_csv_rows",
    "SPEC_JSON",
    "LOCK",
    "OWN_NAMES",
    "OWN_GLOBS",
    "SweepResult",
    "check_out",
    "prepare_out",
    "pending_tasks",
    "run_sweep",
    "write_spec",
    "replicate_table",
    "param_values",
    "best_combination",
    "Best",
    "best_combinations",
    "seeds_are_identical",
    "fixed_settings",
    "plot_summary",
]
