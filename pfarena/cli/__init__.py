"""The ``pfarena`` command line: ``build_parser()`` and ``main(argv) -> int``.

The only place that prints or picks exit codes:

* 0 success; 1 runtime or I/O failure (or a failed ``check``); 2 bad input (a bad level, a
  bad flag, an output path that is refused); 130 interrupted (Ctrl-C); 128+N ended by signal N
  (143 for SIGTERM), after the same cleanup as Ctrl-C.
* Errors are one line on stderr, ``pfarena: error: ...``, with no traceback.

Each subcommand lives in its own module with ``register(subparsers)``, which sets
``func(args) -> int`` on its parser.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading

from ..errors import InputError, Terminated, note_arrived, note_raised
from ..level import LevelError
from . import check, convert, edit, figures, level_cmd, play, report, sweep, validate
from .common import UsageError

COMMANDS = (play, check, sweep, validate, figures, report, edit, level_cmd, convert)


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


def _interrupted() -> bool:
    """True while the main thread handles an interruption (Terminated, Ctrl-C's KeyboardInterrupt)
    or an error raised while it did: the code running then is the interruption's cleanup."""
    e = sys.exc_info()[1]
    while e is not None:
        if isinstance(e, KeyboardInterrupt):  # Terminated included
            return True
        e = e.__context__
    return False


@contextlib.contextmanager
def _terminate_like_ctrl_c(seen: list[int]):
    """SIGTERM and SIGHUP raise :class:`Terminated` (a KeyboardInterrupt) in the main thread, so
    temporaries are removed as after Ctrl-C. Handlers are put back afterwards.

    Yields ``ended``, to be called (with any argument) as the command returns: a signal after that
    is only noted. A signal that arrives while an interruption is being handled is only noted too
    (the user's second, or the one the resending thread sent as its wait ended just when the main
    thread took the previous one), so that it cannot cut the first one's cleanup short."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    in_hook = threading.Event()  # set while redeliver runs: a signal then is sent again later
    delivered = threading.Event()  # set once the handler has raised outside a finaliser
    closing = threading.Event()  # set as the command ends: a late resent signal is only noted
    ended: list = []  # appended to as the command returns (a C call: no handler runs inside it)

    def handler(signum, frame):
        seen.append(signum)
        if ended or closing.is_set():
            return  # the command is ending already (a resent signal still on its way)
        if in_hook.is_set():
            return  # inside redeliver itself: the resending thread tries again in a moment
        if _interrupted():
            return  # the cleanup of an interruption is running
        delivered.set()
        note_raised(signum)  # checked once per step by the progress bar, should a library swallow it
        raise Terminated(signum)

    def resend(signum):
        # SIGINT keeps Python's own handler, which cannot tell us it ran: it is sent once
        for _ in range(500 if signum in old else 1):  # ~10 s, should each one land in a finaliser
            if delivered.wait(0.02):
                return
            os.kill(os.getpid(), signum)

    old_hook = sys.unraisablehook
    resenders: list[threading.Thread] = []

    def redeliver(unraisable):
        """A signal's exception raised inside a finaliser (``__del__``, a weakref callback) is
        swallowed by Python; deliver the signal again so the command still stops."""
        exc = unraisable.exc_value
        if isinstance(exc, KeyboardInterrupt):  # Terminated included
            signum = exc.signum if isinstance(exc, Terminated) else signal.SIGINT
            # from another thread, until the handler has run outside any finaliser; however long
            # this thread takes to start on a loaded machine, a signal landing here is not lost
            delivered.clear()
            in_hook.set()
            try:
                note_arrived()  # the resending thread delivers it: the progress bar must not as well
                t = threading.Thread(target=resend, args=(signum,), daemon=True)
                resenders.append(t)
                t.start()
            finally:
                in_hook.clear()
        else:
            old_hook(unraisable)

    old = {}
    for s in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if s is not None and signal.getsignal(s) in (signal.SIG_DFL, signal.default_int_handler):
            old[s] = signal.signal(s, handler)
    sys.unraisablehook = redeliver
    try:
        yield ended.append
    finally:
        closing.set()
        delivered.set()  # a resending thread still running stops, and has sent its last signal ...
        for t in resenders:
            t.join(timeout=5.0)
        sys.unraisablehook = old_hook
        for s, h in old.items():  # ... before the default handlers (which would kill) are back
            signal.signal(s, h)
        note_arrived()  # whatever happened, nothing is outstanding for the next command in this process


def main(argv: list[str] | None = None) -> int:
    seen: list[int] = []
    with _terminate_like_ctrl_c(seen) as ended:
        rc = _main(argv, ended)
    if seen and rc == 130:  # a command that reports its own interruption (sweep) returns 130
        rc = 128 + seen[0]
    return rc


def _main(argv: list[str] | None, ended=None) -> int:
    """Run the command; ``ended`` (if given) is called as it returns, whichever way."""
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
    except Terminated as e:
        err(f"{signal.Signals(e.signum).name}: terminated; nothing was written")
        return 128 + e.signum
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
    finally:
        if ended is not None:
            ended(True)
