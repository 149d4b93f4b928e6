"""``pfarena sweep LEVEL --set field.beta=10:60:6 --seeds 0:8 --out results/``: parameter studies.

Runs the cartesian product of the ``--set`` values, the seeds and the levels headless, one row per
run in ``OUT/runs.csv`` (and ``OUT/runs.parquet`` with pyarrow), with summary plots. Resumable:
the same command again skips the runs already in ``OUT/journal.jsonl``. See docs/sweep.md.
"""

from __future__ import annotations

import argparse
import os
import sys

from .common import (
    PLOTTING,
    UsageError,
    add_controller_args,
    controller_factory,
    import_held,
    load,
    nonneg_int,
    positive_int,
)


def register(sub) -> None:
    from ..sweep import METRICS

    p = sub.add_parser(
        "sweep", help="run a parameter study: values x seeds x levels, to a CSV table and plots",
        description="Run every combination of the --set values, for every seed and level, headless. "
                    "Values: START:STOP:COUNT (COUNT evenly spaced, both ends included) or a,b,c. "
                    "Seeds: START:STOP (STOP excluded) or a,b,c. Re-running the same command resumes.")
    p.add_argument("level", nargs="?", help="level JSON file (optional with --levels/--random)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="SECTION.KEY=VALUES",
                   help="a swept parameter, e.g. field.beta=10:60:6 or field.obstacle_amplitude=5,10,20 "
                        "(repeatable; keys as in docs/level-format.md)")
    p.add_argument("--seeds", metavar="SPEC", help="seeds, e.g. 0:8 (0..7) or 1,5,9 (default: each level's run.seed)")
    p.add_argument("--steps", metavar="N", type=positive_int, help="control steps per run (default: the level's run.steps)")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output directory: new, empty, or an earlier sweep's (holding journal.jsonl), "
                        "which is resumed")
    p.add_argument("--levels", metavar="GLOB", action="append", default=[],
                   help="also sweep every level file matching GLOB, e.g. 'levels/random/*.json' (repeatable)")
    p.add_argument("--random", metavar="N", type=positive_int,
                   help="also sweep N random layouts (with LEVEL's parameters when LEVEL is given)")
    p.add_argument("--random-robots", metavar="R", type=positive_int, default=5, help="robots per random layout (5)")
    p.add_argument("--random-obstacles", metavar="K", type=nonneg_int, default=6,
                   help="obstacles per random layout (6)")
    p.add_argument("--random-size", metavar="SIDE", type=float,
                   help="side of the square random worlds, world units (default: the generator's choice)")
    p.add_argument("--random-seed", metavar="S", type=nonneg_int, default=0,
                   help="layout k is generated with seed S+k (default 0)")
    p.add_argument("--workers", metavar="N", type=positive_int,
                   help=f"local worker processes (default: the CPU count, {os.cpu_count()}); 1 runs in this process")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run on Dask instead: 'local' starts a LocalCluster on 127.0.0.1, or a scheduler "
                        "address like tcp://host:8786 (needs pip install 'pfarena[dask]')")
    p.add_argument("--batch", metavar="K", type=positive_int,
                   help="runs sent to a worker together, sharing its start-up, level parsing and free-space "
                        "grid (default: about 4 batches per worker, at most 16 runs each); 1 sends each run "
                        "alone. The table is the same either way")
    add_controller_args(p, brake=False)
    p.add_argument("--metric", default="trips", choices=(*METRICS, "path_length"), metavar="NAME",
                   help=f"metric of the plots and the summary line (default trips; one of {', '.join(METRICS)})")
    p.add_argument("--heatmap", metavar="X,Y", help="the two parameters of the heatmap (default: the first two swept)")
    p.add_argument("--minimize", action="store_true", help="the best combination is the lowest mean (default: highest)")
    p.add_argument("--retry-errors", action="store_true", help="run again the runs recorded with status error")
    p.add_argument("--no-plots", dest="plots", action="store_false", help="write the tables only")
    p.add_argument("--dry-run", action="store_true", help="validate and count the runs, run nothing")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: on when stderr is a terminal)")
    p.set_defaults(func=run)


def _spec_error(fn, *a):
    from ..sweep import SweepSpecError

    try:
        return fn(*a)
    except SweepSpecError as e:
        raise UsageError(str(e)) from None


def _n(k: int, word: str) -> str:
    return f"{k} {word}{'' if k == 1 else 's'}"


def _bar(total: int, initial: int, enabled: bool | None):
    from tqdm import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, initial=initial, desc="sweep", unit="run", disable=not enabled, file=sys.stderr,
                dynamic_ncols=True, leave=False, smoothing=0.1)


def _where(params: dict) -> str:
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())


def _best_line(best, metric: str, n_grid: int) -> str:
    """The summary line: the best combination, the tied ones (up to 3, then "+N more"), or that
    every combination has the same mean."""
    n = best.n
    reps = _n(n[0], "replicate") if len(n) == 1 else f"{n[0]}-{n[-1]} replicates"
    if best.all_equal:
        every = ("every combination" if best.n_combos == n_grid
                 else f"every combination with a finished run ({best.n_combos} of {n_grid})")
        return f"mean {metric} is {best.mean:.4g} for {every} (over {reps} each)"
    if len(best.combos) == 1:
        return f"best mean {metric}: {best.mean:.4g} at {_where(best.combos[0])} (over {reps})"
    shown = "; ".join(_where(c) for c in best.combos[:3])
    more = f"; +{len(best.combos) - 3} more" if len(best.combos) > 3 else ""
    return (f"best mean {metric}: {best.mean:.4g}, tied between {len(best.combos)} combinations: "
            f"{shown}{more} (over {reps} each)")


def run(args) -> int:
    from .. import sweep as sw

    if args.metric == "path_length":  # its name before 0.2; the column is `distance`, as in `play --metrics`
        args.metric = "distance"
    grid = [_spec_error(sw.parse_set, s) for s in args.sets]
    seeds = _spec_error(sw.parse_seeds, args.seeds) if args.seeds is not None else None
    heat = None
    keys = [k for k, _ in grid]
    if args.heatmap:
        heat = tuple(x.strip() for x in args.heatmap.split(","))
        if len(heat) != 2 or heat[0] == heat[1] or any(h not in keys for h in heat):
            raise UsageError(f"--heatmap {args.heatmap}: name two different swept parameters "
                             f"({', '.join(keys) or 'none are swept'})")
    if args.dask and not args.dry_run and not sw.dask_available():  # the environment, not the input: exit 1
        raise RuntimeError("--dask needs dask.distributed: pip install 'pfarena[dask]'")
    sw.check_out(args.out)  # a file, or a non-empty directory that is not a sweep's: exit 2, nothing written

    base = load(args.level) if args.level else None
    sources = []
    if base is not None:
        sources.append(sw.LevelSource(base, args.level))
    sources += _spec_error(sw.load_sources, None, args.levels)
    if args.random:
        from ..generate import GenerateError

        try:
            sources += sw.random_sources(args.random, n_robots=args.random_robots,
                                         n_obstacles=args.random_obstacles, seed=args.random_seed,
                                         size=args.random_size, base=base)
        except GenerateError as e:
            raise UsageError(f"--random: {e}") from None
    spec = ""
    if args.controller:
        from ..controllers.loader import absolute_spec

        controller_factory(args)  # imported here first: a bad spec fails before any run (exit 2)
        spec = absolute_spec(args.controller)  # workers may run elsewhere: a file path made absolute
    tasks = _spec_error(sw.plan, sources, grid, seeds, args.steps, spec)  # LevelError -> exit 2, before any run
    n_levels = len(sources)
    desc = (f"{_n(len(tasks), 'run')} = {_n(n_levels, 'level')} x {_n(sw.grid_size(grid), 'combination')} x "
            f"{_n(len(seeds) if seeds is not None else 1, 'seed')}")
    if sw.seeds_are_identical(sources, grid, seeds):
        print(f"pfarena: note: controller.noise is 0, so the {len(seeds)} seeds give identical runs; seeds only "
              "matter with controller.noise > 0 (e.g. --set controller.noise=0.01)", file=sys.stderr)
    if args.dry_run:
        print(f"sweep: {desc} (dry run, nothing ran)")
        return 0

    out = sw.prepare_out(args.out)
    if args.random:  # keep the generated layouts, so a run can be replayed with `pfarena play`
        from ..level import save_level
        from ..output import AtomicDir

        with AtomicDir(out / "levels", overwrite=True, confined=True) as tmp:
            for k, src in enumerate(s for s in sources if not s.file):
                save_level(src.level, tmp / f"random_{args.random_seed + k:04d}.json")
    sw.write_spec(out, {
        "argv": sys.argv[1:], "levels": [s.file or s.level.name for s in sources],
        "grid": {k: v for k, v in grid}, "seeds": seeds, "steps": args.steps, "runs": len(tasks),
        "executor": f"dask {args.dask}" if args.dask else f"process pool x{args.workers or os.cpu_count()}",
    })

    state = {"bar": None}

    def on_start(total: int, todo: int) -> None:
        state["bar"] = _bar(total, total - todo, args.progress)

    def on_row(task, row) -> None:
        b = state["bar"]
        if b is not None:
            b.update(1)
            if row["status"] != "ok":
                b.set_postfix_str("errors logged", refresh=False)

    try:
        res = sw.run_sweep(tasks, out, workers=args.workers, dask=args.dask, retry_errors=args.retry_errors,
                           on_start=on_start, on_row=on_row, batch=args.batch)
    except sw.DaskMissing as e:  # a RuntimeError: exit 1, like play --mp4 without imageio-ffmpeg
        raise RuntimeError(str(e)) from None
    except KeyboardInterrupt:  # outside the run loop (e.g. while writing the tables)
        print(f"pfarena: error: interrupted; finished runs are kept in {out / sw.JOURNAL} "
              "(run the same command again to resume)", file=sys.stderr)
        return 130
    finally:
        if state["bar"] is not None:
            state["bar"].close()
    done = len(res.rows)
    if res.interrupted:
        print(f"pfarena: error: interrupted; {done} of {res.total} runs are kept in {out / sw.RUNS_CSV} "
              "(run the same command again to resume)", file=sys.stderr)
        return 130

    print(f"sweep: {desc}: {res.skipped} already done, {res.ran} ran in {res.wall_s:.1f} s on {res.executor}, "
          f"{_n(res.errors, 'error')}")
    for t in res.tables:
        print(f"  table: {t}")
    if res.errors:
        first = next(r for r in res.rows if r["status"] != "ok")
        print(f"  first error (seed {first['seed']}): {first['error']}")
    if args.plots:
        import_held(*PLOTTING)  # a signal in matplotlib's set-up waits for it (import_held)
        title = sources[0].level.name if n_levels == 1 else f"{n_levels} levels"
        for path in sw.plot_summary(res.rows, keys, args.metric, out, heatmap=heat, title=title):
            print(f"  plot: {path}")
    swept = [k for k, v in grid if len(v) > 1]
    best = sw.best_combinations(res.rows, swept, args.metric, maximize=not args.minimize) if swept else None
    if best:
        print(f"  {_best_line(best, args.metric, sw.grid_size([(k, v) for k, v in grid if k in swept]))}")
    return 1 if res.errors == res.total and res.total else 0
