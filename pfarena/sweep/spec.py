"""What a sweep runs: the value syntax, the levels and the plan.

* :func:`parse_set` / :func:`parse_values` / :func:`parse_seeds` read the value syntax
  (``field.beta=10:60:6``, ``field.obstacle_amplitude=5,10,20``, seeds ``0:8``), see docs/sweep.md;
* :class:`LevelSource`, :func:`load_sources` and :func:`random_sources` give the levels of a sweep
  (LEVEL, the ``--levels`` globs, ``--random`` layouts);
* :func:`plan` builds one :class:`Task` per (level, combination, seed) and validates every
  combination through :meth:`pfarena.level.Level.with_overrides` before anything runs; a task's
  key (:func:`task_key`) identifies its run in the journal.
"""

from __future__ import annotations

import glob as _glob
import hashlib
import itertools
import json
import math
import os
from dataclasses import dataclass
from typing import Any, Sequence

from ..level import PARAM_INDEX, SECTIONS, Level, LevelError, load_level, parse_level

_MAX_VALUES = 100_000
#: Most runs one sweep may plan (levels x combinations x seeds), checked before the plan is built.
MAX_RUNS = 1_000_000


class SweepSpecError(ValueError):
    """A sweep specification that cannot be read (bad --set/--seeds syntax, no levels...)."""


# --------------------------------------------------------------------------------------------
# Value syntax
# --------------------------------------------------------------------------------------------


def _number(text: str) -> Any:
    """``"3"`` -> 3, ``"2.5"``/``"1e-3"`` -> float; anything else stays a string (the loader judges it)."""
    t = text.strip()
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        return t


def _tidy(v: float) -> Any:
    """Round away linspace noise (0.30000000000000004 -> 0.3); whole floats become ints."""
    v = float(f"{v:.12g}")
    return int(v) if v.is_integer() and abs(v) < 2**53 else v


def parse_values(key: str, text: str) -> list:
    """The values of one ``--set KEY=TEXT``.

    * ``a:b:n`` -- ``n`` evenly spaced values from ``a`` to ``b`` inclusive (numeric parameters);
    * ``a,b,c`` -- exactly these values;
    * ``a`` -- one value.

    Whole numbers come out as ``int`` (so ``physics.substeps=0:8:5`` gives 0, 2, 4, 6, 8). Values
    are not range-checked here: :func:`plan` hands them to the level loader, whose message is the
    one a user sees. Duplicates are dropped, order is kept.
    """
    p = PARAM_INDEX.get(key)
    text = text.strip()
    if not text:
        raise SweepSpecError(f"--set {key}=: no value given")
    if p is not None and p.kind == "choice":
        vals: list = [t.strip() for t in text.split(",")]
    elif ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise SweepSpecError(f"--set {key}={text}: a range is START:STOP:COUNT (COUNT values, both ends "
                                 f"included), got {len(parts)} part(s)")
        a, b, n = (_number(x) for x in parts)
        if isinstance(a, str) or isinstance(b, str):
            raise SweepSpecError(f"--set {key}={text}: START and STOP must be numbers")
        if not isinstance(n, int) or n < 1 or n > _MAX_VALUES:
            raise SweepSpecError(f"--set {key}={text}: COUNT must be a whole number from 1 to {_MAX_VALUES}, "
                                 f"got {parts[2]!r}")
        if not (math.isfinite(a) and math.isfinite(b)):
            raise SweepSpecError(f"--set {key}={text}: START and STOP must be finite")
        vals = [_tidy(a)] if n == 1 else [_tidy(a + (b - a) * i / (n - 1)) for i in range(n)]
    else:
        vals = [_number(t) for t in text.split(",")]
    if any(v == "" for v in vals):
        raise SweepSpecError(f"--set {key}={text}: empty value in the list")
    return list({(type(v), v): v for v in vals}.values())  # first of each (type, value), in order


def parse_set(text: str) -> tuple[str, list]:
    """``"field.beta=10:60:6"`` -> ``("field.beta", [10, 20, 30, 40, 50, 60])``."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SweepSpecError(f"--set {text!r}: expected SECTION.KEY=VALUES, e.g. field.beta=10:60:6")
    if key == "run.seed":
        raise SweepSpecError("--set run.seed: use --seeds to choose the seeds")
    return key, parse_values(key, value)


def parse_seeds(text: str) -> list[int]:
    """``"0:8"`` -> 0..7 (stop excluded, like ``range``); ``"1,5,9"`` -> those; ``"3"`` -> [3].

    The size of a range is checked before it is expanded: at most 100,000 seeds, each a valid
    ``run.seed``; anything else is a :class:`SweepSpecError` (one line)."""
    t = text.strip()
    p = PARAM_INDEX["run.seed"]
    lo, hi = int(p.minimum), int(p.maximum)
    shown = text if len(text) <= 60 else text[:60] + "..."
    if len(t) > 64 * _MAX_VALUES:
        raise SweepSpecError(f"--seeds: {len(t)} characters, more than {_MAX_VALUES} seeds can take")
    try:
        if ":" in t:
            a, b = (int(x) for x in t.split(":"))
            for s in (a, b - 1):
                if b > a and not lo <= s <= hi:
                    raise SweepSpecError(f"--seeds {shown}: seed {s} is outside {lo}..{hi}")
            if b - a > _MAX_VALUES:
                raise SweepSpecError(f"--seeds {shown}: {b - a} seeds, more than the limit of {_MAX_VALUES}")
            seeds = list(range(a, b))
        else:
            parts = t.split(",")
            if len(parts) > _MAX_VALUES:
                raise SweepSpecError(f"--seeds {shown}: {len(parts)} seeds, more than the limit of {_MAX_VALUES}")
            seeds = [int(x) for x in parts]
    except ValueError as e:
        if isinstance(e, SweepSpecError):
            raise
        raise SweepSpecError(f"--seeds {shown!r}: expected START:STOP (STOP excluded) or a,b,c of whole "
                             "numbers") from None
    if not seeds:
        raise SweepSpecError(f"--seeds {shown}: START:STOP gives no seed (STOP is excluded)")
    for s in seeds:
        if not lo <= s <= hi:
            raise SweepSpecError(f"--seeds {shown}: seed {s} is outside {lo}..{hi}")
    return list(dict.fromkeys(seeds))


# --------------------------------------------------------------------------------------------
# Levels
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LevelSource:
    """One level of a sweep: ``file`` is where it came from ("" for generated ones)."""

    level: Level
    file: str = ""


def load_sources(path: str | None = None, patterns: Sequence[str] = ()) -> list[LevelSource]:
    """LEVEL plus the files matched by each ``--levels`` glob (sorted, deduplicated).

    A bad file raises LevelError with ``.file`` set; a pattern matching nothing raises SweepSpecError.
    """
    files: list[str] = [path] if path else []
    for pat in patterns:
        hits = sorted(_glob.glob(pat))
        if not hits:
            raise SweepSpecError(f"--levels {pat!r}: matches no file")
        files.extend(h for h in hits if not os.path.isdir(h))  # a FIFO or device is refused by the reader
    out = []
    for f in dict.fromkeys(files):
        try:
            out.append(LevelSource(load_level(f), f))
        except LevelError as e:
            e.file = f
            raise
    return out


def random_sources(n: int, *, n_robots: int = 5, n_obstacles: int = 6, seed: int = 0,
                   size: float | None = None, base: Level | None = None) -> list[LevelSource]:
    """``n`` random layouts from :func:`pfarena.generate.random_level`, with seeds ``seed .. seed+n-1``.

    With ``base``, every layout takes base's parameter sections (field, controller, battery,
    physics, run), so a sweep judges base's parameters on many layouts. Raises
    :class:`pfarena.generate.GenerateError` when the layout does not fit.
    """
    from ..generate import random_level

    bd = base.to_dict() if base is not None else None
    out = []
    for k in range(n):
        lv = random_level(n_robots, n_obstacles, seed + k, size=size)
        if bd is not None:
            d = lv.to_dict()
            for sec in SECTIONS:
                d[sec] = bd[sec]
            lv = parse_level(d)
        out.append(LevelSource(lv, ""))
    return out


# --------------------------------------------------------------------------------------------
# Planning
# --------------------------------------------------------------------------------------------


def canonical_json(level: Level) -> str:
    """The level as compact JSON with sorted keys: equal levels give equal text."""
    return json.dumps(level.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Task:
    """One run: a level (after overrides) and a seed, for ``steps`` control steps.

    ``level_json`` is the canonical JSON of the level with the overrides applied; ``params`` the
    swept ``(section.key, value)`` pairs as validated by the loader (``10`` for a float parameter
    becomes ``10.0``); ``key`` the SHA-256 hex digest that identifies the run in the journal.
    """

    key: str
    level_json: str
    level_name: str
    level_file: str
    level_hash: str
    n_robots: int
    params: tuple[tuple[str, Any], ...]
    seed: int
    steps: int
    controller: str = ""  # MODULE:CLASS or /abs/FILE.py:CLASS; "" is the level's field controller

    def ident(self) -> dict:
        """The row's identifying columns (everything but the metrics and status)."""
        d = {"key": self.key, "level": self.level_name, "level_file": self.level_file,
             "level_hash": self.level_hash, "n_robots": self.n_robots, "seed": self.seed, "steps": self.steps}
        if self.controller:
            d["controller"] = self.controller
        d.update(self.params)
        return d


def task_key(level_json: str, seed: int, steps: int, controller: str = "") -> str:
    """SHA-256 of (level JSON after overrides, seed, steps, pfarena version, and the controller
    with its file's contents when one is given): a resumed sweep never reuses results computed by
    another version of the simulator or of the controller."""
    from .. import __version__

    d = {"level": level_json, "seed": int(seed), "steps": int(steps), "pfarena": __version__}
    if controller:
        d["controller"] = controller
        where = controller.rpartition(":")[0]
        if where.endswith(".py") and os.path.isfile(where):
            with open(where, "rb") as fh:
                d["controller_sha256"] = hashlib.sha256(fh.read()).hexdigest()
    return _sha(json.dumps(d, sort_keys=True))


def grid_size(grid: Sequence[tuple[str, Sequence]]) -> int:
    return math.prod(len(v) for _, v in grid)


def plan(sources: Sequence[LevelSource], grid: Sequence[tuple[str, Sequence]], seeds: Sequence[int] | None = None,
         steps: int | None = None, controller: str = "") -> list[Task]:
    """Every (level, combination, seed) as a Task, in a fixed order (levels, then combinations
    with the last ``--set`` varying fastest, then seeds).

    Every combination is applied to every level with ``Level.with_overrides`` first, so an unknown
    key ("did you mean ...?") or a value out of range raises :class:`pfarena.level.LevelError` (with ``.file``
    naming the offending ``--set``) before any run starts. ``seeds=None`` uses each level's
    ``run.seed``; ``steps=None`` each (overridden) level's ``run.steps``. ``controller``
    (``MODULE:CLASS`` or an absolute ``FILE.py:CLASS``) drives every run instead of the field.
    """
    keys = [k for k, _ in grid]
    if "run.seed" in keys:
        raise SweepSpecError("--set run.seed: use --seeds to choose the seeds")
    dup = {k for k in keys if keys.count(k) > 1}
    if dup:
        raise SweepSpecError(f"--set {sorted(dup)[0]}: given more than once (list all values in one --set)")
    if not sources:
        raise SweepSpecError("no level to sweep: give LEVEL, --levels or --random")
    total = len(sources) * grid_size(grid) * (len(seeds) if seeds is not None else 1)
    if total > MAX_RUNS:
        raise SweepSpecError(f"{total:,} runs planned ({len(sources)} level(s) x {grid_size(grid):,} combination(s) "
                             f"x {len(seeds) if seeds is not None else 1:,} seed(s)), over the limit of "
                             f"{MAX_RUNS:,} runs per sweep; split the sweep")
    tasks: list[Task] = []
    seen: set[str] = set()
    combos = list(itertools.product(*(v for _, v in grid)))
    for src in sources:
        base = src.level
        base_hash = _sha(canonical_json(base))[:12]
        for combo in combos:
            ov = dict(zip(keys, combo))
            try:
                lv = base.with_overrides(ov) if ov else base
            except LevelError as e:
                e.file = "--set" if e.path in ov else (src.file or base.name)
                raise
            params = tuple((k, getattr(getattr(lv, k.split(".")[0]), k.split(".")[1])) for k in keys)
            text = canonical_json(lv)
            n = lv.run.steps if steps is None else int(steps)
            for seed in (seeds if seeds is not None else [lv.run.seed]):
                key = task_key(text, seed, n, controller)
                if key in seen:  # e.g. --set 1,1.0 or a level listed twice
                    continue
                seen.add(key)
                tasks.append(Task(key, text, base.name, src.file, base_hash, len(base.robots), params,
                                  int(seed), n, controller))
    return tasks
