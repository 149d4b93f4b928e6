"""Helpers shared by the subcommands: loading a level with its file name in errors, progress bars."""

from __future__ import annotations

import sys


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

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit="step", disable=not enabled, file=sys.stderr,
                dynamic_ncols=True, leave=False)
