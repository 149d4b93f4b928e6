"""``pfarena report LEVEL --out DIR``: run a level and write a Markdown and a self-contained HTML report.

DIR gets ``report.md`` (figures linked from ``figures/``), ``report.html`` (figures embedded as
base64 data URIs: one file to mail or upload), ``metrics.json`` and ``figures/``; all or nothing.
"""

from __future__ import annotations

from .common import PLOTTING, apply_sets, import_held, load, progress
from .figures import add_run_args, check_run_args, command_line, png_summary


def register(sub) -> None:
    p = sub.add_parser("report", help="run LEVEL and write report.md + a self-contained report.html",
                       description="Run LEVEL and write a report: metrics, figures, event timeline and every "
                                   "parameter, as Markdown and as one self-contained HTML page.")
    add_run_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..output import Outputs
    from ..report import write_report

    level = apply_sets(load(args.level), args.sets)
    steps = check_run_args(args, level)
    cmd = command_line(args, "report")
    import_held(*PLOTTING)  # before any output: a signal in matplotlib's set-up waits for it
    runs = 2 if args.compare else 1
    with Outputs() as outs, progress(steps * runs, "report", args.progress) as bar:
        outs.protect(args.level)
        tmp = outs.dir(args.out, overwrite=args.overwrite)
        manifest = write_report(level, tmp, steps, args.seed, args.dpi, cmd=cmd, on_step=bar.update,
                                compare=args.compare)
    t = manifest["metrics"]["totals"]
    print(f"{level.name}: report to {args.out}/report.html and report.md with {png_summary(manifest)}; "
          f"trips {t['trips']}, charges {t['charges']}, depleted {t['depleted']}, contacts {t['contacts']}")
    return 0
