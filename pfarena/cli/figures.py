"""``pfarena figures LEVEL --out DIR``: the paper's figures (and fig. 8/9 comparisons) from a real run.

Writes ``fig1_goal_potential.png`` ... ``fig9_stall_band.png`` (fig. 8 only with the comparison run),
``field_view.png`` (the field one robot sees) and ``figures.json`` (the chosen steps of figs. 3-6
with the events that justify them) into DIR, atomically.
"""

from __future__ import annotations

import argparse

from .common import (
    PLOTTING,
    UsageError,
    add_controller_args,
    apply_sets,
    controller_factory,
    import_held,
    load,
    progress,
)
from .common import add_run_args as add_level_run_args


def register(sub) -> None:
    p = sub.add_parser("figures", help="regenerate the paper's figures (PNG) from a run of LEVEL",
                       description="Run LEVEL (and the same scene in the other controller mode) and draw "
                                   "figs. 1-9 and field_view.png into DIR with a figures.json manifest.")
    add_run_args(p)
    add_controller_args(p, brake=False)
    p.set_defaults(func=run)


def add_run_args(p) -> None:
    """Arguments shared by ``figures`` and ``report``."""
    p.add_argument("level", help="level JSON file, e.g. levels/paper.json")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory (created; must be empty)")
    add_level_run_args(p)
    p.add_argument("--dpi", type=float, default=100.0, help="figure resolution (default 100)")
    p.add_argument("--no-compare", dest="compare", action="store_false",
                   help="skip the second run in the other controller mode (and fig. 8)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty DIR")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: on when stderr is a terminal)")


def check_run_args(args, level) -> int:
    if not (20 <= args.dpi <= 600):
        raise UsageError(f"--dpi: must be in [20, 600], got {args.dpi:g}")
    if not level.goals:
        raise UsageError(f"{args.level}: goals: the figures need at least one goal")
    return args.steps or level.run.steps


def command_line(args, name: str) -> str:
    """The command, rebuilt from the parsed arguments (for the report's header)."""
    import shlex

    parts = ["pfarena", name, args.level, "--out", args.out]
    if args.steps:
        parts += ["--steps", str(args.steps)]
    if args.seed is not None:
        parts += ["--seed", str(args.seed)]
    for s in args.sets:
        parts += ["--set", s]
    if args.dpi != 100.0:
        parts += ["--dpi", f"{args.dpi:g}"]
    if not args.compare:
        parts.append("--no-compare")
    return " ".join(shlex.quote(p) for p in parts)


def run(args) -> int:
    from ..output import Outputs
    from ..report import make_figures

    level = apply_sets(load(args.level), args.sets)
    steps = check_run_args(args, level)
    factory = controller_factory(args)
    extra = {}
    if factory:  # fig. 8 compares the field's two modes: not a run of another controller
        args.compare = False
        factory(level)  # a controller that cannot be built fails before any output
        extra["controller"] = factory
    import_held(*PLOTTING)  # before any output: a signal in matplotlib's set-up waits for it
    runs = 2 if args.compare else 1
    with Outputs() as outs, progress(steps * runs, "figures", args.progress) as bar:
        outs.protect(args.level)
        tmp = outs.dir(args.out, overwrite=args.overwrite)
        manifest, _ = make_figures(level, tmp, steps, args.seed, args.dpi, on_step=bar.update,
                                   compare=args.compare, **extra)
    print(f"{level.name}: {png_summary(manifest)} to {args.out} ({chosen_steps(manifest)}); see figures.json")
    return 0


def png_summary(manifest: dict) -> str:
    """``"10 PNGs (9 figures and field_view.png)"``: every PNG written, counted exactly."""
    n = len(manifest["figures"])
    fv = manifest.get("field_view")
    total = n + (1 if fv else 0)
    what = f"{n} figure{'s' if n != 1 else ''}" + (f" and {fv['file']}" if fv else "")
    return f"{total} PNG{'s' if total != 1 else ''} ({what})"


def chosen_steps(manifest: dict) -> str:
    """``"fig3@0, fig4@66, ..."``: the step shown in each snapshot figure."""
    return ", ".join(f"{k.split('_')[0]}@{v['step']}" for k, v in manifest["figures"].items() if "step" in v)
