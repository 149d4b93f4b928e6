"""One background thread per process, for work a big team's control step can overlap with the
rest of the step (:meth:`pfarena.controller.Controller.prefetch`: the KD-tree of the robots and
its neighbour searches, which scipy runs without the GIL, while the main thread works out the
modes, the energy rule and the path guide).

The thread computes exactly what the main thread would have computed, from a copy of the same
input, so a run is the same bit for bit with it or without it. It is used only where at least two
CPUs are available to this process; ``PFARENA_THREADS=1`` (or ``0``) turns it off.
"""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor

_pool: ThreadPoolExecutor | None = None
_pid: int | None = None


def available() -> bool:
    """Whether background work is allowed: ``PFARENA_THREADS`` is not ``0`` or ``1``, and this
    process may run on at least two CPUs."""
    if os.environ.get("PFARENA_THREADS", "").strip().lower() in ("0", "1", "no", "off", "false"):
        return False
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        cpus = os.cpu_count() or 1
    return cpus >= 2


def submit(fn, *args) -> Future:
    """Run ``fn(*args)`` on this process's background thread (started on first use, and again in
    a forked child, which does not inherit the parent's thread)."""
    global _pool, _pid
    if _pool is None or _pid != os.getpid():
        _pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pfarena-background")
        _pid = os.getpid()
    return _pool.submit(fn, *args)
