"""Helpers shared by the subcommands: loading a level with its file name in errors, progress bars."""

from __future__ import annotations

import sys
from pathlib import Path


class UsageError(ValueError):
    """Bad command-line input detected after parsing (exit 2)."""


def load(path: str, reader=None, missing_hint: str = ""):
    """Read a level for a command with ``reader(path)`` (default: ``load_level``). LevelError
    messages get the file name in front; a missing file or a directory is a UsageError."""
    from ..level import LevelError, load_level

    try:
        return (reader or load_level)(path)
    except LevelError as e:
        e.file = path
        raise
    except FileNotFoundError:
        raise UsageError(f"{path}: no such level file{missing_hint}") from None
    except IsADirectoryError:
        raise UsageError(f"{path}: is a directory, not a level file") from None


def _int_at_least(text: str, lo: int) -> int:
    import argparse

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < lo:
        raise argparse.ArgumentTypeError(f"expected a number >= {lo}, got {v}")
    return v


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    return _int_at_least(text, 1)


def nonneg_int(text: str) -> int:
    """argparse type: a whole number >= 0."""
    return _int_at_least(text, 0)


def progress(total: int, desc: str, enabled: bool | None = None):
    """A tqdm bar on stderr with an ETA; silent when stderr is not a terminal (or enabled=False)."""
    from tqdm import tqdm

    from ..errors import raise_if_swallowed

    class Bar(tqdm):
        def update(self, n=1):
            raise_if_swallowed()  # a SIGTERM whose exception a library caught still stops the loop
            return super().update(n)

    if enabled is None:
        enabled = sys.stderr.isatty()
    return Bar(total=total, desc=desc, unit="step", disable=not enabled, file=sys.stderr,
                dynamic_ncols=True, leave=False)


#: What the commands that draw with matplotlib import first (:func:`import_held`).
PLOTTING = ("matplotlib", "matplotlib.backends.backend_agg", "matplotlib.figure")


def import_held(*modules: str) -> None:
    """Import ``modules`` with SIGINT/SIGTERM held until they are loaded (then raised as usual).
    matplotlib's compiled modules (``ft2font``, ``_backend_agg``) are pybind11 ones whose
    initialisation runs Python code: a Terminated raised in there becomes "ImportError:
    initialization failed" (a traceback, not exit 143), and the half-initialised module aborts
    the interpreter as it exits."""
    import importlib

    from ..output import signals_deferred

    with signals_deferred():
        for name in modules:
            importlib.import_module(name)


SET_HELP = ("set a parameter for this run, e.g. field.beta=3 or controller.mode=sum (repeatable; keys "
            "as in docs/level-format.md; the level file is not changed)")


def refuse_existing(path: str, overwrite: bool) -> None:
    """Refuse to write over a directory, or over a file unless ``--overwrite``."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{path}: is a directory")
    if p.exists() and not overwrite:
        raise UsageError(f"{path}: exists (pass --overwrite to replace it)")


def add_run_args(p) -> None:
    """``--steps N``, ``--seed S`` and ``--set``: how one run of a level differs from its file."""
    p.add_argument("--steps", metavar="N", type=positive_int, help="control steps (default: the level's run.steps)")
    p.add_argument("--seed", metavar="S", type=nonneg_int, help="random seed (default: the level's run.seed)")
    add_set_arg(p)


def add_set_arg(p) -> None:
    """``--set SECTION.KEY=VALUE`` (repeatable), as ``pfarena sweep`` reads it, but one value each."""
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="SECTION.KEY=VALUE", help=SET_HELP)


def parse_sets(sets: list[str]) -> dict:
    """``["field.beta=3", ...]`` -> ``{"field.beta": 3}`` with the sweep's parser and messages;
    a list or a range (``10:60:6``) is refused here: one run takes one value."""
    from ..sweep import SweepSpecError, parse_set

    out: dict = {}
    for text in sets:
        if text.partition("=")[0].strip() == "run.seed":
            raise UsageError("--set run.seed: use --seed to choose the seed")
        try:
            key, values = parse_set(text)
        except SweepSpecError as e:
            raise UsageError(str(e)) from None
        if len(values) != 1:
            raise UsageError(f"--set {text}: one value per run (lists and ranges are for `pfarena sweep`)")
        if key in out:
            raise UsageError(f"--set {key}: given more than once")
        out[key] = values[0]
    return out


def apply_sets(level, sets: list[str]):
    """The level with ``--set`` values applied and re-validated by the loader; a bad key or value
    is a LevelError whose file is ``--set`` (exit 2, ``--set: field.beta: must be ...``)."""
    from ..level import LevelError

    overrides = parse_sets(sets)
    if not overrides:
        return level
    try:
        return level.with_overrides(overrides)
    except LevelError as e:
        e.file = "--set" if e.path in overrides else getattr(e, "file", None)
        raise


def check_extension(option: str, path: str, endings: tuple[str, ...], what: str) -> None:
    """Refuse an output whose name does not end in one of ``endings`` (case-insensitive): a file's
    extension must say what is in it. UsageError, exit 2, nothing written."""
    if not path.lower().endswith(endings):
        hint = ""
        if option == "--gif" and path.lower().endswith(".png"):
            hint = " (for an animated PNG use --apng)"
        elif option == "--apng" and path.lower().endswith(".gif"):
            hint = " (for a GIF use --gif)"
        raise UsageError(f"{option} {path}: writes {what}, so the name must end in "
                         f"{' or '.join(endings)}{hint}")


CONTROLLER_HELP = ("drive the robots with your own controller: MODULE:CLASS or FILE.py:CLASS, a class with "
                   "command(state) -> (N, 2) velocities in units/s (see docs/controllers.md); default: the "
                   "level's potential-field controller")


def add_controller_args(p, brake: bool = True) -> None:
    """``--controller MODULE:CLASS`` and (with ``brake``) ``--brake``: the field's safety brake on
    its commands."""
    p.add_argument("--controller", metavar="MODULE:CLASS", help=CONTROLLER_HELP)
    if not brake:
        return
    p.add_argument("--brake", action="store_true",
                   help="pass --controller's commands through the field's safety brake (default: they go to "
                        "the physics as returned, bounded to the top speed)")


def controller_factory(args):
    """A function ``level -> controller`` for ``--controller`` (imported and checked now, so a bad
    spec fails before any output is opened), or None for the field controller."""
    spec = getattr(args, "controller", None)
    if getattr(args, "brake", False) and not spec:
        raise UsageError("--brake applies to --controller's commands (the field controller brakes as the "
                         "level's controller.safety says)")
    if not spec:
        return None
    from ..controllers.loader import load_factory, make_controller

    load_factory(spec)
    return lambda level: make_controller(spec, level)
