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
