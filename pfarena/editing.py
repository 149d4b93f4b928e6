"""Editing operations on a level's JSON form: add, move, resize, delete and edit items, undo/redo,
inline validation through the loader, and atomic saving.

This module is the model behind the level editor (:mod:`pfarena.editor_gui`) and the scripted
``pfarena level`` commands. It imports no GUI library, prints nothing and picks no exit codes.

The state is a *draft*: a plain ``dict`` in level format v1 (what :meth:`pfarena.level.Level.to_dict` returns),
which may be invalid while someone is building it (a robot dragged into an obstacle, a level with
no goal yet). Every operation is a pure function ``draft -> new draft`` that never mutates its
input (unchanged lists are shared, changed ones copied), so undo is a stack of earlier drafts.

Validation (:func:`validate`) asks the loader (:func:`pfarena.level.validate_level`, which lists
every problem, the first being what :func:`pfarena.level.parse_level` raises) and reports its
one-line messages verbatim, plus the ids of the items at fault: the items the loader's JSON paths
point at, any ids quoted in its messages, and every item a geometric scan finds overlapping or out
of bounds (so that the editor can colour them all, also where the loader stops early).

Coordinates and radii are world units; battery is percent in (0, 100].
"""

from __future__ import annotations

import copy
import math
import os
import re
from dataclasses import dataclass, field
from typing import Any, Callable

from .level import (
    FORMAT,
    PARAM_INDEX,
    VERSION,
    Level,
    LevelError,
    check_param,
    parse_json_text,
    parse_level,
    read_file_capped,
    save_level,
    validate_level,
)

#: The item lists of a level, in file order.
KINDS = ("obstacles", "robots", "homes", "goals", "chargers")
#: Singular names (as typed on the command line) -> list key.
KIND_OF = {"obstacle": "obstacles", "robot": "robots", "home": "homes", "goal": "goals", "charger": "chargers"}
#: Prefix of automatically chosen ids, per kind.
ID_PREFIX = {"obstacles": "o", "robots": "r", "homes": "h", "goals": "g", "chargers": "c"}
#: Kinds whose items are circles with a radius (the others are points).
CIRCLES = ("obstacles", "robots")

DEFAULT_WALL_THICKNESS = 0.2
DEFAULT_OBSTACLE_RADIUS = 1.0
DEFAULT_ROBOT_RADIUS = 0.2
DEFAULT_BATTERY = 100.0
MIN_RADIUS = 0.02

#: Editable fields per kind (``id`` renames and updates robots' references).
FIELDS = {
    "obstacles": ("id", "x", "y", "radius"),
    "robots": ("id", "x", "y", "radius", "battery", "goal", "home", "battery_capacity", "drain_per_unit",
               "drain_per_second", "drain_idle"),
    "homes": ("id", "x", "y"),
    "goals": ("id", "x", "y"),
    "chargers": ("id", "x", "y", "capacity", "rate"),
}
#: Editable fields of the obstacles that have points instead of a centre and a radius (they are
#: moved by dragging or the arrow keys; their points are drawn with the polygon and wall tools).
SHAPE_FIELDS = {"polygon": ("id",), "segment": ("id", "thickness")}
#: Optional numeric fields: an empty value removes the key (the level's default applies).
OPTIONAL_NUMBERS = {"battery_capacity": "positive", "drain_per_unit": "nonneg", "drain_per_second": "nonneg",
                    "drain_idle": "nonneg", "capacity": "slots", "rate": "positive"}

# Messages of the loader that only mean "not finished yet" (a draft may be saved by the CLI).
_INCOMPLETE_PATHS = ("robots", "homes", "goals")


class EditError(ValueError):
    """An edit that cannot be done as asked (unknown id, bad value). One line, no JSON path."""


# --------------------------------------------------------------------------------------------
# Creating and reading drafts
# --------------------------------------------------------------------------------------------


def new_level(width: float = 20.0, height: float = 20.0, name: str = "untitled") -> dict:
    """An empty draft of ``width x height`` world units (not yet valid: it has no robot, home or goal)."""
    for label, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise EditError(f"world {label} must be a positive number, got {v!r}")
    return {"format": FORMAT, "version": VERSION, "name": name,
            "world": {"width": float(width), "height": float(height)},
            "obstacles": [], "robots": [], "homes": [], "goals": [], "chargers": []}


def from_level(level: Level) -> dict:
    """The draft of a valid level (a fresh dict; editing it never touches ``level``)."""
    return level.to_dict()


def check_shape(data: Any) -> dict:
    """Check that a parsed JSON value has the shape the editing operations rely on (world size
    and, per item, a string id and finite numbers), and fill in missing item lists.

    Geometry, references and emptiness are *not* checked here: a draft with a robot inside an
    obstacle opens fine and is shown in red. Raises LevelError naming the JSON path otherwise.
    """
    if not isinstance(data, dict):
        raise LevelError("(top level)", "must be an object")
    world = data.get("world")
    if not isinstance(world, dict):
        raise LevelError("world", "missing or not an object")
    for k in ("width", "height"):
        v = world.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise LevelError(f"world.{k}", f"must be a positive number, got {v!r}")
    out = dict(data)
    for kind in KINDS:
        items = out.get(kind, [])
        if not isinstance(items, list):
            raise LevelError(kind, "must be an array")
        for i, item in enumerate(items):
            if not isinstance(item, dict):
                raise LevelError(f"{kind}[{i}]", "must be an object")
            if not isinstance(item.get("id"), str):
                raise LevelError(f"{kind}[{i}].id", "missing or not a string")
            if kind == "obstacles" and item.get("shape", "circle") != "circle":
                pts = item.get("points")
                if not isinstance(pts, list) or not all(
                        isinstance(q, list) and len(q) == 2 and all(
                            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in q)
                        for q in pts):
                    raise LevelError(f"{kind}[{i}].points", "must be an array of [x, y] number pairs")
                continue  # a polygon or a wall: the loader checks the rest
            for k in ("x", "y") + (("radius",) if kind in CIRCLES else ()) + (("battery",) if kind == "robots" else ()):
                v = item.get(k)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise LevelError(f"{kind}[{i}].{k}", f"must be a finite number, got {v!r}")
        out[kind] = items
    return out


def load_draft(path: str | os.PathLike) -> dict:
    """Read a level file as a draft: strict JSON (the loader's reader, with its size cap and its
    refusal of FIFOs and devices), shape-checked by :func:`check_shape`, but possibly invalid as a
    level. Raises LevelError or OSError."""
    data = parse_json_text(read_file_capped(path))  # a regular file, at most MAX_FILE_BYTES
    try:
        return check_shape(data)
    except LevelError as shape:
        errors = validate_level(data, limit=1)  # the loader's words are better (did you mean ...?)
        raise (errors[0] if errors else shape) from None


# --------------------------------------------------------------------------------------------
# Queries
# --------------------------------------------------------------------------------------------


def items(data: dict, kind: str) -> list[dict]:
    """The items of one kind (``KINDS``), as stored in the draft (do not mutate)."""
    return data.get(kind, [])


def find(data: dict, item_id: str) -> tuple[str, int]:
    """``(kind, index)`` of the item with this id; EditError if there is none."""
    for kind in KINDS:
        for i, it in enumerate(items(data, kind)):
            if it.get("id") == item_id:
                return kind, i
    raise EditError(f"no item has id {item_id!r}")


def get(data: dict, item_id: str) -> dict:
    """The item with this id (do not mutate)."""
    kind, i = find(data, item_id)
    return data[kind][i]


def kind_of(data: dict, item_id: str) -> str:
    return find(data, item_id)[0]


def all_ids(data: dict) -> set[str]:
    return {it["id"] for kind in KINDS for it in items(data, kind)}


def world_size(data: dict) -> tuple[float, float]:
    """``(width, height)`` in world units."""
    return float(data["world"]["width"]), float(data["world"]["height"])


def next_id(data: dict, kind: str) -> str:
    """The first free id ``<prefix><n>`` for a kind, e.g. ``r6`` after ``r1..r5``."""
    kind = _kind(kind)
    used = all_ids(data)
    prefix = ID_PREFIX[kind]
    n = len(items(data, kind)) + 1
    while f"{prefix}{n}" in used:
        n += 1
    # prefer the lowest unused number when there are gaps
    for k in range(1, n):
        if f"{prefix}{k}" not in used:
            return f"{prefix}{k}"
    return f"{prefix}{n}"


def is_shaped(item: dict) -> bool:
    """A polygon or segment obstacle (it has points, not a centre and a radius)."""
    return item.get("shape", "circle") != "circle"


def anchor(item: dict) -> tuple[float, float]:
    """Where an item is placed and labelled: its centre, or a polygon's or wall's bounding-box centre."""
    if is_shaped(item):
        xs = [float(q[0]) for q in item["points"]]
        ys = [float(q[1]) for q in item["points"]]
        return 0.5 * (min(xs) + max(xs)), 0.5 * (min(ys) + max(ys))
    return float(item["x"]), float(item["y"])


def item_fields(data: dict, item_id: str) -> tuple[str, ...]:
    """The editable fields of this item: :data:`FIELDS` of its kind, or :data:`SHAPE_FIELDS` of a
    polygon or wall obstacle."""
    kind, i = find(data, item_id)
    item = data[kind][i]
    if kind == "obstacles" and is_shaped(item):
        return SHAPE_FIELDS.get(item.get("shape"), ("id",))
    return FIELDS[kind]


def shape_summary(item: dict) -> dict:
    """What the editor shows of a polygon or wall obstacle: ``kind`` ("polygon" or "wall"), the
    number of ``points``, the ``centroid`` (a polygon's area centroid, a wall's length-weighted
    midpoint), and ``area`` (polygon) or ``length`` (wall) and ``thickness`` (wall).

    >>> s = shape_summary({"id": "p", "shape": "polygon", "points": [[0, 0], [4, 0], [4, 2], [0, 2]]})
    >>> s["kind"], s["points"], s["centroid"], s["area"]
    ('polygon', 4, (2.0, 1.0), 8.0)
    >>> s = shape_summary({"id": "w", "shape": "segment", "points": [[0, 0], [2, 0], [2, 6]], "thickness": 0.2})
    >>> s["kind"], s["centroid"], s["length"]
    ('wall', (1.75, 2.25), 8.0)
    """
    pts = [(float(a), float(b)) for a, b in item["points"]]
    out: dict[str, Any] = {"points": len(pts)}
    if item.get("shape") == "polygon":
        area2 = cx = cy = 0.0
        for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1]):
            c = x0 * y1 - x1 * y0
            area2 += c
            cx += (x0 + x1) * c
            cy += (y0 + y1) * c
        if area2 != 0.0:
            centroid = (cx / (3.0 * area2), cy / (3.0 * area2))
        else:  # degenerate (all points on a line): their mean
            centroid = (sum(p[0] for p in pts) / len(pts), sum(p[1] for p in pts) / len(pts))
        out.update(kind="polygon", area=abs(area2) / 2.0)
    else:
        total = mx = my = 0.0
        for (x0, y0), (x1, y1) in zip(pts, pts[1:]):
            seg = ((x1 - x0) ** 2 + (y1 - y0) ** 2) ** 0.5
            total += seg
            mx += 0.5 * (x0 + x1) * seg
            my += 0.5 * (y0 + y1) * seg
        centroid = (mx / total, my / total) if total > 0 else pts[0]
        out.update(kind="wall", length=total, thickness=float(item.get("thickness", DEFAULT_WALL_THICKNESS)))
    out["centroid"] = (round(centroid[0], 6) + 0.0, round(centroid[1], 6) + 0.0)
    return out


def _shape_clearance(item: dict, x: float, y: float) -> float:
    from . import shapes
    from .level import Obstacle

    pts = tuple((float(a), float(b)) for a, b in item["points"])
    ob = Obstacle(item["id"], 0.0, 0.0, 0.0, item["shape"], pts, float(item.get("thickness", 0.0)))
    return float(shapes.clearance(ob, [[x, y]], 0.0)[0][0])


def hit_test(data: dict, x: float, y: float, tolerance: float = 0.3) -> str | None:
    """Id of the item under ``(x, y)``: places and robots first (they are drawn on top), then
    obstacles; the nearest wins. ``tolerance`` (world units) is the pick radius of a point item and
    the minimum pick radius of a circle."""
    best: tuple[int, float, str] | None = None
    for rank, kind in enumerate(("homes", "goals", "chargers", "robots", "obstacles")):
        group = 0 if kind != "obstacles" else 1
        for it in items(data, kind):
            if kind == "obstacles" and is_shaped(it):
                d = max(0.0, _shape_clearance(it, x, y))  # 0 inside it
                reach = tolerance
            else:
                d = math.hypot(it["x"] - x, it["y"] - y)
                reach = max(float(it.get("radius", 0.0)), tolerance) if kind in CIRCLES else tolerance
            if d <= reach:
                key = (group, d, it["id"])
                if best is None or key < best:
                    best = key
    return best[2] if best else None


# --------------------------------------------------------------------------------------------
# Operations: draft -> new draft (the input is never mutated)
# --------------------------------------------------------------------------------------------


def _kind(kind: str) -> str:
    k = KIND_OF.get(kind, kind)
    if k not in KINDS:
        raise EditError(f"unknown item kind {kind!r}; expected one of {', '.join(KIND_OF)}")
    return k


def _number(name: str, v: Any, *, positive: bool = False) -> float:
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            raise EditError(f"{name} must be a number, got {v!r}") from None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise EditError(f"{name} must be a finite number, got {v!r}")
    if positive and not v > 0:
        raise EditError(f"{name} must be > 0, got {v!r}")
    return float(v)


def _check_id(data: dict, new_id: str, old_id: str | None = None) -> str:
    if not isinstance(new_id, str) or not new_id or len(new_id) > 64 or any(
            c.isspace() or not c.isprintable() for c in new_id):
        raise EditError(f"id must be 1 to 64 printable characters without spaces, got {new_id!r}")
    if new_id != old_id and new_id in all_ids(data):
        raise EditError(f"id {new_id!r} is already used")
    return new_id


def _replace_item(data: dict, kind: str, i: int, item: dict | None) -> dict:
    out = dict(data)
    lst = list(data[kind])
    if item is None:
        del lst[i]
    else:
        lst[i] = item
    out[kind] = lst
    return out


def add_item(data: dict, kind: str, x: float, y: float, *, item_id: str | None = None,
             radius: float | None = None, battery: float | None = None, goal: str | None = None,
             home: str | None = None) -> tuple[dict, str]:
    """Add an item at ``(x, y)``; returns ``(new_draft, id)``. Defaults: id :func:`next_id`,
    obstacle radius 1, robot radius 0.2 (or that of the last robot), battery 100. A robot's
    ``goal``/``home`` default to the loader's (the first goal/home) and are then not written."""
    kind = _kind(kind)
    x, y = _number("x", x), _number("y", y)
    item_id = _check_id(data, item_id) if item_id is not None else next_id(data, kind)
    item: dict[str, Any] = {"id": item_id, "x": x, "y": y}
    if kind == "obstacles":
        item["radius"] = _number("radius", DEFAULT_OBSTACLE_RADIUS if radius is None else radius, positive=True)
    elif radius is not None:
        if kind != "robots":
            raise EditError(f"a {kind[:-1]} is a point and has no radius")
    if kind == "robots":
        prev = items(data, "robots")
        default_r = prev[-1]["radius"] if prev else DEFAULT_ROBOT_RADIUS
        item["radius"] = _number("radius", default_r if radius is None else radius, positive=True)
        b = _number("battery", DEFAULT_BATTERY if battery is None else battery, positive=True)
        if b > 100:
            raise EditError(f"battery must be in (0, 100], got {b:g}")
        item["battery"] = b
        for key, ref, target in (("goal", goal, "goals"), ("home", home, "homes")):
            if ref is not None:
                if ref not in {p["id"] for p in items(data, target)}:
                    raise EditError(f"no {key} has id {ref!r}")
                item[key] = ref
    else:
        if battery is not None:
            raise EditError(f"only robots have a battery, not a {kind[:-1]}")
        if goal is not None or home is not None:
            raise EditError(f"only robots serve a goal and a home, not a {kind[:-1]}")
    out = dict(data)
    out[kind] = [*items(data, kind), item]
    return out, item_id


def add_shape(data: dict, shape: str, points, *, thickness: float | None = None,
              item_id: str | None = None) -> tuple[dict, str]:
    """Add a ``polygon`` obstacle through ``points`` ``[(x, y), ...]``, or a ``segment`` wall
    (``thickness`` wide, default 0.2); returns ``(new_draft, id)``. The loader checks the shape
    (simple polygon, points inside the world) when the draft is saved or played."""
    if shape not in ("polygon", "segment"):
        raise EditError(f"shape must be polygon or segment, got {shape!r}")
    pts = [[_number("x", x), _number("y", y)] for x, y in points]
    least = 3 if shape == "polygon" else 2
    if len(pts) < least:
        raise EditError(f"a {shape} needs at least {least} points, got {len(pts)}")
    item_id = _check_id(data, item_id) if item_id is not None else next_id(data, "obstacles")
    item: dict[str, Any] = {"id": item_id, "shape": shape, "points": pts}
    if shape == "segment":
        item["thickness"] = _number("thickness", DEFAULT_WALL_THICKNESS if thickness is None else thickness,
                                    positive=True)
    elif thickness is not None:
        raise EditError("a polygon has no thickness")
    out = dict(data)
    out["obstacles"] = [*items(data, "obstacles"), item]
    return out, item_id


def move_item(data: dict, item_id: str, x: float, y: float) -> dict:
    """Move an item's centre (a polygon's or wall's :func:`anchor`) to ``(x, y)``."""
    kind, i = find(data, item_id)
    if is_shaped(data[kind][i]):
        ax_, ay_ = anchor(data[kind][i])
        dx, dy = _number("x", x) - ax_, _number("y", y) - ay_
        pts = [[round(float(a) + dx, 6), round(float(b) + dy, 6)] for a, b in data[kind][i]["points"]]
        return _replace_item(data, kind, i, dict(data[kind][i], points=pts))
    item = dict(data[kind][i], x=_number("x", x), y=_number("y", y))
    return _replace_item(data, kind, i, item)


def resize_item(data: dict, item_id: str, radius: float | None = None, *, factor: float | None = None) -> dict:
    """Set a circle's radius, or multiply it by ``factor``; clamped to at least ``MIN_RADIUS``."""
    kind, i = find(data, item_id)
    if kind not in CIRCLES:
        raise EditError(f"{item_id!r} is a {kind[:-1]}, which has no radius")
    if is_shaped(data[kind][i]):
        raise EditError(f"{item_id!r} is a {data[kind][i]['shape']} obstacle, which has no radius")
    old = float(data[kind][i]["radius"])
    if factor is not None:
        new = old * _number("factor", factor, positive=True)
    else:
        new = _number("radius", radius, positive=True)
    new = max(MIN_RADIUS, round(new, 6))
    return _replace_item(data, kind, i, dict(data[kind][i], radius=new))


def delete_item(data: dict, item_id: str) -> dict:
    """Remove an item. Robots that named a deleted goal or home explicitly lose that reference
    and fall back to the first goal/home (the loader's default), so no reference dangles."""
    kind, i = find(data, item_id)
    out = _replace_item(data, kind, i, None)
    if kind in ("goals", "homes"):
        key = kind[:-1]
        robots = items(out, "robots")
        if any(r.get(key) == item_id for r in robots):
            out["robots"] = [{k: v for k, v in r.items() if k != key} if r.get(key) == item_id else r
                             for r in robots]
    return out


def referencing(data: dict, item_id: str) -> list[str]:
    """Ids of robots that name this goal/home explicitly."""
    return [r["id"] for r in items(data, "robots") if r.get("goal") == item_id or r.get("home") == item_id]


def set_field(data: dict, item_id: str, name: str, value: Any) -> dict:
    """Set one field of an item (see :data:`FIELDS`). Values may be strings (as typed in a text
    box). Renaming a goal/home updates the robots that reference it. An empty goal/home string
    removes the robot's explicit reference (the first goal/home is then used)."""
    kind, i = find(data, item_id)
    fields = item_fields(data, item_id)
    if name not in fields:
        what = ("wall" if data[kind][i].get("shape") == "segment" else "polygon obstacle") \
            if kind == "obstacles" and is_shaped(data[kind][i]) else kind[:-1]
        raise EditError(f"a {what} has no field {name!r}; fields: {', '.join(fields)}")
    item = dict(data[kind][i])
    if name == "id":
        new_id = _check_id(data, str(value).strip(), item_id)
        item["id"] = new_id
        out = _replace_item(data, kind, i, item)
        if kind in ("goals", "homes") and new_id != item_id:
            key = kind[:-1]
            out["robots"] = [dict(r, **{key: new_id}) if r.get(key) == item_id else r for r in items(out, "robots")]
        return out
    if name in ("x", "y"):
        item[name] = _number(name, value)
    elif name == "radius":
        item[name] = _number(name, value, positive=True)
    elif name == "thickness":
        item[name] = _number(name, value, positive=True)
    elif name == "battery":
        b = _number(name, value, positive=True)
        if b > 100:
            raise EditError(f"battery must be in (0, 100], got {b:g}")
        item[name] = b
    elif name in OPTIONAL_NUMBERS:
        if str(value).strip() == "":
            item.pop(name, None)
        else:
            v = _number(name, value)
            rule = OPTIONAL_NUMBERS[name]
            if rule == "slots" and (v < 1 or not float(v).is_integer()):
                raise EditError(f"{name} must be a whole number of slots >= 1, got {v:g}")
            if rule == "positive" and not v > 0:
                raise EditError(f"{name} must be > 0, got {v:g}")
            if rule == "nonneg" and v < 0:
                raise EditError(f"{name} must be >= 0, got {v:g}")
            item[name] = int(v) if rule == "slots" else v
    elif name in ("goal", "home"):
        ref = str(value).strip()
        if not ref:
            item.pop(name, None)
        else:
            if ref not in {p["id"] for p in items(data, name + "s")}:
                raise EditError(f"no {name} has id {ref!r}")
            item[name] = ref
    return _replace_item(data, kind, i, item)


def set_world(data: dict, width: float, height: float) -> dict:
    """Change the world size (items outside it become invalid, not moved)."""
    out = dict(data)
    out["world"] = dict(data["world"], width=_number("width", width, positive=True),
                        height=_number("height", height, positive=True))
    return out


def set_name(data: dict, name: str) -> dict:
    return dict(data, name=str(name))


# --------------------------------------------------------------------------------------------
# Parameters (the sections field, controller, battery, physics, run)
# --------------------------------------------------------------------------------------------


def param_value(data: dict, dotted: str) -> Any:
    """The draft's value of ``section.key``, or the parameter's default where the draft has none."""
    p = PARAM_INDEX[dotted]
    sec = data.get(p.section)
    if isinstance(sec, dict) and p.key in sec:
        return sec[p.key]
    return p.default


def param_is_set(data: dict, dotted: str) -> bool:
    """True when the draft states ``section.key`` itself (rather than leaving the default)."""
    p = PARAM_INDEX[dotted]
    sec = data.get(p.section)
    return isinstance(sec, dict) and p.key in sec


def param_from_text(dotted: str, text: str) -> Any:
    """A typed value for ``section.key`` (``"3"`` -> 3, ``"0.5"`` -> 0.5, a choice as typed),
    checked by the loader: LevelError with its message (``field.beta: must be > 1e-09, got -1``)."""
    p = PARAM_INDEX.get(dotted)
    t = str(text).strip()
    value: Any = t
    if p is not None and p.kind != "choice":
        for conv in (int, float):
            try:
                value = conv(t)
                break
            except ValueError:
                continue
    return check_param(dotted, value)


def set_param(data: dict, dotted: str, value: Any) -> dict:
    """Set ``section.key`` (checked by the loader first; LevelError names the key). ``None``
    removes the key, so the default applies again. Returns the new draft (the same object if
    nothing changed)."""
    if dotted not in PARAM_INDEX:
        check_param(dotted, value)  # raises: unknown parameter (did you mean ...?)
    p = PARAM_INDEX[dotted]
    sec = data.get(p.section)
    sec = dict(sec) if isinstance(sec, dict) else {}
    if value is None:
        if p.key not in sec:
            return data
        del sec[p.key]
    else:
        value = check_param(dotted, value)
        if p.key in sec and type(sec[p.key]) is type(value) and sec[p.key] == value:
            return data
        sec[p.key] = value
    out = dict(data)
    if sec:
        out[p.section] = sec
    else:
        out.pop(p.section, None)
    return out


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Validation:
    """The verdict on a draft.

    ``message`` is the loader's one-line message (``""`` when valid); ``path`` its JSON path;
    ``faults`` maps each offending item id to a short reason (the loader's for the item it
    named); ``level`` is the parsed :class:`pfarena.level.Level` when valid. ``incomplete`` is true when the
    only thing the loader objects to is a missing robot, home or goal (a draft in progress).
    ``problems``: every problem the loader lists, one line each (``message`` is the first).
    """

    ok: bool
    message: str = ""
    path: str = ""
    faults: dict[str, str] = field(default_factory=dict)
    level: Level | None = None
    incomplete: bool = False
    problems: tuple[str, ...] = ()

    @property
    def fault_ids(self) -> frozenset[str]:
        return frozenset(self.faults)


_PATH_ITEM = re.compile(r"^(obstacles|robots|homes|goals|chargers)\[(\d+)\]")
_QUOTED = re.compile(r"'([^']*)'")


def validate(data: dict) -> Validation:
    """Validate a draft with the loader, and find every item at fault (see module docstring).

    ``message`` is what :func:`pfarena.level.parse_level` raises; ``problems`` lists every problem the loader
    finds (:func:`pfarena.level.validate_level`, same words)."""
    faults = geometry_faults(data)
    errors = validate_level(copy.deepcopy(data), limit=200)
    if not errors:
        try:
            level = parse_level(copy.deepcopy(data))
        except LevelError as e:  # the two loader entry points disagree: trust the strict one
            errors = [e]
        else:
            if faults:  # the scan is stricter than the loader in no case we know of; report it anyway
                first = next(iter(faults.items()))
                return Validation(False, f"{first[0]}: {first[1]}", "", faults, None, False, (first[1],))
            return Validation(True, "", "", {}, level, False, ())
    known = all_ids(data)
    for e in reversed(errors):  # the first problem's reason wins for the items it names
        ids = set()
        m = _PATH_ITEM.match(e.path or "")
        if m:
            lst = items(data, m.group(1))
            k = int(m.group(2))
            if k < len(lst) and isinstance(lst[k], dict) and isinstance(lst[k].get("id"), str):
                ids.add(lst[k]["id"])
        ids.update(q for q in _QUOTED.findall(e.message) if q in known)
        for i in ids:
            faults[i] = e.message
    first = errors[0]
    incomplete = not faults and all(e.path in _INCOMPLETE_PATHS and "at least one" in e.message for e in errors)
    return Validation(False, str(first), first.path, faults, None, incomplete, tuple(str(e) for e in errors))


def geometry_faults(data: dict) -> dict[str, str]:
    """Every item that is out of bounds or overlaps something, ``{id: reason}``: robots against
    obstacles, robots and the walls; obstacle centres and places outside the world; places
    inside obstacles. A uniform grid of cell ``2 * max radius`` keeps this O(n), not O(n^2).
    Uses the loader's rules (strict ``<`` for overlaps) so that the two agree."""
    w, h = world_size(data)
    out: dict[str, str] = {}
    obs = [o for o in items(data, "obstacles") if o.get("shape", "circle") == "circle"]
    robots = [r for r in items(data, "robots")]
    circles = [(o["id"], float(o["x"]), float(o["y"]), float(o["radius"]), True) for o in obs]
    circles += [(r["id"], float(r["x"]), float(r["y"]), float(r["radius"]), False) for r in robots]
    rmax = max((c[3] for c in circles), default=1.0)
    cell = max(2.0 * rmax, 1e-6)
    grid: dict[tuple[int, int], list[int]] = {}
    for k, (_, x, y, _, _) in enumerate(circles):
        grid.setdefault((math.floor(x / cell), math.floor(y / cell)), []).append(k)

    def note(i: str, why: str) -> None:
        out.setdefault(i, why)

    for oid, x, y, r, is_obs in circles:
        if is_obs:
            if not (0 <= x <= w and 0 <= y <= h):
                note(oid, f"obstacle {oid!r} lies outside the {w:g} x {h:g} world")
        elif not (r <= x <= w - r and r <= y <= h - r):
            note(oid, f"robot {oid!r} lies outside the {w:g} x {h:g} world")
    for k, (rid, x, y, r, is_obs) in enumerate(circles):
        if is_obs:
            continue
        cx, cy = math.floor(x / cell), math.floor(y / cell)
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for j in grid.get((gx, gy), ()):
                    if j == k:
                        continue
                    oid, ox, oy, orad, o_is_obs = circles[j]
                    if math.hypot(x - ox, y - oy) < r + orad:
                        what = "obstacle" if o_is_obs else "robot"
                        note(rid, f"robot {rid!r} overlaps {what} {oid!r}")
                        note(oid, f"{what} {oid!r} overlaps robot {rid!r}")
    for kind in ("homes", "goals", "chargers"):
        for p in items(data, kind):
            px, py = float(p["x"]), float(p["y"])
            if not (0 <= px <= w and 0 <= py <= h):
                note(p["id"], f"{kind[:-1]} {p['id']!r} lies outside the {w:g} x {h:g} world")
                continue
            cx, cy = math.floor(px / cell), math.floor(py / cell)
            for gx in (cx - 1, cx, cx + 1):
                for gy in (cy - 1, cy, cy + 1):
                    for j in grid.get((gx, gy), ()):
                        oid, ox, oy, orad, o_is_obs = circles[j]
                        if o_is_obs and math.hypot(px - ox, py - oy) < orad:
                            note(p["id"], f"{kind[:-1]} {p['id']!r} lies inside obstacle {oid!r}")
                            note(oid, f"obstacle {oid!r} covers {kind[:-1]} {p['id']!r}")
    _shaped_faults(data, robots, note)
    return out


def _shaped_faults(data: dict, robots: list, note) -> None:
    """Robots overlapping, and places inside, the draft's polygon and segment obstacles (exact
    clearance, one vectorised pass per shape)."""
    import numpy as np

    from . import shapes
    from .level import Obstacle

    shaped = [o for o in items(data, "obstacles") if o.get("shape", "circle") != "circle"]
    if not shaped:
        return
    places = [(k[:-1], p) for k in ("homes", "goals", "chargers") for p in items(data, k)]
    rpts = np.array([[float(r["x"]), float(r["y"])] for r in robots]).reshape(-1, 2)
    rr = np.array([float(r["radius"]) for r in robots])
    ppts = np.array([[float(p["x"]), float(p["y"])] for _, p in places]).reshape(-1, 2)
    for o in shaped:
        try:
            pts = tuple((float(x), float(y)) for x, y in o["points"])
            ob = Obstacle(o["id"], 0.0, 0.0, 0.0, o["shape"], pts, float(o.get("thickness", 0.0)))
            rc = shapes.clearance(ob, rpts, rr)[0] if len(rpts) else np.empty(0)
            pc = shapes.clearance(ob, ppts, 0.0)[0] if len(ppts) else np.empty(0)
        except (KeyError, TypeError, ValueError):
            continue  # a malformed shape: the loader's message says what is wrong with it
        for k in np.flatnonzero(rc < 0):
            note(robots[k]["id"], f"robot {robots[k]['id']!r} overlaps obstacle {o['id']!r}")
            note(o["id"], f"obstacle {o['id']!r} overlaps robot {robots[k]['id']!r}")
        for k in np.flatnonzero(pc < 0):
            kind, p = places[k]
            note(p["id"], f"{kind} {p['id']!r} lies inside obstacle {o['id']!r}")
            note(o["id"], f"obstacle {o['id']!r} covers {kind} {p['id']!r}")


# --------------------------------------------------------------------------------------------
# Saving
# --------------------------------------------------------------------------------------------


def _as_error(v: Validation) -> LevelError:
    msg = v.message
    if v.path and msg.startswith(v.path + ": "):
        msg = msg[len(v.path) + 2:]
    return LevelError(v.path, msg)


def save(data: dict, path: str | os.PathLike) -> Level:
    """Validate and atomically write a draft with :func:`pfarena.level.save_level` (temporary
    sibling, fsync, ``os.replace``). An invalid draft is not written: LevelError with the
    loader's message. Returns the saved Level (which :func:`pfarena.level.load_level` reads back equal)."""
    v = validate(data)
    if not v.ok:
        raise _as_error(v)
    save_level(v.level, path)
    return v.level


def save_draft(data: dict, path: str | os.PathLike) -> None:
    """Atomically write a draft that may be *incomplete* (no robot, home or goal yet) but has no
    other problem; used by ``pfarena level new/add/rm``. Anything else invalid: LevelError."""
    import json

    from .output import AtomicFile

    v = validate(data)
    if v.ok:
        save_level(v.level, path)
        return
    if not v.incomplete:
        if v.faults and v.path in _INCOMPLETE_PATHS:  # unfinished *and* broken: name the broken item
            fid, why = next(iter(v.faults.items()))
            kind, i = find(data, fid)
            raise LevelError(f"{kind}[{i}]", why)
        raise _as_error(v)
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    with AtomicFile(path, "w") as fh:
        fh.write(text)


# --------------------------------------------------------------------------------------------
# Undo/redo
# --------------------------------------------------------------------------------------------


class Editor:
    """A draft with an undo/redo history.

    ``editor.do(add_item, "robots", 3, 4)`` applies an operation (any function ``draft, *args ->
    draft`` or ``-> (draft, value)``), records the previous draft for :meth:`Editor.undo`, clears the
    redo stack and returns the operation's value (or None). Consecutive operations that pass the
    same ``merge`` key (a drag, a run of scroll-wheel steps) become one undo step.
    """

    def __init__(self, data: dict, path: str | os.PathLike | None = None, limit: int = 500):
        self.state = check_shape(data)
        self.path = os.fspath(path) if path is not None else None
        self.limit = limit
        self._undo: list[dict] = []
        self._redo: list[dict] = []
        self._merge: object = None
        self._saved_state: dict | None = None
        self._validation: tuple[dict, Validation] | None = None

    @classmethod
    def open(cls, path: str | os.PathLike) -> "Editor":
        ed = cls(load_draft(path), path)
        ed._saved_state = ed.state
        return ed

    @classmethod
    def create(cls, path: str | os.PathLike | None, width: float, height: float) -> "Editor":
        ed = cls(new_level(width, height, "untitled"), path)
        ed._saved_state = ed.state  # nothing to lose yet: an untouched new level is not "modified"
        return ed

    # -- history -----------------------------------------------------------------------------

    def do(self, op: Callable, *args, merge: object = None, **kwargs):
        result = op(self.state, *args, **kwargs)
        new, value = result if isinstance(result, tuple) else (result, None)
        if new is self.state:
            return value
        if merge is None or merge != self._merge:
            self._undo.append(self.state)
            if len(self._undo) > self.limit:
                del self._undo[0]
        self._merge = merge
        self._redo.clear()
        self.state = new
        return value

    def undo(self) -> bool:
        if not self._undo:
            return False
        self._redo.append(self.state)
        self.state = self._undo.pop()
        self._merge = None
        return True

    def redo(self) -> bool:
        if not self._redo:
            return False
        self._undo.append(self.state)
        self.state = self._redo.pop()
        self._merge = None
        return True

    def end_merge(self) -> None:
        """Close the current merge group (the next operation starts a new undo step)."""
        self._merge = None

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    @property
    def dirty(self) -> bool:
        return self.state is not self._saved_state

    # -- validation and saving ---------------------------------------------------------------

    def validation(self) -> Validation:
        """:func:`validate` of the current state (cached until the state changes)."""
        if self._validation is None or self._validation[0] is not self.state:
            self._validation = (self.state, validate(self.state))
        return self._validation[1]

    def save(self, path: str | os.PathLike | None = None) -> Level:
        """Save atomically (see :func:`save`); remembers the path. Raises LevelError if invalid,
        OSError if the file cannot be written (the old file is then untouched)."""
        path = os.fspath(path) if path is not None else self.path
        if path is None:
            raise EditError("no file name to save to")
        level = save(self.state, path)
        self.path = path
        self._saved_state = self.state
        return level
