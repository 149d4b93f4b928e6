"""``pfarena check LEVEL``: the collision-contact check a level author runs in CI.

Runs the level headless and prints a per-robot table. Exit 0 when no contact and no depletion
happened and every robot completed a goal -> home trip; exit 1 otherwise (the reasons are
printed under the table).
"""

from __future__ import annotations

import json

from .common import add_set_arg, apply_sets, load, nonneg_int, positive_int, progress


def register(sub) -> None:
    p = sub.add_parser("check", help="run headless; exit 0 only if no contact, no depletion, every robot did a trip",
                       description="Collision-contact check: run headless and judge the run.")
    p.add_argument("level", help="level JSON file")
    p.add_argument("--steps", metavar="N", type=positive_int, help="control steps (default: the level's run.steps)")
    p.add_argument("--seed", metavar="S", type=nonneg_int, help="random seed (default: the level's run.seed)")
    add_set_arg(p)
    p.add_argument("--json", action="store_true", help="print the metrics as JSON instead of a table")
    p.add_argument("--progress", action=__import__("argparse").BooleanOptionalAction, default=None,
                   help="progress bar (default: on when stderr is a terminal)")
    p.set_defaults(func=run)


def shown(text: str) -> str:
    """A level string made safe to print on a terminal: control characters (ANSI escapes, newlines)
    are written as escapes, so a level's name cannot rewrite the screen or fake output lines."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def format_table(metrics: dict) -> str:
    cols = ("robot", "trips", "goal", "home", "charges", "min_batt", "final_batt", "depleted", "contacts",
            "stalled", "distance")
    rows = [cols]
    for rid, m in metrics["robots"].items():
        c = m["contacts"]
        rows.append((shown(rid), m["trips"], m["goal_arrivals"], m["home_arrivals"], m["charges"],
                     f"{m['min_battery']:.1f}", f"{m['final_battery']:.1f}", "yes" if m["depleted"] else "no",
                     c["robot"] + c["obstacle"] + c["wall"], m["stalled_steps"], f"{m['distance']:.1f}"))
    widths = [max(len(str(r[k])) for r in rows) for k in range(len(cols))]
    lines = ["  ".join(str(v).rjust(w) if k else str(v).ljust(w) for k, (v, w) in enumerate(zip(r, widths)))
             for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def run(args) -> int:
    from ..metrics import story_ok
    from ..sim import Simulation

    level = apply_sets(load(args.level), args.sets)
    steps = args.steps or level.run.steps
    sim = Simulation(level, seed=args.seed)
    with progress(steps, "check", args.progress) as bar:
        for _ in range(steps):
            sim.step()
            bar.update(1)
    metrics = sim.metrics()
    ok, reasons = story_ok(metrics)
    if args.json:
        print(json.dumps({"ok": ok, "reasons": reasons, **metrics}, indent=2, allow_nan=False))
        return 0 if ok else 1
    c = metrics["contacts"]
    print(f"{shown(level.name)}: {steps} steps ({metrics['time']:g} s), seed {sim.seed}, mode {level.controller.mode}")
    print(format_table(metrics))
    print(f"contacts: robot-robot {c['robot_robot']}, robot-obstacle {c['robot_obstacle']}, "
          f"robot-wall {c['robot_wall']}")
    if ok:
        print("PASS: no contacts, no depleted battery, every robot completed a goal->home trip")
    else:
        print("FAIL:")
        for r in reasons:
            print(f"  {shown(r)}")
    return 0 if ok else 1
