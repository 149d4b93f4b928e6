"""Batched runs: one process steps K independent runs (same or different levels, parameters and
seeds), each giving exactly the trace and metrics of its own :class:`~pfarena.sim.Simulation`.

>>> from pfarena.batch import Batch  # doctest: +SKIP
>>> b = Batch([(level_a, 0), (level_b, 3)])  # doctest: +SKIP
>>> for snaps in b.run(1000): pass  # doctest: +SKIP
>>> b.metrics()  # doctest: +SKIP

What a batch shares, and what it does not:

* **Shared:** the process and its start-up (a sweep sends a chunk of runs to a worker as one task,
  :func:`pfarena.sweep.run_chunk`), the parsing of each distinct level text, and the level's
  free-space grid (:class:`pfarena.navgrid.NavGrid`) with the shortest-path distance fields it
  keeps, among runs whose geometry (world, obstacles, robot radii) is the same. The grid is a
  pure function of the geometry and its fields of the places, so sharing it changes no number; a
  sweep over parameters of one level builds the grid and its fields once per chunk instead of
  once per run.
* **Not shared:** the control step itself. Each run keeps its own pymunk space, controller and
  bookkeeping and is stepped by its own :meth:`pfarena.sim.Simulation.step`. Concatenating every run's robots
  into one array set would change the length of numpy's reductions (pairwise summation, and the
  neighbour searches' orders), so a run would no longer be bit-identical to its standalone
  counterpart; pfarena keeps bit-identity. How much a batch saves therefore depends on how much of
  a run is setup: ``tools/bench.py`` prints the measured ratio.

Every run of a batch is bit-identical to the same level and seed run alone (``tests/test_batch.py``
compares traces with ``np.array_equal`` and metrics dicts exactly).
"""

from __future__ import annotations

from typing import Iterator, Sequence

from .level import Level
from .sim import Simulation, Snapshot


def geometry_key(level: Level) -> str:
    """What a level's free-space grid depends on: the world's size, the obstacles and the largest
    robot radius (:class:`pfarena.navgrid.NavGrid`), as text (the level's obstacles are frozen
    dataclasses, whose repr lists every field)."""
    return repr((float(level.width), float(level.height), tuple(level.obstacles),
                 max((r.radius for r in level.robots), default=0.0)))


class GridPool:
    """One :class:`~pfarena.navgrid.NavGrid` per distinct geometry, built on first use; the
    ``keep`` most recently used are kept (a grid holds up to
    :data:`pfarena.navgrid.FIELD_CACHE_BYTES` of distance fields)."""

    def __init__(self, keep: int = 4):
        self.keep = max(1, int(keep))
        self._grids: dict[str, object] = {}

    def __call__(self, level: Level):
        key = geometry_key(level)
        g = self._grids.pop(key, None)
        if g is None:
            from .navgrid import NavGrid

            g = NavGrid(level)
        self._grids[key] = g  # most recently used last
        while len(self._grids) > self.keep:
            self._grids.pop(next(iter(self._grids)))
        return g

    def __len__(self) -> int:
        return len(self._grids)


class Batch:
    """K runs stepped together in this process. ``runs``: ``(level, seed)`` pairs (``seed=None``
    takes the level's ``run.seed``) or ready :class:`~pfarena.sim.Simulation` objects. Runs that share a
    geometry share its grid (``grids``: a :class:`GridPool`, e.g. one kept across batches)."""

    def __init__(self, runs: Sequence, grids: GridPool | None = None):
        self.grids = GridPool() if grids is None else grids
        self.sims: list[Simulation] = []
        for r in runs:
            if isinstance(r, Simulation):
                self.sims.append(r)
            else:
                level, seed = r
                self.sims.append(Simulation(level, seed=seed, grid=self.grids(level)))

    def __len__(self) -> int:
        return len(self.sims)

    def step(self) -> list[Snapshot]:
        """One control step of every run; their snapshots in order."""
        return [s.step() for s in self.sims]

    def run(self, steps: int | Sequence[int]) -> Iterator[list[Snapshot]]:
        """Yield each step's snapshots. ``steps``: one count for all, or one per run (a run that
        has done its steps is left alone and yields ``None`` in its place)."""
        counts = [int(steps)] * len(self.sims) if isinstance(steps, int) else [int(k) for k in steps]
        if len(counts) != len(self.sims):
            raise ValueError(f"steps: {len(counts)} counts for {len(self.sims)} runs")
        for k in range(max(counts, default=0)):
            yield [s.step() if k < c else None for s, c in zip(self.sims, counts)]

    def metrics(self) -> list[dict]:
        """Each run's :meth:`pfarena.sim.Simulation.metrics`."""
        return [s.metrics() for s in self.sims]
