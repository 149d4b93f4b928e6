"""Colours and styles: the one place that knows what things look like (frames and figures share it)."""

from __future__ import annotations

#: Robot colours, cycled by robot index (Tableau 10, readable on the heatmap).
ROBOT_COLORS = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (23, 190, 207), (188, 189, 34), (127, 127, 127),
)
OBSTACLE = (45, 45, 50)
OBSTACLE_EDGE = (10, 10, 10)
HOME = (46, 160, 67)
GOAL = (220, 50, 47)
CHARGER = (250, 200, 30)
INK = (20, 20, 20)
PAPER = (250, 250, 250)
HUD_BG = (255, 255, 255)
BATTERY_OK = (60, 180, 75)
BATTERY_LOW = (240, 160, 20)
BATTERY_BAD = (220, 40, 40)
STALLED_RING = (220, 40, 40)
CHARGING_RING = (250, 200, 30)
DEPLETED = (120, 120, 120)
#: Contact rings in frames (a thick ring where a contact began since the last frame, a thin one
#: where a pair still touches), and the contact map's kinds.
CONTACT_RING = (225, 0, 190)
CONTACT_COLORS = {"robot-robot": (225, 0, 190), "robot-obstacle": (20, 80, 230), "robot-wall": (0, 150, 150)}
HEATMAP_CMAP = "YlOrBr"  # low potential near white, obstacle peaks brown: markers and robots stay readable


def robot_color(i: int) -> tuple[int, int, int]:
    return ROBOT_COLORS[i % len(ROBOT_COLORS)]


def robot_color_hex(i: int) -> str:
    r, g, b = robot_color(i)
    return f"#{r:02x}{g:02x}{b:02x}"
