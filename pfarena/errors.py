"""The one exception base the command line maps to exit 2 ("bad input") besides LevelError.

Modules that refuse a request before doing any work (an output path that cannot be used, a frame
too large to draw) raise a subclass, so the CLI needs no knowledge of them. Standard library only.
"""


class InputError(ValueError):
    """A request that cannot be carried out as asked; nothing was done (exit 2)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP) arrived: raised in the main thread like Ctrl-C's KeyboardInterrupt, so
    that every ``finally`` and every output's cleanup runs exactly as for Ctrl-C."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


# Signals whose Terminated was raised by the command line's handler and has not yet reached the
# command's top level. A library that catches BaseException (or C code that clears the error) can
# swallow the exception; a long loop calls :func:`raise_if_swallowed` once per step so the signal
# still stops the command, one step later.
_raised: list[int] = []


def note_raised(signum: int) -> None:
    _raised.append(signum)


def note_arrived() -> None:
    """The Terminated reached the command's top level: nothing is outstanding."""
    _raised.clear()


def raise_if_swallowed() -> None:
    """Raise Terminated again if one was raised and the command is still running its loop."""
    if _raised:
        signum = _raised[0]
        _raised.clear()
        raise Terminated(signum)
