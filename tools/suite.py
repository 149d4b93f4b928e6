"""The navigation suite: generated levels nobody tuned pfarena on, one table row per size.

    python tools/suite.py                               # 60 runs: 20/50/200 robots x 10/40 obstacles x seeds 0-9
    python tools/suite.py --workers 2 --out suite-out/  # CSVs, the table (Markdown, JSON) and a plot
    python tools/suite.py --seeds 0:2 --steps 1500      # a quick look
    python tools/suite.py --set physics.substeps=10     # does a numerical setting change the outcome?
    python tools/suite.py --dask local                  # on a Dask cluster (pip install 'pfarena[dask]')
    python tools/suite.py --baseline before/table.json  # the plot shows an earlier table beside this one

Columns: trips per robot; % of robots with no trip; % of robot-steps stalled; robots with no
arrival and no charge in the last 1,000 steps (a flat robot counts), as a total over the seeds and
as a %; contacts per 1,000 robot-steps by kind (robot-robot, robot-obstacle, robot-wall);
depletions (total); and the % of runs on which ``pfarena check`` passes. See :mod:`pfarena.suite`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pfarena import suite  # noqa: E402
from pfarena.sweep import SweepSpecError, parse_seeds, parse_values  # noqa: E402


def _sizes(text: str) -> list[tuple[int, int]]:
    out = []
    for part in text.split(","):
        try:
            r, o = part.lower().split("x")
            out.append((int(r), int(o)))
        except ValueError:
            raise SystemExit(f"--sizes: expected ROBOTSxOBSTACLES[,...], got {part!r}") from None
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    ap.add_argument("--sizes", type=_sizes, default=list(suite.SIZES), help="ROBOTSxOBSTACLES,... (default: the six sizes)")
    ap.add_argument("--seeds", default="0:10", help="seeds, START:STOP (STOP excluded) or 0,3,5 (default 0:10)")
    ap.add_argument("--steps", type=int, default=suite.STEPS, help="control steps per run (default 3000)")
    ap.add_argument("--stuck-window", type=int, default=suite.STUCK_WINDOW,
                    help="a robot with no arrival or charge in this many final steps is stuck (default 1000)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override a parameter on every level (one value; repeatable)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local processes (default: CPU count)")
    ap.add_argument("--dask", metavar="ADDRESS", help="'local' or a scheduler address such as tcp://host:8786")
    ap.add_argument("--out", type=Path, help="write runs.csv, table.csv, table.json, table.md and suite.png here")
    ap.add_argument("--baseline", type=Path, help="a table.json from an earlier suite run, drawn beside this one")
    ap.add_argument("--title", default="navigation suite", help="plot title")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)

    try:
        seeds = parse_seeds(a.seeds)
        overrides = {}
        for s in a.set:
            key, _, text = s.partition("=")
            vals = parse_values(key.strip(), text.strip())
            if len(vals) != 1:
                raise SweepSpecError(f"--set {s}: the suite takes one value per key")
            overrides[key.strip()] = vals[0]
    except SweepSpecError as e:
        print(f"suite: {e}", file=sys.stderr)
        return 2
    if a.steps <= a.stuck_window:
        print(f"suite: --steps ({a.steps}) must exceed --stuck-window ({a.stuck_window})", file=sys.stderr)
        return 2
    baseline = json.loads(a.baseline.read_text()) if a.baseline else None

    task_list = suite.tasks(a.sizes, seeds, a.steps, overrides, a.stuck_window)
    bar = None
    if not a.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(task_list), unit="run", file=sys.stderr, desc="suite")

    def progress(k: int, total: int) -> None:
        if bar is not None:
            bar.update(1)

    rows = suite.run_suite(task_list, workers=a.workers, dask=a.dask, progress=progress)
    if bar is not None:
        bar.close()
    trows = suite.table(rows)
    md = suite.markdown(trows)
    print(md)
    errors = [r for r in rows if r["status"] != "ok"]
    for r in errors[:10]:
        print(f"error: r{r['robots']} o{r['obstacles']} seed {r['seed']}: {r['error']}", file=sys.stderr)
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        suite.write_csv(rows, a.out / "runs.csv", suite.RUN_COLUMNS)
        tcols = ["size", "robots", "obstacles", "runs", "errors"] + [k for k, _ in suite.TABLE_COLUMNS[2:]]
        suite.write_csv(trows, a.out / "table.csv", tcols)
        (a.out / "table.json").write_text(suite.dumps_table(trows) + "\n")
        (a.out / "table.md").write_text(md + "\n")
        suite.plot(trows, a.out / "suite.png", a.title, baseline)
        print(f"wrote {a.out}/runs.csv, table.csv, table.json, table.md, suite.png")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
