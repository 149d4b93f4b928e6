"""Executors: each yields (task, row) as runs finish.

* :func:`run_inline` -- in this process, one after another (``--workers 1``);
* :func:`run_process_pool` -- on a local process pool, a new pool taking the rest when a worker
  process dies;
* :func:`run_dask` -- on a Dask cluster, a LocalCluster started for the sweep or a running
  scheduler.

A task here is a :class:`~pfarena.sweep.spec.Task` or a :class:`~pfarena.sweep.task.Chunk` of them,
whichever the runner takes.
"""

from __future__ import annotations

import os
import signal
from typing import Iterable, Iterator, Sequence

from .spec import Task
from .task import Runner, _error_row, _exit_with_parent, _one_line, run_task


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
