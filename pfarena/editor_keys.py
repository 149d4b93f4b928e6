"""The level editor's controls: keys, mouse actions and what they do, in one table.

The window's help box, ``pfarena edit --help`` and docs/editor.md are all made from
:data:`CONTROLS` (a test checks that the page lists every line), so they cannot disagree.
Imports nothing heavy: ``pfarena --help`` reads it.
"""

from __future__ import annotations

#: Tool keys -> tool names.
TOOL_KEYS = {"v": "select", "escape": "select", "o": "obstacle", "y": "polygon", "w": "wall", "r": "robot",
             "h": "home", "g": "goal", "c": "charger", "x": "delete"}
#: Key that turns the grid snap on and off.
SNAP_KEY = "n"

#: (control, what it does), in the order the help lists them.
CONTROLS: tuple[tuple[str, str], ...] = (
    ("v / Esc", "select tool: click an item to select it, drag to move it"),
    ("o r h g c", "place an obstacle, robot, home, goal or charger with a click on empty ground"),
    ("y / w", "draw a polygon obstacle / a wall: click its points, Enter finishes it, Esc drops it"),
    ("x", "delete tool: click an item to delete it"),
    ("right click", "delete the item under the mouse"),
    ("drag", "move an item (with any tool)"),
    ("scroll wheel", "resize the selected obstacle or robot by 10 % per notch"),
    ("arrow keys", "nudge the selection by one grid step (0.1 with the snap off); shift: 10 times as far"),
    ("Delete / Backspace", "remove the selected item"),
    (SNAP_KEY, "grid snap on/off (on at start; the step, e.g. 0.5, is about 1/40 of the world)"),
    ("p", "preview: run the level and play the animation in the window (click, p or Esc stops it)"),
    ("ctrl+z / ctrl+y", "undo / redo (ctrl+shift+z redoes too)"),
    ("ctrl+s", "save (atomic; an invalid level is refused, and the status bar says why)"),
    ("Item & world tab", "the selected item's fields, the world size and name, the preview length"),
    ("Parameters tab", "every level parameter by section, with its range; invalid values turn red"),
    ("click a text box", "type a value; Enter applies it and gives the keys back, Esc cancels"),
)


def controls_text(width: int = 20) -> str:
    """The controls as aligned plain-text lines (for ``--help`` and the docs)."""
    return "\n".join(f"  {k:<{width}} {v}" for k, v in CONTROLS)
