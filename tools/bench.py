"""pfarena benchmark: control steps/s against bare pymunk in the same run, as ratios.

    python tools/bench.py            # paper.json, 100, 1,000 and 10,000 robots, frames, batched sweeps, ...
    python tools/bench.py --quick    # shorter runs
    python tools/bench.py --only-core --big   # only the lines of docs/speed.md, with 30,000 robots too
    python tools/bench.py --contacts-only   # just the --contacts lines (1,000 robots)

The big teams (10,000 and 30,000 robots) are generated with one home, goal and charger per 500
robots (:func:`big_level`) and timed on one simulation (:func:`time_steps_big`), with the peak
resident memory of the process. ``frames:`` lines are PNG frames/s at 5 and at 1,000 robots.
``sweep (...)`` lines are runs/s of one sweep with 1 worker, batched against ``--batch 1``
(``bench_sweep.bench_batch``; the two tables are checked to be identical).

For each scene it times ``Simulation.step()`` (field, controller, physics with substeps, battery,
tasks, events, snapshot) and then bare ``pymunk.Space.step`` on the *same* space, with the same
bodies in the state the simulation left them, for the same number of substeps: the floor no
controller can beat. The ratio ``pfarena time / bare time`` says how much a pfarena step costs over the physics alone.
Every figure is the fastest of three runs (``timeit``'s rule: the minimum is the least disturbed).

The ``--contacts`` lines time a 1,000-robot run as ``pfarena play`` does it, without and with
``--contacts FILE.csv`` (the episode CSV written at the end), on the generated scene (the safety
brake keeps contacts rare) and on the same scene with the paper's literal controller (thousands of
episodes); and, for the cost of gathering the episodes at all, the same run with the bulk
arbiter reads switched off (what a step would cost if pfarena counted no contacts).

Timings never appear in tests: the machines are shared and noisy. Numbers go in README.md.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pfarena.level import load_level, parse_level  # noqa: E402
from pfarena.sim import Simulation  # noqa: E402


def lattice_level(n_robots: int, n_obstacles: int, seed: int = 0):
    """A generated scene: robots on a jittered lattice in the lower half, obstacles scattered in the
    middle band, homes along the bottom, goals along the top, a charger per 25 robots. The density
    stays like paper.json's (world side grows with sqrt(n))."""
    import numpy as np

    try:  # prefer the project's random level generator when it exists
        from pfarena.generate import random_level

        return random_level(n_robots, n_obstacles, seed)
    except Exception:  # noqa: BLE001 - fall back to the lattice below
        pass
    rng = np.random.default_rng(seed)
    side = max(20.0, math.sqrt(n_robots) * 3.0)
    cols = math.ceil(math.sqrt(n_robots * 2))
    gap = side / (cols + 1)
    robots = []
    for k in range(n_robots):
        r, c = divmod(k, cols)
        x = gap * (c + 1) + rng.uniform(-0.1, 0.1) * gap
        y = gap * (r + 1) * 0.5 + 0.5
        robots.append({"id": f"r{k}", "x": float(x), "y": float(min(y, side * 0.45)), "radius": 0.2,
                       "battery": float(rng.uniform(50, 100))})
    obstacles = []
    for k in range(n_obstacles):
        obstacles.append({"id": f"o{k}", "x": float(rng.uniform(0.1, 0.9) * side),
                          "y": float(rng.uniform(0.52, 0.7) * side), "radius": float(rng.uniform(0.5, 1.0))})
    n_places = max(1, n_robots // 25)
    homes = [{"id": f"h{k}", "x": side * (k + 0.5) / n_places, "y": 1.0} for k in range(n_places)]
    goals = [{"id": f"g{k}", "x": side * (k + 0.5) / n_places, "y": side - 1.0} for k in range(n_places)]
    chargers = [{"id": f"c{k}", "x": side * (k + 0.5) / n_places, "y": side * 0.48} for k in range(n_places)]
    for k, r in enumerate(robots):
        r["goal"] = goals[k % n_places]["id"]
        r["home"] = homes[k % n_places]["id"]
    base = load_level(ROOT / "levels" / "paper.json").to_dict()
    base.update(name=f"bench-{n_robots}", world={"width": side, "height": side}, robots=robots,
                obstacles=obstacles, homes=homes, goals=goals, chargers=chargers)
    return parse_level(base)


def time_steps(level, steps: int, warmup: int = 20, repeat: int = 3) -> dict:
    """Time pfarena's control steps, then bare pymunk on the same space for as many substeps.

    Each is measured ``repeat`` times on a fresh simulation and the fastest run is kept (as
    ``timeit`` does): on a shared machine the minimum is the least disturbed measurement."""
    t_pf = t_bare = math.inf
    for _ in range(repeat):
        sim = Simulation(level)
        for _ in range(warmup):
            sim.step()
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step()
        t_pf = min(t_pf, time.perf_counter() - t0)
        t0 = time.perf_counter()
        sim.world.bare_steps(steps)  # the same bodies, in the state the simulation left them
        t_bare = min(t_bare, time.perf_counter() - t0)
    n_sub = sim.world.substeps
    return {"robots": len(level.robots), "obstacles": len(level.obstacles), "substeps": n_sub,
            "steps": steps, "pfarena_steps_per_s": steps / t_pf, "bare_steps_per_s": steps / t_bare,
            "ratio": t_pf / t_bare}


def time_steps_big(level, steps: int, warmup: int = 30, repeat: int = 3) -> dict:
    """:func:`time_steps` for a big team: one simulation (building one is seconds of work), ``warmup``
    steps untimed, then ``repeat`` blocks of ``steps`` control steps, each followed by bare pymunk for
    as many substeps on the same space; the fastest block of each is kept. Also the peak resident
    memory of this process. The warm-up matters more than for small teams: in its first steps a
    big team's energy rule computes a shortest-path field to each place a robot heads for (each
    once, kept by the grid), which would otherwise be timed as if every step paid for it."""
    import resource

    sim = Simulation(level)
    for _ in range(warmup):
        sim.step()
    t_pf = t_bare = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step()
        t_pf = min(t_pf, time.perf_counter() - t0)
        t0 = time.perf_counter()
        sim.world.bare_steps(steps)
        t_bare = min(t_bare, time.perf_counter() - t0)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return {"robots": len(level.robots), "obstacles": len(level.obstacles), "substeps": sim.world.substeps,
            "steps": steps, "pfarena_steps_per_s": steps / t_pf, "bare_steps_per_s": steps / t_bare,
            "ratio": t_pf / t_bare, "peak_rss": rss}


def big_level(n_robots: int):
    """A generated big team (``random_level``, n/5 obstacles) with one home, goal and charger per
    500 robots: the default (one per 20 robots) makes the energy rule's per-target path fields, not
    the team, the cost of a step."""
    from pfarena.generate import random_level

    k = max(1, n_robots // 500)
    return random_level(n_robots, n_robots // 5, 0, n_homes=k, n_goals=k, n_chargers=k)


def time_frames(level, frames: int, scale: float = 40.0, repeat: int = 3) -> dict:
    """PNG frames/s at the given scale: a sim step, render, encode and write per frame, with play's
    writer pool. Fastest of ``repeat`` runs."""
    from pfarena.cli.play import _FrameWriter
    from pfarena.render.frames import FrameRenderer, save_png

    t = math.inf
    for _ in range(repeat):
        sim = Simulation(level)
        fr = FrameRenderer(level, scale=scale)
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            with _FrameWriter() as w:
                for k in range(frames):
                    snap = sim.step()
                    fr.observe(snap)
                    w.submit(save_png, fr.render(snap), os.path.join(d, f"frame_{k:05d}.png"))
                w.drain()
            t = min(t, time.perf_counter() - t0)
    return {"frames": frames, "size": f"{fr.width}x{fr.height}", "frames_per_s": frames / t}


def time_env(level, steps: int, repeat: int = 3, block: int = 20) -> dict:
    """The environments' step against ``Simulation.step(command)`` on the same level with the same
    commands (seeded random velocities): the overhead of actions, observations, rewards and
    infos.

    The three run in lockstep, ``block`` steps at a time (the simulation's block, then Gymnasium's,
    then PettingZoo's, on the same commands), so that each block of each is timed under the same
    load of a shared machine; each block's figure is the fastest of ``repeat`` runs (each run on a
    fresh simulation and freshly reset environments), and a variant's time is the sum of its
    blocks."""
    import numpy as np

    import pfarena.envs as E
    from pfarena.envs.core import _Driven

    n = len(level.robots)
    v = level.controller.max_step / level.run.dt
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (steps, n, 2))
    commands = actions * v
    ids = [r.id for r in level.robots]
    dicts = [dict(zip(ids, actions[k])) for k in range(steps)]
    starts = range(0, steps, block)

    def timed(step, inputs) -> float:
        t0 = time.perf_counter()
        for x in inputs:
            step(x)
        return time.perf_counter() - t0

    best = np.full((3, len(starts)), math.inf)  # simulation, Gymnasium, PettingZoo x blocks
    for _ in range(repeat):
        env, penv = E.gym_env(level=level), E.parallel_env(level=level)
        env.reset(seed=0)
        penv.reset(seed=0)
        runs = (Simulation(level, seed=0, controller=_Driven()).step, env.step, penv.step)
        for b, k in enumerate(starts):
            for i, (step, inputs) in enumerate(zip(runs, (commands, actions, dicts))):
                best[i, b] = min(best[i, b], timed(step, inputs[k:k + block]))
    t_sim, t_gym, t_pz = best.sum(axis=1)
    return {"robots": n, "steps": steps, "sim_steps_per_s": steps / t_sim, "gym_ratio": t_gym / t_sim,
            "pettingzoo_ratio": t_pz / t_sim}


def time_contacts(level, steps: int, warmup: int = 10, repeat: int = 5) -> dict:
    """Seconds for ``steps`` control steps of ``level``: ``plain`` (as play without --contacts),
    ``csv`` (plus writing the episode CSV, as play --contacts does) and ``blind`` (the arbiter reads
    switched off: no episodes gathered). Runs are interleaved; each figure is the fastest of
    ``repeat``, in CPU seconds of this process (the ratios are small, and on a shared machine
    wall-clock time would measure the neighbours)."""
    from pfarena.cli.play import write_contacts

    best = {"plain": math.inf, "csv": math.inf, "blind": math.inf}
    episodes = 0
    for _ in range(repeat):
        for what in best:
            sim = Simulation(level)
            if what == "blind":
                w = sim.world
                w._read_arbiters = lambda k, n, w=w: bool(setattr(w, "_dirty", False) or w._begun.clear())
            for _ in range(warmup):
                sim.step()
            t0 = time.process_time()
            for _ in range(steps):
                sim.step()
            if what == "csv":
                with tempfile.TemporaryDirectory() as d, open(os.path.join(d, "c.csv"), "w", newline="") as fh:
                    write_contacts(fh, sim)
                episodes = sim.contacts.count
            best[what] = min(best[what], time.process_time() - t0)
    return {**best, "episodes": episodes, "steps": steps, "robots": len(level.robots)}


def contact_lines(q: float) -> list[str]:
    from pfarena.level import PAPER_LITERAL

    base = lattice_level(1000, 200)
    out = []
    for name, lv in (("1,000 robots", base), ("1,000, literal", base.with_overrides(PAPER_LITERAL))):
        r = time_contacts(lv, max(10, int(100 * q)))
        out.append(f"{name:<15} --contacts: {r['episodes']:>6} episodes in {r['steps']} steps; "
                   f"with/without --contacts {r['csv'] / r['plain']:.3f}x; "
                   f"gathering episodes at all {r['plain'] / r['blind']:.3f}x")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--sweep", action="store_true", help="also run the sweep benchmark (tools/bench_sweep.py)")
    ap.add_argument("--env", action="store_true", help="only the environments' overhead over Simulation.step "
                    "(needs pfarena[rl])")
    ap.add_argument("--contacts-only", action="store_true", help="only the --contacts overhead at 1,000 robots")
    ap.add_argument("--only-core", action="store_true", help="only the step ratios, frames and batched sweeps "
                    "(no environments, contacts or process-pool sweep)")
    ap.add_argument("--big", action="store_true", help="also 30,000 robots")
    args = ap.parse_args(argv)
    q = 0.25 if args.quick else 1.0
    if args.env:
        _print_env(q)
        return 0
    if args.contacts_only:
        print("\n".join(contact_lines(q)))
        return 0
    paper = load_level(ROOT / "levels" / "paper.json")
    rows = [("paper.json", time_steps(paper, int(3000 * q)))]
    rows.append(("100 robots", time_steps(lattice_level(100, 40), int(1000 * q))))
    rows.append(("1,000 robots", time_steps(lattice_level(1000, 200), int(200 * q))))
    big = [10_000] + ([30_000] if args.big else [])
    for n in big:
        rows.append((f"{n:,} robots", time_steps_big(big_level(n), max(3, int(12 * q)))))
    print(f"{'scene':<14}{'robots':>7}{'obst':>6}{'sub':>5}{'pfarena steps/s':>17}{'bare pymunk':>13}{'ratio':>8}")
    for name, r in rows:
        print(f"{name:<14}{r['robots']:>7}{r['obstacles']:>6}{r['substeps']:>5}{r['pfarena_steps_per_s']:>17,.1f}"
              f"{r['bare_steps_per_s']:>13,.1f}{r['ratio']:>7.2f}x")
    for name, r in rows:
        if "peak_rss" in r:
            print(f"memory: peak resident {r['peak_rss'] / 2**20:,.0f} MiB after {name}")
    for name, lv, scale in (("paper.json, 5 robots", paper, 40.0), ("1,000 robots", lattice_level(1000, 200), 10.0)):
        f = time_frames(lv, max(10, int((300 if lv is paper else 40) * q)), scale=scale)
        print(f"frames: {f['frames_per_s']:.1f} PNG frames/s at {f['size']} ({name}, render + encode + write)")
    _print_sweep_batch(q)
    print(batch_ceiling_line(paper, rows[0][1]["ratio"]))
    if args.only_core:
        return 0
    try:
        _print_env(q)
    except ImportError as e:
        print(f"environment benchmark unavailable: {e}")
    print("\n".join(contact_lines(q)))
    if args.sweep:
        try:
            sys.path.insert(0, str(ROOT / "tools"))
            from bench_sweep import bench_sweep

            s = bench_sweep()
            print(f"sweep: {s['runs']} runs of {s['steps']} steps (paper.json): 1 worker {s['runs_per_s_1']:.1f} runs/s, "
                  f"2 workers {s['runs_per_s_2']:.1f} runs/s, speed-up {s['speedup']:.2f}x")
        except ImportError as e:
            print(f"sweep benchmark unavailable: {e}")
    return 0


def chipmunk_share(level, steps: int = 2000, repeat: int = 5) -> float:
    """How much of bare pymunk's time on ``level`` is chipmunk's own C step: ``cpSpaceStep``
    called directly (``World.bare_c_steps``) over ``pymunk.Space.step`` (``World.bare_steps``), the
    same substeps on the same space, fastest of ``repeat``."""
    sim = Simulation(level)
    for _ in range(50):
        sim.step()
    w = sim.world
    w.bare_steps(1)
    t_py = t_c = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        w.bare_steps(steps)
        t_py = min(t_py, time.perf_counter() - t0)
        t0 = time.perf_counter()
        w.bare_c_steps(steps)
        t_c = min(t_c, time.perf_counter() - t0)
    return t_c / t_py


def batch_ceiling_line(level, ratio: float) -> str:
    """The most a batch of paper.json runs could gain (docs/speed.md, batched sweeps): each run
    keeps its own pymunk space (a shared one would solve its contacts in another order), so even
    a batch whose control steps and bookkeeping cost nothing pays each run's chipmunk step, which
    is ``share / ratio`` of a pfarena step."""
    share = chipmunk_share(level)
    budget = 0.2 - share / ratio  # what a batched control step may cost, as a share of today's step, for 5x
    return (f"batch ceiling (paper.json): chipmunk's own step, which a pfarena step calls, is {share:.0%} of bare "
            f"pymunk's time; with a space per run a batch whose control steps cost nothing could reach at most "
            f"{ratio / share:.2f}x the unbatched runs/s, and 5x only if they cost "
            + (f"under {budget:.1%} of a step today" if budget > 0 else "less than nothing"))


def _print_sweep_batch(q: float) -> None:
    """Sweep runs/s with 1 worker, batched (the default) against ``--batch 1``."""
    sys.path.insert(0, str(ROOT / "tools"))
    from bench_sweep import bench_batch

    for name, level_name in (("paper.json", "paper"), ("generated 50 robots, energy rule", "random")):
        r = bench_batch(runs=max(4, int(16 * q)), steps=max(50, int(300 * q)), level=level_name)
        print(f"sweep ({name}, {r['runs']} runs x {r['steps']} steps, 1 worker): batched {r['runs_per_s_batched']:.2f} "
              f"runs/s, unbatched {r['runs_per_s_unbatched']:.2f} runs/s, ratio {r['ratio']:.2f}x")


def _print_env(q: float) -> None:
    for name, level in (("paper.json", load_level(ROOT / "levels" / "paper.json")), ("100 robots", lattice_level(100, 40))):
        e = time_env(level, int(400 * q))
        print(f"env overhead ({name}, {e['robots']} robots, {e['steps']} steps of random actions): Simulation.step "
              f"{e['sim_steps_per_s']:,.0f} steps/s; Gymnasium env.step {e['gym_ratio']:.2f}x, PettingZoo "
              f"{e['pettingzoo_ratio']:.2f}x of it")


if __name__ == "__main__":
    sys.exit(main())
