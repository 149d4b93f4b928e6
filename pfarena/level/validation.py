"""Loading and validation: the JSON document -> :class:`~pfarena.level.Level`, every problem a one-line
:class:`~pfarena.level.LevelError` naming its JSON path; cost limits checked before geometry."""

from __future__ import annotations

import difflib
import json
import math
import os
from typing import Any, Iterable

from .limits import (
    FORMAT,
    MAX_ENTITIES,
    MAX_ID_CHARS,
    MAX_NESTING,
    MAX_NOTES,
    MAX_POINTS,
    MAX_STALL_HISTORY,
    MAX_SUBSTEPS,
    MAX_TEXT_CHARS,
    MAX_WORLD,
    MIN_RADIUS,
    MIN_WORLD,
    OBSTACLE_SHAPES,
    SUBSTEP_TRAVEL,
    VERSION,
    LevelError,
)
from .model import Charger, Level, Obstacle, Place, Robot
from .params import _SECTION_CLASSES, PARAMS, SECTIONS, _fmt_num
from .reading import (
    _CONTROL,
    _CONTROL_TEXT,
    _SURROGATE,
    _clip,
    _depth,
    _number_problem,
    join_path,
    parse_json_text,
    read_file_capped,
)


def _read_level_file(path: str | os.PathLike) -> Any:
    return parse_json_text(read_file_capped(path))


def load_level(path: str | os.PathLike) -> Level:
    """Read and validate a level file (size checked before reading).

    Raises LevelError (``str(err)`` is ``JSON.PATH: problem``, without the file name) or OSError
    for files that cannot be read."""
    return _build(_read_level_file(path), _Report(), depth_known=True)


def validate_file(path: str | os.PathLike, limit: int = 100) -> list[LevelError]:
    """Every problem of a level file (see :func:`validate_level`); ``[]`` means it loads.
    Raises OSError for files that cannot be read."""
    try:
        data = _read_level_file(path)
    except LevelError as e:
        return [e]
    return validate_level(data, limit, depth_known=True)


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


def _unknown(path: str, key: str, allowed: Iterable[str]) -> LevelError:
    close = difflib.get_close_matches(key, sorted(allowed), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return LevelError(join_path(path, key), f"unknown key{hint}")


class _Enough(Exception):
    """Collect mode has gathered as many problems as it was asked for."""


class _Report:
    """Where non-fatal problems go: raised at once (strict) or collected (``pfarena validate``)."""

    def __init__(self, collect: bool = False, limit: int = 100):
        self.collect = collect
        self.limit = limit
        self.items: list[LevelError] = []

    def __call__(self, err: LevelError) -> None:
        if not self.collect:
            raise err
        self.items.append(err)
        if len(self.items) >= self.limit:
            raise _Enough


_STRICT = _Report()


def _obj(value: Any, path: str, required: Iterable[str], optional: Iterable[str] = (),
         report: _Report = _STRICT) -> dict:
    """Check an object's keys: unknown keys are reported (did you mean ...?), a missing required
    key raises."""
    if not isinstance(value, dict):
        raise LevelError(path, f"must be an object, got {_tname(value)}")
    required = list(required)
    allowed = set(required) | set(optional)
    for k in value:
        if k not in allowed:
            report(_unknown(path, k, allowed))
    for k in required:
        if k not in value:
            raise LevelError(join_path(path, k), "missing required field")
    return value


def _tname(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    return {dict: "an object", list: "an array", str: "a string", int: "a number", float: "a number"}.get(
        type(v), type(v).__name__)


def _num(value: Any, path: str, *, minimum: float | None = None, exclusive: bool = False,
         maximum: float | None = None, integer: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise LevelError(path, f"must be a number, got {_tname(value)}")
    if isinstance(value, int) and _number_problem(str(value)):
        raise LevelError(path, f"must be finite, got an integer of {len(str(value))} digits")
    if not math.isfinite(float(value)):
        raise LevelError(path, f"must be finite, got {value!r}")
    if integer and not float(value).is_integer():
        raise LevelError(path, f"must be a whole number, got {value!r}")
    if minimum is not None:
        if exclusive and not value > minimum:
            raise LevelError(path, f"must be > {_fmt_num(minimum)}, got {value!r}")
        if not exclusive and not value >= minimum:
            raise LevelError(path, f"must be >= {_fmt_num(minimum)}, got {value!r}")
    if maximum is not None and value > maximum:
        raise LevelError(path, f"must be <= {_fmt_num(maximum)}, got {value!r}")
    return int(value) if integer else float(value)


def _str(value: Any, path: str, *, ident: bool = False, multiline: bool = False) -> str:
    if not isinstance(value, str):
        raise LevelError(path, f"must be a string, got {_tname(value)}")
    bad = _SURROGATE.search(value)
    if bad:
        raise LevelError(path, f"is not valid Unicode text (lone surrogate \\u{ord(bad.group()):04x} "
                         f"at index {bad.start()})")
    if ident:
        if not 1 <= len(value) <= MAX_ID_CHARS:
            raise LevelError(path, f"must be 1 to {MAX_ID_CHARS} characters, got {len(value)}")
        if any(c.isspace() or not c.isprintable() for c in value):
            raise LevelError(path, f"must not contain spaces or control characters, got {value!r}")
        return value
    if len(value) > MAX_TEXT_CHARS:
        raise LevelError(path, f"must be at most {MAX_TEXT_CHARS} characters, got {len(value)}")
    bad = (_CONTROL_TEXT if multiline else _CONTROL).search(value)
    if bad:
        raise LevelError(path, f"must not contain control characters, got {bad.group()!r} at index {bad.start()}")
    return value


def _parse_section(data: dict, section: str, report: _Report = _STRICT):
    raw = data.get(section, {})
    params = {p.key: p for p in PARAMS if p.section == section}
    _obj(raw, section, (), params, report)
    values = {}
    for key, p in params.items():
        if key not in raw:
            continue
        path = f"{section}.{key}"
        v = raw[key]
        try:
            if p.kind == "choice":
                v = _str(v, path)
                if v not in p.choices:
                    close = difflib.get_close_matches(v, p.choices, n=1)
                    hint = f" (did you mean {close[0]!r}?)" if close else ""
                    raise LevelError(path, f"must be one of {', '.join(p.choices)}; got {_clip(repr(v), 40)}{hint}")
            else:
                v = _num(v, path, minimum=p.minimum, exclusive=p.exclusive_min, maximum=p.maximum,
                         integer=p.kind == "int")
        except LevelError as e:
            report(e)  # collect mode: the default stands in
            continue
        values[key] = v
    return _SECTION_CLASSES[section](**values)


TOP_REQUIRED = ("format", "version", "world", "robots", "homes", "goals")
TOP_OPTIONAL = ("$schema", "name", "description", "obstacles", "chargers", "notes", *SECTIONS)
LISTS = ("obstacles", "robots", "homes", "goals", "chargers")
#: Fields of each entity kind: (required, optional).
ENTITY_FIELDS = {
    "obstacles": (("id", "x", "y", "radius"), ()),
    "robots": (("id", "x", "y", "radius", "battery"),
               ("goal", "home", "battery_capacity", "drain_per_unit", "drain_per_second", "drain_idle")),
    "homes": (("id", "x", "y"), ()),
    "goals": (("id", "x", "y"), ()),
    "chargers": (("id", "x", "y"), ("capacity", "rate")),
}
#: Largest charger capacity (slots).
MAX_CHARGER_SLOTS = 10_000


def parse_level(data: Any) -> Level:
    """Validate a parsed JSON value (or JSON text) and build a :class:`~pfarena.level.Level`.

    Raises LevelError at the first problem. Order of checks: nesting and sizes first, then
    structure and types, then ranges, references, bounds, costs, and last the geometric overlaps
    (a grid, O(n) for sensible levels). :func:`validate_level` lists every problem instead."""
    return _build(data, _Report())


def validate_level(data: Any, limit: int = 100, *, depth_known: bool = False) -> list[LevelError]:
    """Every problem of a level (parsed JSON value, JSON text or bytes), in the order
    :func:`parse_level` meets them, at most ``limit``; ``[]`` means valid.

    The first item is always the error parse_level raises. After a problem inside one entity
    or parameter, checking goes on with the next one (a bad parameter takes its default, a bad
    entity is left out); problems that leave nothing sensible to check (bad JSON text, a bad
    ``world``, missing top-level keys, sizes over the limits) end the list."""
    report = _Report(collect=True, limit=limit)
    try:
        _build(data, report, depth_known)
    except _Enough:
        pass
    except LevelError as e:
        report.items.append(e)
    return report.items[:limit]


def _build(data: Any, report: _Report, depth_known: bool = False) -> Level:
    """The loader proper. ``depth_known``: ``data`` came from :func:`parse_json_text`, which has
    bounded its nesting already."""
    if isinstance(data, (str, bytes, bytearray)):
        data, depth_known = parse_json_text(data), True
    if not depth_known and _depth(data, MAX_NESTING) > MAX_NESTING:
        raise LevelError("", f"nesting deeper than {MAX_NESTING} levels")
    _obj(data, "", TOP_REQUIRED, TOP_OPTIONAL, report)

    def check(fn, *args, **kw):
        """Run one check; in collect mode a problem is recorded and None returned."""
        try:
            return fn(*args, **kw)
        except LevelError as e:
            report(e)
            return None

    schema = check(_str, data["$schema"], "$schema") if "$schema" in data else ""
    fmt = data["format"]
    if fmt != FORMAT:
        raise LevelError("format", f"must be {FORMAT!r}, got {_clip(repr(fmt), 40)}")
    version = data["version"]
    if isinstance(version, bool) or not isinstance(version, (int, float)) or version != VERSION:
        raise LevelError("version", f"unsupported version {_clip(json.dumps(version, default=repr), 40)}; "
                         f"this pfarena reads version {VERSION}")
    name = check(_str, data.get("name", "untitled"), "name") or "untitled"
    description = check(_str, data.get("description", ""), "description", multiline=True) or ""
    notes = data.get("notes", {})
    if not isinstance(notes, dict):
        report(LevelError("notes", f"must be an object of strings, got {_tname(notes)}"))
        notes = {}
    if len(notes) > MAX_NOTES:
        raise LevelError("notes", f"{len(notes)} notes, over the limit of {MAX_NOTES}")
    good_notes = {}
    for k, v in notes.items():
        if check(_str, k, join_path("notes", k)) is not None and \
                check(_str, v, join_path("notes", k), multiline=True) is not None:
            good_notes[k] = v

    world = _obj(data["world"], "world", ("width", "height"), (), report)
    width = _num(world["width"], "world.width", minimum=MIN_WORLD, maximum=MAX_WORLD)
    height = _num(world["height"], "world.height", minimum=MIN_WORLD, maximum=MAX_WORLD)

    # Sizes before any per-entity work.
    total = 0
    for key in LISTS:
        v = data.get(key, [])
        if not isinstance(v, list):
            raise LevelError(key, f"must be an array, got {_tname(v)}")
        if len(v) > MAX_ENTITIES:
            raise LevelError(key, f"{len(v)} entries, over the limit of {MAX_ENTITIES} entities")
        total += len(v)
    if total > MAX_ENTITIES:
        raise LevelError("", f"{total} entities in all, over the limit of {MAX_ENTITIES}")

    seen: dict[str, str] = {}

    def ident(value: Any, path: str) -> str:
        s = _str(value, path, ident=True)
        if s in seen:
            raise LevelError(path, f"duplicate id {s!r} (already used at {seen[s]})")
        seen[s] = path
        return s

    def coord(item: dict, p: str, axis: str) -> float:
        return _num(item[axis], f"{p}.{axis}", minimum=0, maximum=MAX_WORLD)

    def inside(path: str, x: float, y: float, r: float = 0.0, what: str = "point") -> None:
        if not (r <= x <= width - r and r <= y <= height - r):
            what = f"circle of radius {r:g}" if r else what
            raise LevelError(path, f"{what} at ({x:g}, {y:g}) lies outside the {width:g} x {height:g} world")

    def place(key: str, i: int, item: Any) -> Place:
        p = f"{key}[{i}]"
        _obj(item, p, *ENTITY_FIELDS[key], report)
        pid = ident(item["id"], f"{p}.id")
        x, y = coord(item, p, "x"), coord(item, p, "y")
        inside(p, x, y)
        if key != "chargers":
            return i, Place(pid, x, y)
        cap = rate = None
        if item.get("capacity") is not None:
            cap = _num(item["capacity"], f"{p}.capacity", minimum=1, maximum=MAX_CHARGER_SLOTS, integer=True)
        if item.get("rate") is not None:
            rate = _num(item["rate"], f"{p}.rate", minimum=0, exclusive=True, maximum=1e6)
        return i, Charger(pid, x, y, cap, rate)

    def obstacle(i: int, item: Any) -> tuple[int, Obstacle]:
        p = f"obstacles[{i}]"
        shape = item.get("shape", "circle") if isinstance(item, dict) else "circle"
        if shape != "circle":
            return i, shaped(p, item, shape)
        _obj(item, p, *ENTITY_FIELDS["obstacles"], report)
        oid = ident(item["id"], f"{p}.id")
        x, y = coord(item, p, "x"), coord(item, p, "y")
        r = _num(item["radius"], f"{p}.radius", minimum=MIN_RADIUS, maximum=MAX_WORLD)
        inside(p, x, y, what="centre")
        return i, Obstacle(oid, x, y, r)

    def shaped(p: str, item: dict, shape: Any) -> Obstacle:
        if shape not in OBSTACLE_SHAPES:
            hint = difflib.get_close_matches(str(shape), OBSTACLE_SHAPES, n=1)
            raise LevelError(f"{p}.shape", f"must be one of {', '.join(OBSTACLE_SHAPES)}; got {_clip(repr(shape), 40)}"
                             + (f" (did you mean {hint[0]!r}?)" if hint else ""))
        req = ("id", "shape", "points") + (("thickness",) if shape == "segment" else ())
        _obj(item, p, req, (), report)
        oid = ident(item["id"], f"{p}.id")
        pts = item["points"]
        least = 3 if shape == "polygon" else 2
        if not isinstance(pts, list) or len(pts) < least:
            raise LevelError(f"{p}.points", f"must be an array of at least {least} [x, y] points")
        if len(pts) > MAX_POINTS:
            raise LevelError(f"{p}.points", f"more than {MAX_POINTS} points")
        out = []
        for k, q in enumerate(pts):
            qp = f"{p}.points[{k}]"
            if not isinstance(q, list) or len(q) != 2:
                raise LevelError(qp, f"must be an [x, y] pair, got {_tname(q)}")
            x, y = _num(q[0], f"{qp}[0]", minimum=0, maximum=MAX_WORLD), _num(q[1], f"{qp}[1]", minimum=0, maximum=MAX_WORLD)
            inside(qp, x, y)
            out.append((x, y))
        for k in range(1, len(out)):
            if out[k] == out[k - 1]:
                raise LevelError(f"{p}.points[{k}]", "repeats the point before it")
        thick = 0.0
        if shape == "segment":
            thick = _num(item["thickness"], f"{p}.thickness", minimum=MIN_RADIUS, maximum=MAX_WORLD)
        else:
            from .. import shapes  # numpy geometry, only for the rarer shapes

            if out[0] == out[-1]:
                raise LevelError(f"{p}.points[{len(out) - 1}]", "repeats the first point (a polygon closes by itself)")
            if abs(shapes.polygon_area(out)) < MIN_RADIUS**2:
                raise LevelError(f"{p}.points", "the polygon has no area")
            if not shapes.is_simple(out):
                raise LevelError(f"{p}.points", "the polygon's edges cross (it must be simple)")
        xs, ys = [q[0] for q in out], [q[1] for q in out]
        cx, cy = 0.5 * (min(xs) + max(xs)), 0.5 * (min(ys) + max(ys))
        bound = max(math.hypot(x - cx, y - cy) for x, y in out) + 0.5 * thick
        return Obstacle(oid, cx, cy, bound, shape, tuple(out), thick)

    def robot(i: int, item: Any) -> tuple:
        p = f"robots[{i}]"
        _obj(item, p, *ENTITY_FIELDS["robots"], report)
        rid = ident(item["id"], f"{p}.id")
        x, y = coord(item, p, "x"), coord(item, p, "y")
        r = _num(item["radius"], f"{p}.radius", minimum=MIN_RADIUS, maximum=MAX_WORLD)
        b = _num(item["battery"], f"{p}.battery", minimum=0, exclusive=True, maximum=100)
        goal = _str(item["goal"], f"{p}.goal") if "goal" in item else None
        home = _str(item["home"], f"{p}.home") if "home" in item else None
        inside(p, x, y, r)
        extra = {}
        if item.get("battery_capacity") is not None:
            extra["battery_capacity"] = _num(item["battery_capacity"], f"{p}.battery_capacity", minimum=0,
                                             exclusive=True, maximum=1e6)
        for k in ("drain_per_unit", "drain_per_second", "drain_idle"):
            if item.get(k) is not None:
                extra[k] = _num(item[k], f"{p}.{k}", minimum=0, maximum=1e6)
        return i, rid, x, y, r, b, goal, home, extra

    # Entities in file order (obstacles, robots, homes, goals, chargers), so that a duplicate id
    # is reported at its second occurrence; robots' references are resolved after the places.
    # In collect mode an entity with a problem is left out (and keeps its list index in paths).
    obstacles = [o for o in (check(obstacle, i, item) for i, item in enumerate(data.get("obstacles", []))) if o]
    if not data["robots"]:
        report(LevelError("robots", "must list at least one robot"))
    robots_pre = [r for r in (check(robot, i, item) for i, item in enumerate(data["robots"])) if r]
    found = {}
    for key in ("homes", "goals", "chargers"):
        found[key] = [p for p in (check(place, key, i, item) for i, item in enumerate(data.get(key, []))) if p]
    homes, goals, chargers = (tuple(p for _, p in found[k]) for k in ("homes", "goals", "chargers"))
    if not data["homes"]:
        report(LevelError("homes", "must list at least one home"))
    if not data["goals"]:
        report(LevelError("goals", "must list at least one goal"))
    goal_ids = {g.id for g in goals}
    home_ids = {h.id for h in homes}
    # ids of places that are in the file but had a problem (already reported, collect mode only)
    broken = {item.get("id") for key in ("homes", "goals") for item in data[key]
              if isinstance(item, dict) and isinstance(item.get("id"), str)} - goal_ids - home_ids
    robots = []
    for i, rid, x, y, r, b, goal, home, extra in robots_pre:
        if not goals or not homes:
            continue  # already reported: no goal or no home (or none valid)
        goal = goals[0].id if goal is None else goal
        home = homes[0].id if home is None else home
        if goal not in goal_ids:
            if goal not in broken:
                report(LevelError(f"robots[{i}].goal",
                                  f"no goal has id {_clip(repr(goal), 70)}{_suggest(goal, goals)}"))
            continue
        if home not in home_ids:
            if home not in broken:
                report(LevelError(f"robots[{i}].home",
                                  f"no home has id {_clip(repr(home), 70)}{_suggest(home, homes)}"))
            continue
        robots.append((i, Robot(rid, x, y, r, b, goal, home, **extra)))

    sections = {sec: _parse_section(data, sec, report) for sec in SECTIONS}
    level = Level(name=name, width=width, height=height, obstacles=tuple(o for _, o in obstacles),
                  robots=tuple(r for _, r in robots), homes=homes, goals=goals, chargers=chargers,
                  description=description, notes=good_notes, schema=schema or "", **sections)
    if report.items:
        # Collect mode with problems: check what was built, but name entities by their place
        # in the file, not in the (shorter) built lists.
        index = {"robots": [i for i, _ in robots], "obstacles": [i for i, _ in obstacles],
                 **{k: [i for i, _ in found[k]] for k in found}}
    else:
        index = None
    if level.robots:
        _check_costs(level, report, index)
        _check_geometry(level, report, index)
    return level


def _suggest(word: str, places: Iterable[Place]) -> str:
    ids = [p.id for p in places]
    close = difflib.get_close_matches(word, ids, n=1)
    if close:
        return f" (did you mean {close[0]!r}?)"
    shown = ", ".join(repr(i) for i in ids[:5]) + (", ..." if len(ids) > 5 else "")
    return f" (known: {shown})"


def _namer(index: dict[str, list[int]] | None):
    """``name("robots", i)`` -> ``robots[k]``, k the entity's index in the file."""
    if index is None:
        return lambda kind, i: f"{kind}[{i}]"
    return lambda kind, i: f"{kind}[{index[kind][i]}]"


def _check_costs(level: Level, report: _Report = _STRICT, index: dict | None = None) -> None:
    """Combinations of in-range values that would make a run impractically slow or large.

    * Physics substeps per control step: ``pfarena.physics.safe_substeps`` needs
      ``ceil(max_step / (SUBSTEP_TRAVEL * r_min))`` of them (r_min over robots and obstacles,
      the walls' radius 1 included) so that nothing tunnels; more than MAX_SUBSTEPS is refused.
    * The stall detector keeps ``stall_window`` positions per robot.
    * With chargers, the switch threshold ``beta/alpha`` must be below 100 %: otherwise a full
      robot is still "low" and would charge on every step.
    """
    name = _namer(index)
    radii = [(r.radius, f"{name('robots', i)}.radius") for i, r in enumerate(level.robots)]
    radii += [(_thin(o), f"{name('obstacles', i)}" + (".radius" if o.shape == "circle" else ""))
              for i, o in enumerate(level.obstacles)]
    r_min, where = min(radii)
    if r_min > 1.0:
        r_min, where = 1.0, "the walls"
    need = math.ceil(level.controller.max_step / (SUBSTEP_TRAVEL * r_min) - 1e-12)
    if need > MAX_SUBSTEPS:
        report(LevelError("controller.max_step", f"{level.controller.max_step:g} with the smallest radius {r_min:g} "
                          f"({where}) needs {need} physics substeps per control step, over the limit of "
                          f"{MAX_SUBSTEPS}; lower max_step or enlarge the radius"))
    if level.chargers and level.switch_threshold >= 100.0:
        report(LevelError("field.beta", f"beta/alpha = {level.field.beta:g}/{level.field.alpha:g} = "
                          f"{level.switch_threshold:g} % is not below 100 %: a robot would be below the switch "
                          f"threshold even when full and charge forever; use beta < 100 * alpha = "
                          f"{100 * level.field.alpha:g}"))
    history = level.controller.stall_window * len(level.robots)
    if history > MAX_STALL_HISTORY:
        report(LevelError("controller.stall_window", f"{level.controller.stall_window} steps x {len(level.robots)} "
                          f"robots of position history is over the limit of {MAX_STALL_HISTORY}"))


def _thin(o: Obstacle) -> float:
    """An obstacle's half thinnest size, for the substep rule (:func:`pfarena.shapes.thin_size`)."""
    if o.shape == "circle":
        return o.radius
    from .. import shapes

    return shapes.thin_size(o)


def _clear(o: Obstacle, x: float, y: float, r: float) -> float:
    """Clearance of a disc of radius ``r`` at ``(x, y)`` from a polygon or segment obstacle."""
    from .. import shapes

    return float(shapes.clearance(o, [[x, y]], r)[0][0])


def _check_geometry(level: Level, report: _Report = _STRICT, index: dict | None = None) -> None:
    """Start-state overlaps: robot-obstacle, robot-robot, and places inside obstacles.

    Robots and places are binned in a uniform grid whose cell is the largest robot diameter; a
    robot is compared with the robots in its 3 x 3 block, an obstacle with the grid cells its
    bounding box touches (or, for an obstacle wider than the whole grid, with every robot), so a
    level is checked in O(n) unless its obstacles are huge and overlap many robots' cells.
    Touching is allowed; overlapping (distance < sum of radii) is not. Problems come in this
    order: robots in obstacles (by robot), robots overlapping robots, places in obstacles."""
    name = _namer(index)
    robots = level.robots
    rmax = max(r.radius for r in robots)
    cell = 2.0 * rmax
    rgrid: dict[tuple[int, int], list[int]] = {}
    pgrid: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for i, r in enumerate(robots):
        rgrid.setdefault((int(r.x // cell), int(r.y // cell)), []).append(i)
    kinds = ("homes", "goals", "chargers")
    for k, kind in enumerate(kinds):
        for i, p in enumerate(getattr(level, kind)):
            pgrid.setdefault((int(p.x // cell), int(p.y // cell)), []).append((k, i))
    n_points = len(robots) + sum(len(getattr(level, k)) for k in kinds)

    robot_hits: dict[int, int] = {}  # robot index -> first obstacle it overlaps
    place_hits: dict[tuple[int, int], int] = {}  # (kind, place index) -> first obstacle containing it
    for j, o in enumerate(level.obstacles):
        reach = o.radius + rmax
        x0, x1 = int((o.x - reach) // cell), int((o.x + reach) // cell)
        y0, y1 = int((o.y - reach) // cell), int((o.y + reach) // cell)
        if (x1 - x0 + 1) * (y1 - y0 + 1) <= n_points:
            cells = [(gx, gy) for gx in range(x0, x1 + 1) for gy in range(y0, y1 + 1)]
            cand_r = [i for c in cells for i in rgrid.get(c, ())]
            cand_p = [kp for c in cells for kp in pgrid.get(c, ())]
        else:
            cand_r = range(len(robots))
            cand_p = [(k, i) for k, kind in enumerate(kinds) for i in range(len(getattr(level, kind)))]
        for i in cand_r:
            r = robots[i]
            if i not in robot_hits and math.hypot(r.x - o.x, r.y - o.y) < r.radius + o.radius:
                if o.shape == "circle" or _clear(o, r.x, r.y, r.radius) < 0:
                    robot_hits[i] = j
        for kp in cand_p:
            p = getattr(level, kinds[kp[0]])[kp[1]]
            if kp not in place_hits and math.hypot(p.x - o.x, p.y - o.y) < o.radius:
                if o.shape == "circle" or _clear(o, p.x, p.y, 0.0) < 0:
                    place_hits[kp] = j
    for i in sorted(robot_hits):
        o = level.obstacles[robot_hits[i]]
        report(LevelError(name("robots", i), f"robot {robots[i].id!r} overlaps obstacle {o.id!r} "
                          f"({name('obstacles', robot_hits[i])}) at its start"))
    for i, r in enumerate(robots):
        cx, cy = int(r.x // cell), int(r.y // cell)
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for j in rgrid.get((gx, gy), ()):
                    if j < i:
                        o = robots[j]
                        if math.hypot(r.x - o.x, r.y - o.y) < r.radius + o.radius:
                            report(LevelError(name("robots", i), f"robot {r.id!r} overlaps robot {o.id!r} "
                                              f"({name('robots', j)}) at its start"))
    for k, i in sorted(place_hits):
        kind = kinds[k]
        p = getattr(level, kind)[i]
        j = place_hits[(k, i)]
        report(LevelError(name(kind, i), f"{kind[:-1]} {p.id!r} lies inside obstacle {level.obstacles[j].id!r} "
                          f"({name('obstacles', j)})"))
