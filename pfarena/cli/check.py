"""``pfarena check LEVEL``: the collision-contact check a level author runs in CI.

Runs the level headless and judges it by rules (``--require contacts=0``, ``--require
trips>=1``, ``--require stalled<=5%``; :mod:`pfarena.rules`), by default no contact, no depletion
and a goal -> home trip for every robot. Prints a per-robot table, or for a large team (more
than ``SUMMARY_ABOVE`` robots, or ``--summary``) the totals and the worst robots only; then one
line per rule with its measured value, and the offending robots. Exit 0 when every rule holds,
1 when one fails, 2 for a rule that cannot be read (before anything runs).
"""

from __future__ import annotations

import argparse
import json
import re

from ..rules import DEFAULT_RULES, QUANTITIES
from .common import (
    UsageError,
    add_controller_args,
    add_run_args,
    apply_sets,
    controller_factory,
    load,
    progress,
)


def register(sub) -> None:
    p = sub.add_parser("check", help="run headless and judge the run by rules (default: no contact, no depletion, "
                                     "every robot did a trip)",
                       description="Collision-contact check: run headless and judge the run by rules; exit 0 when "
                                   "every rule holds, 1 when one fails, 2 for a bad rule.")
    p.add_argument("level", help="level JSON file")
    add_run_args(p)
    add_controller_args(p)
    p.add_argument("--require", metavar="RULE", action="append", default=[],
                   help="a rule the run must satisfy, NAME OP VALUE, e.g. contacts=0, depleted=0, trips>=1, "
                        "stalled<=5%%, penetration<=0.01 (repeatable; names: "
                        f"{', '.join(QUANTITIES)}; default: {' '.join(DEFAULT_RULES)})")
    p.add_argument("--json", action="store_true", help="print the verdict, every rule's value and the metrics as "
                                                       "JSON instead of a table")
    p.add_argument("--summary", action=argparse.BooleanOptionalAction, default=None,
                   help=f"totals, the {WORST} worst robots and each failure reason once, instead of a row "
                        f"and a line per robot (default: on above {SUMMARY_ABOVE} robots)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: on when stderr is a terminal)")
    p.set_defaults(func=run)


#: Teams larger than this get the summary by default.
SUMMARY_ABOVE = 20
#: Robots listed in the summary's table, and ids named per failure reason.
WORST = 5
_REASON = re.compile(r"(.*?)(?: (at step \d+|robot=.*|\(\d+(?: steps)?\)))?$")


def shown(text: str) -> str:
    """A level string made safe to print on a terminal: control characters (ANSI escapes, newlines)
    are written as escapes, so a level's name cannot rewrite the screen or fake output lines."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def format_table(metrics: dict, only: list[str] | None = None) -> str:
    """The per-robot table (every robot, or the ids in ``only``, in that order)."""
    cols = ("robot", "trips", "goal", "home", "charges", "min_batt", "final_batt", "depleted", "contacts",
            "stalled", "distance")
    rows = [cols]
    robots = metrics["robots"]
    for rid in (only if only is not None else robots):
        m = robots[rid]
        c = m["contacts"]
        rows.append((shown(rid), m["trips"], m["goal_arrivals"], m["home_arrivals"], m["charges"],
                     f"{m['min_battery']:.1f}", f"{m['final_battery']:.1f}", "yes" if m["depleted"] else "no",
                     c["robot"] + c["obstacle"] + c["wall"], m["stalled_steps"], f"{m['distance']:.1f}"))
    widths = [max(len(str(r[k])) for r in rows) for k in range(len(cols))]
    lines = ["  ".join(str(v).rjust(w) if k else str(v).ljust(w) for k, (v, w) in enumerate(zip(r, widths)))
             for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _badness(m: dict) -> tuple:
    c = m["contacts"]
    return (m["depleted"], c["robot"] + c["obstacle"] + c["wall"], m["trips"] < 1, -m["min_battery"], -m["trips"])


def worst(metrics: dict, k: int = WORST) -> list[str]:
    """The ids of the ``k`` worst robots: depleted first, then most contacts, no trip, lowest battery."""
    robots = metrics["robots"]
    return sorted(robots, key=lambda rid: _badness(robots[rid]), reverse=True)[:k]


def group_reasons(reasons: list[str], k: int = WORST) -> list[str]:
    """``["r1: no goal->home trip completed", "r2: no ..."]`` -> ``["2 robots: no goal->home trip
    completed (r1, r2)"]``: each reason once, with its first ``k`` robots and ``+N more``."""
    groups: dict[str, list[str]] = {}
    for r in reasons:
        rid, _, text = r.partition(": ")
        what, detail = _REASON.match(text).groups()
        groups.setdefault(what, []).append(f"{rid} {detail}" if detail else rid)
    lines = []
    for what, who in groups.items():
        more = f", +{len(who) - k} more" if len(who) > k else ""
        lines.append(f"{len(who)} robot{'' if len(who) == 1 else 's'}: {what} ({', '.join(who[:k])}{more})")
    return lines


def format_summary(metrics: dict) -> str:
    """Totals over the team and the worst robots' rows (what a 200-robot check prints)."""
    robots = metrics["robots"]
    t = metrics["totals"]
    trips = [m["trips"] for m in robots.values()]
    low = min(robots, key=lambda rid: robots[rid]["min_battery"])
    no_trip = sum(1 for x in trips if x < 1)
    lines = [f"robots: {len(robots)}; trips {t['trips']} (per robot min {min(trips)}, max {max(trips)}; "
             f"{no_trip} with none); charges {t['charges']}; depleted {t['depleted']}; contacts {t['contacts']}; "
             f"stalled_steps {t['stalled_steps']}; distance {t['distance']:.1f}",
             f"lowest battery: {robots[low]['min_battery']:.1f}% ({shown(low)})",
             f"worst {min(WORST, len(robots))} robots:",
             format_table(metrics, worst(metrics))]
    return "\n".join(lines)


def rule_lines(verdicts) -> list[str]:
    """One line per rule: ``pass``/``FAIL``, the rule, and its measured value."""
    width = max(len(v.rule.text) for v in verdicts)
    return [f"  {'pass' if v.holds else 'FAIL'}  {v.rule.text:<{width}}  measured: {v.measured}" for v in verdicts]


def contact_line(metrics: dict) -> str:
    c, ep = metrics["contacts"], metrics["contact_episodes"]
    ctime = sum(e["contact_time"] for e in ep.values())
    pen = max(e["worst_penetration"] for e in ep.values())
    imp = max(e["max_impulse"] for e in ep.values())
    return (f"contact episodes: robot-robot {c['robot_robot']}, robot-obstacle {c['robot_obstacle']}, "
            f"robot-wall {c['robot_wall']}; {ctime:.3g} s in contact, worst penetration {pen:.3g}, "
            f"max impulse {imp:.3g}")


def run(args) -> int:
    from ..rules import RuleError, judge, parse_rules
    from ..sim import Simulation

    try:
        rules = parse_rules(args.require or DEFAULT_RULES)
    except RuleError as e:
        raise UsageError(str(e)) from None
    level = apply_sets(load(args.level), args.sets)
    steps = args.steps or level.run.steps
    factory = controller_factory(args)
    sim = Simulation(level, seed=args.seed, controller=factory(level) if factory else None, brake=args.brake)
    with progress(steps, "check", args.progress) as bar:
        for _ in range(steps):
            sim.step()
            bar.update(1)
    metrics = sim.metrics()
    ok, verdicts = judge(rules, metrics)
    reasons = [r for v in verdicts for r in v.reasons]
    if args.json:
        print(json.dumps({"ok": ok, "rules": [v.to_dict() for v in verdicts], "reasons": reasons, **metrics},
                         indent=2, allow_nan=False))
        return 0 if ok else 1
    who = f"controller {shown(args.controller)}" if args.controller else f"mode {level.controller.mode}"
    print(f"{shown(level.name)}: {steps} steps ({metrics['time']:g} s), seed {sim.seed}, {who}")
    summary = args.summary if args.summary is not None else len(level.robots) > SUMMARY_ABOVE
    print(format_summary(metrics) if summary else format_table(metrics))
    print(contact_line(metrics))
    print("rules:")
    print("\n".join(rule_lines(verdicts)))
    broken = [v.rule.text for v in verdicts if not v.holds]
    if ok:
        print(f"PASS: {len(verdicts)} of {len(verdicts)} rules hold")
    else:
        failing = len({r.partition(": ")[0] for r in reasons})
        offend = f"; {failing} of {len(level.robots)} robots offend" if failing else ""
        print(f"FAIL: {len(broken)} of {len(verdicts)} rules broken ({', '.join(broken)}){offend}")
        for r in (group_reasons(reasons) if summary else reasons):
            print(f"  {shown(r)}")
    return 0 if ok else 1
