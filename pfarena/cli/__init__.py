"""The ``pfarena`` command line: ``build_parser()`` and ``main(argv) -> int``.

The only place that prints or picks exit codes:

* 0 success; 1 runtime or I/O failure (or a failed ``check``); 2 bad input (a bad level, a
  bad flag, an output path that is refused); 130 interrupted (Ctrl-C).
* Errors are one line on stderr, ``pfarena: error: ...``, with no traceback.

Each subcommand lives in its own module with ``register(subparsers)``, which sets
``func(args) -> int`` on its parser.
"""

from __future__ import annotations

import argparse
import sys

from ..errors import InputError
from ..level import LevelError
from . import check, edit, figures, level_cmd, play, report, sweep, validate
from .common import UsageError

COMMANDS = (play, check, sweep, validate, figures, report, edit, level_cmd)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse's own behaviour, minus the usage block)
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pfarena", description="Battery-aware potential-field control of robot teams, "
                     "simulated on pymunk.")
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"pfarena {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for mod in COMMANDS:
        mod.register(sub)
    return parser


def err(message: str) -> None:
    print(f"pfarena: error: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except UsageError as e:
        err(str(e))
        return 2
    except LevelError as e:
        where = getattr(e, "file", None)
        err(f"{where}: {e}" if where else str(e))
        return 2
    except InputError as e:  # an output path that cannot be used, a frame too large, ...
        err(str(e))
        return 2
    except KeyboardInterrupt:
        err("interrupted; nothing was written")
        return 130
    except OSError as e:
        name = f"{e.filename}: " if getattr(e, "filename", None) else ""
        err(f"{name}{e.strerror or e}")
        return 1
    except (ValueError, RuntimeError) as e:
        err(str(e))
        return 1
