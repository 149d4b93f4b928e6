"""One background thread per process, for work a big team's control step can overlap with the
rest of the step (:meth:`pfarena.controller.Controller.prefetch`: the KD-tree of the robots and
its neighbour searches, which scipy runs without the GIL, while the main thread works out the
modes, the energy rule and the path guide).

The thread computes exactly what the main thread would have computed, from a copy of the same
input, so a run is the same bit for bit with it or without it. It is used only where at least two
CPUs are available to this process; ``PFARENA_THREADS=1`` (or ``0``) turns it off.

The thread is a daemon: it never holds up the end of the process (an interrupted command exits
at once, whatever the thread is doing), and work can still be handed to it while Python shuts
down (a step run from another thread or an ``atexit`` handler).
"""

from __future__ import annotations

import os
import queue
import threading
from concurrent.futures import Future

_work: queue.SimpleQueue | None = None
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


def _serve(work: queue.SimpleQueue) -> None:
    while True:
        fut, fn, args = work.get()
        if not fut.set_running_or_notify_cancel():  # pragma: no cover - nothing cancels
            continue
        try:
            fut.set_result(fn(*args))
        except BaseException as e:  # handed to whoever waits for the result
            fut.set_exception(e)


def submit(fn, *args) -> Future:
    """Run ``fn(*args)`` on this process's background thread (started on first use, and again in
    a forked child, which does not inherit the parent's thread). Its result, or its exception,
    comes back through the returned future."""
    global _work, _pid
    if _work is None or _pid != os.getpid():
        work: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=_serve, args=(work,), name="pfarena-background", daemon=True).start()
        _work, _pid = work, os.getpid()  # only once the thread runs: an interrupted start is retried
    fut: Future = Future()
    _work.put((fut, fn, args))
    return fut
