"""``pfarena validate LEVEL...``: check level files without running them.

Prints one line per problem, ``FILE: JSON.PATH: what is wrong`` (the root is ``$``), and
``FILE: ok`` for each valid file unless ``--quiet``. Exit 0 when every level is valid, 2 when
any is not (or cannot be found or read as a file).

Checking goes on past a problem inside one entity or parameter, so a file can yield several
lines (at most ``--max-problems``); the first is always the error that ``play`` or ``check``
would stop at. A valid level whose robots have no path to a charger on the free-space grid gets a
warning line per (robot, charger) pair, ``FILE: warning: robot 'r1' has no path to charger 'c2'``
(not an error: another charger may do). ``--print-schema`` writes the level JSON Schema (draft 2020-12) to stdout.
"""

from __future__ import annotations

import os
import sys


def register(sub) -> None:
    p = sub.add_parser("validate", help="check level files; one line per problem, exit 2 if any is invalid",
                       description="Validate level files: FILE: JSON.PATH: what is wrong, one line per problem. "
                                   "Exit 0 when all are valid, 2 otherwise.")
    p.add_argument("levels", nargs="*", metavar="LEVEL", help="level JSON files")
    p.add_argument("-q", "--quiet", action="store_true", help="print only problems")
    p.add_argument("--max-problems", metavar="N", type=int, default=20,
                   help="report at most N problems per file (default 20; 1: only the first)")
    p.add_argument("--print-schema", action="store_true", help="print the level JSON Schema and exit")
    p.set_defaults(func=run)


def problems(path: str, limit: int = 20) -> list[str]:
    """The problems of the level file at ``path``, each ``JSON.PATH: what is wrong``; [] if valid."""
    from pfarena.level import validate_file

    if os.path.isdir(path):
        return ["$: is a directory, not a level file"]
    try:
        return [str(e) for e in validate_file(path, limit)]
    except FileNotFoundError:
        return ["$: no such file"]
    except OSError as e:
        return [f"$: cannot read: {e.strerror or e}"]


def warnings_for(path: str) -> list[str]:
    """Warnings about a valid level file: robots that cannot reach a charger."""
    from pfarena.energy import unreachable
    from pfarena.level import load_level

    pairs = unreachable(load_level(path))
    return [f"warning: robot {r!r} has no path to charger {c!r} on the free-space grid" for r, c in pairs]


def run(args) -> int:
    from pfarena.cli.common import UsageError
    from pfarena.level import schema_text

    if args.print_schema:
        sys.stdout.write(schema_text())
        return 0
    if not args.levels:
        raise UsageError("validate: give at least one LEVEL file (or --print-schema)")
    if args.max_problems < 1:
        raise UsageError(f"--max-problems: expected a number >= 1, got {args.max_problems}")
    bad = 0
    for path in args.levels:
        found = problems(path, args.max_problems)
        name = " ".join(path.splitlines())
        if found:
            bad += 1
            for line in found:
                print(f"{name}: {line}")
        else:
            for line in warnings_for(path):
                print(f"{name}: {line}")
            if not args.quiet:
                print(f"{name}: ok")
    sys.stdout.flush()
    return 2 if bad else 0
