"""The level format's name and version, its hard limits, and :class:`LevelError`."""

from __future__ import annotations

FORMAT = "pfarena-level"
VERSION = 1

#: Hard limits, checked before any work that grows faster than linearly.
MAX_FILE_BYTES = 16 * 1024 * 1024
MAX_ENTITIES = 100_000
MAX_NESTING = 32
MAX_WORLD = 1.0e5
MIN_WORLD = 1.0e-2
MIN_RADIUS = 1.0e-3
MAX_STEPS = 10_000_000
MAX_ID_CHARS = 64
MAX_TEXT_CHARS = 4096
MAX_NOTES = 256
#: Physics substeps per control step are bounded: see :func:`_check_costs`.
MAX_SUBSTEPS = 10_000
#: Fraction of the smallest radius a body may travel per substep (``pfarena.physics.TUNNEL_FRACTION``).
SUBSTEP_TRAVEL = 0.5
#: Obstacle shapes, and the most points a polygon or segment obstacle may have.
OBSTACLE_SHAPES = ("circle", "polygon", "segment")
MAX_POINTS = 1000
#: Robots x controller.stall_window positions the stall detector keeps.
MAX_STALL_HISTORY = 10_000_000


#: How the whole document is named in error messages.
ROOT = "$"


class LevelError(ValueError):
    """A level is invalid. ``str(err)`` is one line that starts with the JSON path.

    ``path`` is the JSON path (``""`` for the whole document, shown as ``$``), ``message`` what
    is wrong; ``line`` and ``column`` (1-based) are set for problems found in the JSON text."""

    def __init__(self, path: str, message: str, *, line: int | None = None, column: int | None = None):
        if len(path) > 200:
            path = path[:200] + "..."
        self.path = path
        self.message = " ".join(str(message).splitlines())
        self.line = line
        self.column = column
        super().__init__(f"{path or ROOT}: {self.message}")
