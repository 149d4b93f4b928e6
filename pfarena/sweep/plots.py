"""Summaries and plots of a sweep's rows.

The mean of a metric over replicates (a replicate is one (level_hash, seed) pair:
:func:`replicate_table`), the best combinations (:func:`best_combinations`), whether the seeds of
a sweep give identical runs (:func:`seeds_are_identical`), the plots' footer of fixed settings
(:func:`fixed_settings`) and :func:`plot_summary`: a heatmap over two parameters and
metric-vs-parameter lines.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

from .spec import LevelSource, Task


def _fnum(v: Any) -> float | None:
    if v is None or v == "":
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def replicate_table(rows: Sequence[dict], by: Sequence[str], metric: str) -> dict[tuple, dict[tuple, float]]:
    """``{values of by: {replicate: mean metric}}`` over the ok rows.

    A replicate is one (level_hash, seed) pair: the spread across replicates is the spread across
    seeds (and layouts, for multi-level sweeps). Parameters not in ``by`` are averaged within a
    replicate.
    """
    acc: dict[tuple, dict[tuple, list[float]]] = {}
    for r in rows:
        if r.get("status") != "ok":
            continue
        v = _fnum(r.get(metric))
        if v is None:
            continue
        g = tuple(r.get(k) for k in by)
        rep = (r.get("level_hash"), r.get("seed"))
        acc.setdefault(g, {}).setdefault(rep, []).append(v)
    return {g: {rep: sum(vs) / len(vs) for rep, vs in reps.items()} for g, reps in acc.items()}


def _stats(values: Iterable[float]) -> tuple[float, float, float, float, int]:
    v = list(values)
    n = len(v)
    mean = sum(v) / n
    std = math.sqrt(sum((x - mean) ** 2 for x in v) / n) if n > 1 else 0.0
    return mean, std, min(v), max(v), n


def param_values(tasks_or_rows: Sequence, key: str) -> list:
    """The distinct values of a parameter, in plan order."""
    out: list = []
    for t in tasks_or_rows:
        v = dict(t.params)[key] if isinstance(t, Task) else t.get(key)
        if v not in out:
            out.append(v)
    return out


def best_combination(rows: Sequence[dict], param_keys: Sequence[str], metric: str,
                     maximize: bool = True) -> tuple[dict, float, int] | None:
    """The combination with the best mean metric over its replicates: (params, mean, n)."""
    table = replicate_table(rows, param_keys, metric)
    if not table:
        return None
    pick = max if maximize else min
    g = pick(table, key=lambda g: _stats(table[g].values())[0])
    mean, _, _, _, n = _stats(table[g].values())
    return dict(zip(param_keys, g)), mean, n


@dataclass(frozen=True)
class Best:
    """The best mean of a metric over the combinations of the swept parameters.

    ``combos``: every combination whose mean equals the best (plan order), as ``{key: value}``;
    ``mean``: that mean; ``n``: the distinct replicate counts of those combinations (sorted);
    ``n_combos``: combinations with at least one finished run; ``all_equal``: every one of those
    (two or more) has the same mean, so none is better than another.
    """

    combos: tuple[dict, ...]
    mean: float
    n: tuple[int, ...]
    n_combos: int
    all_equal: bool


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)


def best_combinations(rows: Sequence[dict], param_keys: Sequence[str], metric: str,
                      maximize: bool = True) -> Best | None:
    """Like :func:`best_combination`, but keeps ties: every combination whose mean equals the best
    (within 1e-12, relative), and whether all combinations have the same mean. None without ok rows."""
    table = replicate_table(rows, param_keys, metric)
    if not table:
        return None
    means = {g: _stats(reps.values())[0] for g, reps in table.items()}
    top = (max if maximize else min)(means.values())
    tied = [g for g in means if _same(means[g], top)]
    return Best(tuple(dict(zip(param_keys, g)) for g in tied), top,
                tuple(sorted({len(table[g]) for g in tied})), len(means),
                len(means) > 1 and len(tied) == len(means))


def seeds_are_identical(sources: Sequence[LevelSource], grid: Sequence[tuple[str, Sequence]],
                        seeds: Sequence[int] | None) -> bool:
    """True when more than one seed is asked for but every run has ``controller.noise == 0``: the
    seed only drives the controller noise, so the seeds of a combination give identical runs."""
    if seeds is None or len(seeds) < 2:
        return False
    swept = dict(grid).get("controller.noise")
    if swept is not None:
        try:
            return all(float(v) == 0 for v in swept)
        except (TypeError, ValueError):
            return False
    return all(src.level.controller.noise == 0 for src in sources)


def _label(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def fixed_settings(rows: Sequence[dict], param_keys: Sequence[str]) -> str:
    """The settings every plotted run shares, as one line for the plots' footer: the level, the
    step count and each ``--set`` parameter with a single value; the rest are the level's own."""
    parts = []
    levels = sorted({str(r.get("level")) for r in rows})
    parts.append(f"level {levels[0]}" if len(levels) == 1 else f"{len(levels)} levels")
    steps = sorted({r.get("steps") for r in rows}, key=str)
    if len(steps) == 1:
        parts.append(f"{steps[0]} steps")
    for k in param_keys:
        vals = param_values(rows, k)
        if len(vals) == 1:
            parts.append(f"{k}={_label(vals[0])}")
    return "fixed: " + ", ".join(parts) + "; every other parameter as in the level file"


def plot_summary(rows: Sequence[dict], param_keys: Sequence[str], metric: str, out_dir: str | os.PathLike,
                 heatmap: tuple[str, str] | None = None, title: str = "") -> list[Path]:
    """Draw ``heatmap_<metric>.png`` (mean over replicates, two swept parameters) and, for every
    swept parameter with two or more values, ``lines_<metric>_<param>.png``: the mean metric
    against the parameter, one line per value of another swept parameter (when there is one with
    at most 8 values), a band for mean +- std and a lighter one for min..max across replicates.

    Rows must carry Python values (as :func:`~pfarena.sweep.driver.run_sweep` returns them). Returns
    the written paths.
    matplotlib is imported here, with the Agg canvas (no display needed).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..output import AtomicFile
    from ..textsafe import mpl_text

    out = Path(out_dir)
    title = mpl_text(title)  # a level name is shown as written, never parsed as mathtext
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return []
    swept = [k for k in param_keys if len(param_values(ok, k)) > 1]
    fixed = mpl_text(fixed_settings(ok, param_keys))
    floor = 0.0 if all((_fnum(r.get(metric)) or 0.0) >= 0 for r in ok) else None  # counts, distances, %
    n_reps = len({(r.get("level_hash"), r.get("seed")) for r in ok})
    n_levels = len({r.get("level_hash") for r in ok})
    rep_word = (f"{n_reps} seed{'s' if n_reps != 1 else ''}" if n_levels == 1
                else f"{n_reps} (level, seed) replicates")
    written: list[Path] = []

    def save(fig, name: str) -> None:
        FigureCanvasAgg(fig)
        path = out / name
        with AtomicFile(path, "wb", confined=True) as fh:
            fig.savefig(fh, format="png", dpi=110)
        written.append(path)

    # heatmap ---------------------------------------------------------------------------------
    pair = tuple(heatmap) if heatmap else (tuple(swept[:2]) if len(swept) >= 2 else None)
    if pair:
        kx, ky = pair
        xs, ys = param_values(ok, kx), param_values(ok, ky)
        try:
            xs, ys = sorted(xs), sorted(ys)
        except TypeError:
            pass
        table = replicate_table(ok, (kx, ky), metric)
        grid = [[math.nan] * len(xs) for _ in ys]
        for (x, y), reps in table.items():
            grid[ys.index(y)][xs.index(x)] = _stats(reps.values())[0]
        fig = Figure(figsize=(max(5.0, 0.7 * len(xs) + 3), max(4.0, 0.5 * len(ys) + 2.5)))
        ax = fig.add_subplot()
        import numpy as np

        arr = np.ma.masked_invalid(np.array(grid, dtype=float))
        cmap = __import__("matplotlib").colormaps["viridis"].with_extremes(bad="#bbbbbb")
        im = ax.imshow(arr, origin="lower", aspect="auto", cmap=cmap, interpolation="nearest")
        ax.set_xticks(range(len(xs)), [_label(x) for x in xs], rotation=45 if len(xs) > 8 else 0)
        ax.set_yticks(range(len(ys)), [_label(y) for y in ys])
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
        if len(xs) * len(ys) <= 144:
            finite = arr.compressed()
            mid = (finite.min() + finite.max()) / 2 if finite.size else 0.0
            for j, row in enumerate(grid):
                for i, v in enumerate(row):
                    if math.isfinite(v):
                        ax.text(i, j, f"{v:.3g}", ha="center", va="center", fontsize=8,
                                color="black" if v > mid else "white")
        fig.colorbar(im, ax=ax, label=f"{metric} (mean)")
        fig.text(0.01, 0.005, fixed, fontsize=7, color="#444", va="bottom", wrap=True)
        rest = [k for k in swept if k not in pair]
        also = f"\n(averaged over {', '.join(rest)})" if rest else ""
        ax.set_title(f"{title + ': ' if title else ''}{metric}, mean over {rep_word}{also}", fontsize=10)
        fig.tight_layout(rect=(0, 0.05, 1, 1))
        save(fig, f"heatmap_{metric}.png")

    # lines -----------------------------------------------------------------------------------
    colors = __import__("matplotlib").colormaps["tab10"]
    for kx in swept:
        xs = param_values(ok, kx)
        try:
            xs = sorted(xs)
        except TypeError:
            pass
        numeric = all(isinstance(x, (int, float)) for x in xs)
        others = [k for k in swept if k != kx and len(param_values(ok, k)) <= 8]
        kl = others[0] if others else None
        groups = param_values(ok, kl) if kl else [None]
        try:
            groups = sorted(groups)
        except TypeError:
            pass
        one = len(groups) == 1
        # a categorical axis gets points with whiskers, dodged per group; a numeric one lines and bands
        dodge = 0.0 if numeric else min(0.6 / len(groups), 0.15)
        pos = {x: (float(x) if numeric else float(i)) for i, x in enumerate(xs)}
        fig = Figure(figsize=(6.4, 4.2))
        ax = fig.add_subplot()
        table = replicate_table(ok, (kx, kl) if kl else (kx,), metric)
        for gi, gv in enumerate(groups):
            pts = []
            for x in xs:
                reps = table.get((x, gv) if kl else (x,))
                if reps:
                    pts.append((pos[x] + dodge * (gi - (len(groups) - 1) / 2), *_stats(reps.values())))
            if not pts:
                continue
            px, mean = [p[0] for p in pts], [p[1] for p in pts]
            lo_sd, hi_sd = [p[1] - p[2] for p in pts], [p[1] + p[2] for p in pts]
            if floor is not None:  # a metric that cannot be negative: the band stops at 0
                lo_sd = [max(floor, v) for v in lo_sd]
            lo, hi = [p[3] for p in pts], [p[4] for p in pts]
            c = colors(gi % 10)
            label = f"{kl} = {_label(gv)}" if kl else "mean"
            if numeric:
                if one:
                    ax.fill_between(px, lo, hi, color=c, alpha=0.13, linewidth=0, label="min–max")
                ax.fill_between(px, lo_sd, hi_sd, color=c, alpha=0.3, linewidth=0,
                                label="± std" if one else None)
                ax.plot(px, mean, "o-", color=c, ms=4, lw=1.6, label=label)
            else:
                ax.vlines(px, lo, hi, color=c, lw=1, alpha=0.6)
                ax.errorbar(px, mean, yerr=[[m - v for m, v in zip(mean, lo_sd)], [v - m for m, v in zip(mean, hi_sd)]],
                            fmt="o", color=c, ms=5, lw=2.2, capsize=4, label=label)
        if not numeric:
            ax.set_xticks(range(len(xs)), [_label(x) for x in xs])
            ax.set_xlim(-0.5, len(xs) - 0.5)
        ax.set_xlabel(kx)
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        clip = " (not below 0)" if floor is not None else ""
        if numeric:
            spread = f"bands: ± std{clip} and min–max" if one else f"bands: ± std{clip}"
        else:
            spread = f"thick bar: ± std{clip}, thin line: min–max"
        rest = [k for k in swept if k not in (kx, kl)]
        also = f"; averaged over {', '.join(rest)}" if rest else ""
        ax.set_title(f"{title + ': ' if title else ''}{metric} vs {kx}\nmean, {spread} over {rep_word}{also}",
                     fontsize=9)
        fig.text(0.01, 0.005, fixed, fontsize=7, color="#444", va="bottom", wrap=True)
        fig.tight_layout(rect=(0, 0.05, 1, 1))
        save(fig, f"lines_{metric}_{kx}.png")
    return written
