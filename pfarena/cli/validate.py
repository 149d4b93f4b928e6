"""``pfarena validate LEVEL...``: check level files without running them.

Prints one line per problem, ``FILE: JSON.PATH: what is wrong`` (the root is ``$``), and
``FILE: ok (...)`` for each valid file unless ``--quiet``. Exit 0 when every level is valid,
2 when any is not (or cannot be found or read as a file). The loader stops at the first
problem in a file, so a file yields at most one problem line.

``--print-schema`` writes the level JSON Schema (draft 2020-12) to stdout instead.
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
    p.add_argument("--print-schema", action="store_true", help="print the level JSON Schema and exit")
    p.set_defaults(func=run)


def check_file(path: str) -> str | None:
    """None if the level at ``path`` is valid, else the problem as ``JSON.PATH: what is wrong``."""
    from pfarena.level import LevelError, load_level

    try:
        load_level(path)
    except LevelError as e:
        return str(e)
    except FileNotFoundError:
        return "$: no such file"
    except IsADirectoryError:
        return "$: is a directory, not a level file"
    except OSError as e:
        return f"$: cannot read: {e.strerror or e}"
    return None


def run(args) -> int:
    from pfarena.cli.common import UsageError
    from pfarena.level import schema_text

    if args.print_schema:
        sys.stdout.write(schema_text())
        return 0
    if not args.levels:
        raise UsageError("validate: give at least one LEVEL file (or --print-schema)")
    bad = 0
    for path in args.levels:
        if os.path.isdir(path):
            problem = "$: is a directory, not a level file"
        else:
            problem = check_file(path)
        name = " ".join(path.splitlines())
        if problem is not None:
            bad += 1
            print(f"{name}: {problem}")
        elif not args.quiet:
            print(f"{name}: ok")
    sys.stdout.flush()
    return 2 if bad else 0
