"""Level format v1: frozen dataclasses, strict JSON loading, validation and dumping.

This module parses at the edge and nothing past it re-checks: every value that reaches the
simulator (and through it pymunk) has been checked here, so a bad file fails with a one-line
:class:`LevelError` whose message starts with the JSON path of the bad field::

    robots[2].radius: must be > 0, got -1

The parameter sections (``field``, ``controller``, ``battery``, ``physics``, ``run``) are
declared once in :data:`PARAMS`; the loader, :func:`params_table` (which generates
``docs/level-format.md``) and the sweep overrides all read that one table.

Only numpy-free standard library code lives here, so loading a level is cheap.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import os
from dataclasses import dataclass
from dataclasses import field as dc_field
from typing import Any, Iterable, Mapping

FORMAT = "pfarena-level"
VERSION = 1

#: Hard limits, checked before any work that grows faster than linearly.
MAX_FILE_BYTES = 16 * 1024 * 1024
MAX_ENTITIES = 20_000
MAX_NESTING = 32
MAX_WORLD = 1.0e5
MAX_STEPS = 10_000_000


class LevelError(ValueError):
    """A level is invalid. ``str(err)`` is one line that starts with the JSON path."""

    def __init__(self, path: str, message: str):
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)


# --------------------------------------------------------------------------------------------
# Parameter table
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Param:
    """One tunable quantity: section.key, type, default, allowed range and meaning."""

    section: str
    key: str
    kind: str  # "float", "int", "choice", "float|null"
    default: Any
    doc: str
    unit: str = ""
    minimum: float | None = None
    exclusive_min: bool = False
    maximum: float | None = None
    choices: tuple[str, ...] = ()
    paper: str = ""


PARAMS: tuple[Param, ...] = (
    # --- field --------------------------------------------------------------------------------
    Param("field", "obstacle_amplitude", "float", 10.0, "A: peak of each obstacle's Gaussian.", "potential",
          0.0, False, 1e6, paper="eq. 1"),
    Param("field", "obstacle_sigma", "float", 1.0, "sigma: spread of each obstacle's Gaussian, exp(-d^2/(2 sigma^2)).",
          "world units", 0.0, True, 1e4, paper="eq. 1"),
    Param("field", "alpha", "float", 0.05, "alpha: strength of the quadratic pull to the task target (goal or home).",
          "1/units^2", 0.0, True, 1e4, paper="eq. 2"),
    Param("field", "beta", "float", 2.0, "beta: charger coefficient; gamma_i = beta / B_i, switch threshold B = beta/alpha.",
          "percent/units^2", 0.0, True, 1e6, paper="eq. 3, 15-16"),
    Param("field", "well_strength", "float", 1.0, "Strength of the -1/(d^2+eps^2) well at each attractor (the paper uses 1).",
          "units^2", 0.0, False, 1e6, paper="eq. 2"),
    Param("field", "epsilon", "float", 0.5, "Softening of the -1/d^2 well: -1/(d^2 + eps^2). Keeps forces finite on the target.",
          "world units", 0.0, True, 1e3, paper="analysis 2"),
    Param("field", "robot_amplitude_factor", "float", 0.2, "Robot-robot Gaussian amplitude as a fraction of A (paper: 1/5).",
          "", 0.0, False, 1e3, paper="eq. 17"),
    Param("field", "robot_sigma_factor", "float", 0.0625, "Robot-robot Gaussian denominator as a fraction of sigma^2 (paper: 1/16).",
          "", 0.0, True, 1e3, paper="eq. 17"),
    Param("field", "cutoff_tolerance", "float", 1e-6, "Gaussians are cut off where they fall below this fraction of their peak.",
          "", 0.0, True, 0.5),
    # --- controller ---------------------------------------------------------------------------
    Param("controller", "mode", "choice", "switch", "sum: eq. 9 literally (all terms summed); switch: eqs. 15/16 (one active attractor).",
          choices=("sum", "switch"), paper="eq. 9 / 15-16"),
    Param("controller", "max_step", "float", 0.5, "Longest commanded displacement per control step (the paper's 0.5).",
          "world units", 0.0, True, 1e3, paper="sec. 2.2"),
    Param("controller", "arrival_radius", "float", 0.6, "A robot within this distance of its target has arrived.",
          "world units", 0.0, True, 1e4),
    Param("controller", "stall_window", "int", 40, "Control steps over which progress is measured to detect a stall.",
          "steps", 2, False, 100_000),
    Param("controller", "stall_distance", "float", 0.25, "A robot that moved less than this over stall_window steps is stalled.",
          "world units", 0.0, False, 1e4),
    Param("controller", "noise", "float", 0.0, "Std. dev. of Gaussian noise added to each commanded step (seeded).",
          "world units", 0.0, False, 1e3),
    # --- battery ------------------------------------------------------------------------------
    Param("battery", "drain_per_unit", "float", 0.25, "Battery used per world unit travelled.", "percent/unit",
          0.0, False, 1e6),
    Param("battery", "drain_per_second", "float", 0.02, "Battery used per simulated second, moving or not (except while charging).",
          "percent/s", 0.0, False, 1e6),
    Param("battery", "charging", "choice", "instant", "instant: back to 100 on arrival (as in the paper); rate: charge_rate per second.",
          choices=("instant", "rate")),
    Param("battery", "charge_rate", "float", 20.0, "Charging speed when charging is 'rate'.", "percent/s",
          0.0, True, 1e6),
    # --- physics ------------------------------------------------------------------------------
    Param("physics", "robot_mass", "float", 1.0, "Mass of every robot body.", "mass units", 0.0, True, 1e6),
    Param("physics", "max_force", "float", 2000.0, "Actuator limit: the largest force a robot's drive applies.",
          "mass*units/s^2", 0.0, True, 1e9),
    Param("physics", "elasticity", "float", 0.0, "Restitution of every contact (0: no bounce).", "", 0.0, False, 1.0),
    Param("physics", "friction", "float", 0.0, "Coulomb friction of every contact.", "", 0.0, False, 10.0),
    Param("physics", "substeps", "int", 0, "Physics substeps per control step; 0 picks the smallest safe count (no tunnelling).",
          "", 0, False, 10_000),
    Param("physics", "solver_iterations", "int", 10, "pymunk solver iterations per substep (pinned for determinism).",
          "", 1, False, 1000),
    # --- run ----------------------------------------------------------------------------------
    Param("run", "dt", "float", 0.1, "Simulated seconds per control step.", "s", 0.0, True, 1e3),
    Param("run", "steps", "int", 3000, "Control steps in a default run.", "steps", 1, False, MAX_STEPS),
    Param("run", "seed", "int", 0, "Seed of the run's one random generator (used by controller.noise).", "", 0, False, 2**63 - 1),
    Param("run", "frame_every", "int", 10, "Default --every for `pfarena play`: one frame per this many steps.", "steps",
          1, False, MAX_STEPS),
)

SECTIONS = ("field", "controller", "battery", "physics", "run")
PARAM_INDEX: dict[str, Param] = {f"{p.section}.{p.key}": p for p in PARAMS}


def _section_class(name: str, section: str):
    params = [p for p in PARAMS if p.section == section]
    ann = {p.key: {"float": float, "int": int, "choice": str}[p.kind] for p in params}
    ns = {"__annotations__": ann, "__doc__": f"The level's ``{section}`` section (see docs/level-format.md)."}
    for p in params:
        ns[p.key] = p.default
    return dataclass(frozen=True)(type(name, (), ns))


FieldParams = _section_class("FieldParams", "field")
ControllerParams = _section_class("ControllerParams", "controller")
BatteryParams = _section_class("BatteryParams", "battery")
PhysicsParams = _section_class("PhysicsParams", "physics")
RunParams = _section_class("RunParams", "run")
_SECTION_CLASSES = {
    "field": FieldParams,
    "controller": ControllerParams,
    "battery": BatteryParams,
    "physics": PhysicsParams,
    "run": RunParams,
}


# --------------------------------------------------------------------------------------------
# Entities
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Place:
    """A home, goal or charger: a point in world units."""

    id: str
    x: float
    y: float


@dataclass(frozen=True)
class Obstacle:
    """A static circle; centre and radius in world units."""

    id: str
    x: float
    y: float
    radius: float


@dataclass(frozen=True)
class Robot:
    """A robot's start state. ``goal``/``home`` are ids (resolved, never None after loading)."""

    id: str
    x: float
    y: float
    radius: float
    battery: float
    goal: str
    home: str


@dataclass(frozen=True)
class Level:
    """A validated level. Build it with :func:`load_level` or :func:`parse_level`."""

    name: str
    width: float
    height: float
    obstacles: tuple[Obstacle, ...]
    robots: tuple[Robot, ...]
    homes: tuple[Place, ...]
    goals: tuple[Place, ...]
    chargers: tuple[Place, ...]
    field: Any = dc_field(default_factory=FieldParams)
    controller: Any = dc_field(default_factory=ControllerParams)
    battery: Any = dc_field(default_factory=BatteryParams)
    physics: Any = dc_field(default_factory=PhysicsParams)
    run: Any = dc_field(default_factory=RunParams)
    description: str = ""
    notes: Mapping[str, str] = dc_field(default_factory=dict)

    @property
    def switch_threshold(self) -> float:
        """B = beta/alpha: below this battery (percent) the charger is the global minimum (eq. 16)."""
        return self.field.beta / self.field.alpha

    def to_dict(self) -> dict:
        """The level as a JSON-ready dict in format v1 (round-trips through :func:`parse_level`)."""
        out: dict[str, Any] = {"format": FORMAT, "version": VERSION, "name": self.name}
        if self.description:
            out["description"] = self.description
        out["world"] = {"width": self.width, "height": self.height}
        out["obstacles"] = [dataclasses.asdict(o) for o in self.obstacles]
        out["robots"] = [dataclasses.asdict(r) for r in self.robots]
        for kind in ("homes", "goals", "chargers"):
            out[kind] = [dataclasses.asdict(p) for p in getattr(self, kind)]
        for sec in SECTIONS:
            out[sec] = dataclasses.asdict(getattr(self, sec))
        if self.notes:
            out["notes"] = dict(self.notes)
        return out

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Level":
        """A new level with ``{"field.beta": 3.0, ...}`` applied and everything re-validated."""
        return parse_level(apply_overrides(self.to_dict(), overrides))


# --------------------------------------------------------------------------------------------
# JSON reading
# --------------------------------------------------------------------------------------------


def _reject_constant(name: str):
    raise LevelError("", f"invalid number literal {name} (NaN and Infinity are not allowed)")


def _parse_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise LevelError("", f"number literal {text} overflows a 64-bit float")
    return value


def _pairs_hook(pairs: list[tuple[str, Any]]) -> dict:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise LevelError("", f"duplicate key {k!r} in one object")
        out[k] = v
    return out


def _depth(obj: Any, limit: int) -> int:
    """Nesting depth of a parsed JSON value, iteratively (no recursion)."""
    stack = [(obj, 1)]
    worst = 0
    while stack:
        o, d = stack.pop()
        worst = max(worst, d)
        if d > limit:
            return d
        if isinstance(o, dict):
            stack.extend((v, d + 1) for v in o.values())
        elif isinstance(o, list):
            stack.extend((v, d + 1) for v in o)
    return worst


def parse_json_text(text: str | bytes) -> Any:
    """Strict JSON: no NaN/Infinity/overflow, no duplicate keys, bounded nesting; LevelError otherwise."""
    if isinstance(text, bytes):
        if len(text) > MAX_FILE_BYTES:
            raise LevelError("", f"file is {len(text)} bytes, over the {MAX_FILE_BYTES}-byte limit")
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as e:
            raise LevelError("", f"not UTF-8: invalid byte at offset {e.start}") from None
    if len(text) > MAX_FILE_BYTES:
        raise LevelError("", f"file is over the {MAX_FILE_BYTES}-byte limit")
    # Bound nesting before json recurses into it (a deep file would raise RecursionError).
    depth = 0
    in_str = esc = False
    for ch in text if text.count("[") + text.count("{") > MAX_NESTING else ():
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            if depth > MAX_NESTING:
                raise LevelError("", f"nesting deeper than {MAX_NESTING} levels")
        elif ch in "]}":
            depth -= 1
    try:
        return json.loads(text, parse_constant=_reject_constant, parse_float=_parse_float,
                          object_pairs_hook=_pairs_hook)
    except json.JSONDecodeError as e:
        raise LevelError("", f"malformed JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise LevelError("", f"nesting deeper than {MAX_NESTING} levels") from None


def load_level(path: str | os.PathLike) -> Level:
    """Read and validate a level file. Raises LevelError (message: ``FILE: PATH: problem``-free,
    just ``PATH: problem``) or OSError for unreadable files."""
    size = os.path.getsize(path)
    if size > MAX_FILE_BYTES:
        raise LevelError("", f"file is {size} bytes, over the {MAX_FILE_BYTES}-byte limit")
    with open(path, "rb") as fh:
        data = parse_json_text(fh.read())
    return parse_level(data)


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


def _unknown(path: str, key: str, allowed: Iterable[str]) -> LevelError:
    close = difflib.get_close_matches(key, list(allowed), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    where = f"{path}.{key}" if path else key
    return LevelError(where, f"unknown key{hint}")


def _obj(value: Any, path: str, required: Iterable[str], optional: Iterable[str] = ()) -> dict:
    if not isinstance(value, dict):
        raise LevelError(path or "(top level)", f"must be an object, got {_tname(value)}")
    required = list(required)
    allowed = set(required) | set(optional)
    for k in value:
        if k not in allowed:
            raise _unknown(path, k, allowed)
    for k in required:
        if k not in value:
            raise LevelError(f"{path}.{k}" if path else k, "missing required field")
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
    if integer and not (isinstance(value, int) or float(value).is_integer()):
        raise LevelError(path, f"must be a whole number, got {value!r}")
    if not math.isfinite(float(value)):
        raise LevelError(path, f"must be finite, got {value!r}")
    if minimum is not None:
        if exclusive and not value > minimum:
            raise LevelError(path, f"must be > {minimum:g}, got {value!r}")
        if not exclusive and not value >= minimum:
            raise LevelError(path, f"must be >= {minimum:g}, got {value!r}")
    if maximum is not None and value > maximum:
        raise LevelError(path, f"must be <= {maximum:g}, got {value!r}")
    return int(value) if integer else float(value)


def _str(value: Any, path: str, *, ident: bool = False) -> str:
    if not isinstance(value, str):
        raise LevelError(path, f"must be a string, got {_tname(value)}")
    if ident:
        if not value or len(value) > 64:
            raise LevelError(path, f"must be 1 to 64 characters, got {len(value)}")
        if any(c.isspace() or not c.isprintable() for c in value):
            raise LevelError(path, f"must not contain spaces or control characters, got {value!r}")
    elif len(value) > 4096:
        raise LevelError(path, "must be at most 4096 characters")
    return value


def _parse_section(data: dict, section: str):
    raw = data.get(section, {})
    params = {p.key: p for p in PARAMS if p.section == section}
    _obj(raw, section, (), params)
    values = {}
    for key, p in params.items():
        if key not in raw:
            continue
        path = f"{section}.{key}"
        v = raw[key]
        if p.kind == "choice":
            v = _str(v, path)
            if v not in p.choices:
                close = difflib.get_close_matches(v, p.choices, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise LevelError(path, f"must be one of {', '.join(p.choices)}; got {v!r}{hint}")
        else:
            v = _num(v, path, minimum=p.minimum, exclusive=p.exclusive_min, maximum=p.maximum,
                     integer=p.kind == "int")
        values[key] = v
    return _SECTION_CLASSES[section](**values)


def parse_level(data: Any) -> Level:
    """Validate a parsed JSON value and build a :class:`Level` (raises LevelError)."""
    if isinstance(data, (str, bytes)):
        data = parse_json_text(data)
    if _depth(data, MAX_NESTING) > MAX_NESTING:
        raise LevelError("", f"nesting deeper than {MAX_NESTING} levels")
    lists = ("obstacles", "robots", "homes", "goals", "chargers")
    _obj(data, "", ("format", "version", "world", "robots", "homes", "goals"),
         ("name", "description", "obstacles", "chargers", "notes", *SECTIONS))
    if data["format"] != FORMAT:
        raise LevelError("format", f"must be {FORMAT!r}, got {data['format']!r}")
    version = data["version"]
    if isinstance(version, bool) or version != VERSION:
        raise LevelError("version", f"unsupported version {version!r}; this pfarena reads version {VERSION}")
    name = _str(data.get("name", "untitled"), "name")
    description = _str(data.get("description", ""), "description")
    notes = data.get("notes", {})
    if not isinstance(notes, dict):
        raise LevelError("notes", f"must be an object of strings, got {_tname(notes)}")
    for k, v in notes.items():
        _str(v, f"notes.{k}")

    world = _obj(data["world"], "world", ("width", "height"))
    width = _num(world["width"], "world.width", minimum=0, exclusive=True, maximum=MAX_WORLD)
    height = _num(world["height"], "world.height", minimum=0, exclusive=True, maximum=MAX_WORLD)

    total = 0
    for key in lists:
        v = data.get(key, [])
        if not isinstance(v, list):
            raise LevelError(key, f"must be an array, got {_tname(v)}")
        total += len(v)
    if total > MAX_ENTITIES:
        raise LevelError("", f"{total} entities, over the limit of {MAX_ENTITIES}")

    seen: dict[str, str] = {}

    def ident(value: Any, path: str) -> str:
        s = _str(value, path, ident=True)
        if s in seen:
            raise LevelError(path, f"duplicate id {s!r} (already used at {seen[s]})")
        seen[s] = path
        return s

    def inside(path: str, x: float, y: float, r: float = 0.0) -> None:
        if not (r <= x <= width - r and r <= y <= height - r):
            what = "circle" if r else "point"
            raise LevelError(path, f"{what} at ({x:g}, {y:g}) lies outside the {width:g} x {height:g} world")

    def places(key: str) -> tuple[Place, ...]:
        out = []
        for i, item in enumerate(data.get(key, [])):
            p = f"{key}[{i}]"
            _obj(item, p, ("id", "x", "y"))
            pid = ident(item["id"], f"{p}.id")
            x = _num(item["x"], f"{p}.x")
            y = _num(item["y"], f"{p}.y")
            inside(p, x, y)
            out.append(Place(pid, x, y))
        return tuple(out)

    obstacles = []
    for i, item in enumerate(data.get("obstacles", [])):
        p = f"obstacles[{i}]"
        _obj(item, p, ("id", "x", "y", "radius"))
        oid = ident(item["id"], f"{p}.id")
        r = _num(item["radius"], f"{p}.radius", minimum=0, exclusive=True, maximum=MAX_WORLD)
        x, y = _num(item["x"], f"{p}.x"), _num(item["y"], f"{p}.y")
        inside(p, x, y)
        obstacles.append(Obstacle(oid, x, y, r))
    homes, goals, chargers = places("homes"), places("goals"), places("chargers")
    if not homes:
        raise LevelError("homes", "must list at least one home")
    if not goals:
        raise LevelError("goals", "must list at least one goal")

    robots_raw = data["robots"]
    if not robots_raw:
        raise LevelError("robots", "must list at least one robot")
    goal_ids = {g.id for g in goals}
    home_ids = {h.id for h in homes}
    robots = []
    for i, item in enumerate(robots_raw):
        p = f"robots[{i}]"
        _obj(item, p, ("id", "x", "y", "radius", "battery"), ("goal", "home"))
        rid = ident(item["id"], f"{p}.id")
        r = _num(item["radius"], f"{p}.radius", minimum=0, exclusive=True, maximum=MAX_WORLD)
        x, y = _num(item["x"], f"{p}.x"), _num(item["y"], f"{p}.y")
        b = _num(item["battery"], f"{p}.battery", minimum=0, exclusive=True, maximum=100)
        goal = _str(item.get("goal", goals[0].id), f"{p}.goal")
        home = _str(item.get("home", homes[0].id), f"{p}.home")
        if goal not in goal_ids:
            raise LevelError(f"{p}.goal", f"no goal has id {goal!r}")
        if home not in home_ids:
            raise LevelError(f"{p}.home", f"no home has id {home!r}")
        inside(p, x, y, r)
        robots.append(Robot(rid, x, y, r, b, goal, home))

    sections = {sec: _parse_section(data, sec) for sec in SECTIONS}
    level = Level(name=name, width=width, height=height, obstacles=tuple(obstacles), robots=tuple(robots),
                  homes=homes, goals=goals, chargers=chargers, description=description, notes=dict(notes),
                  **sections)
    _check_geometry(level)
    return level


def _check_geometry(level: Level) -> None:
    """Overlaps: robots vs obstacles and robots, places vs obstacles. Uses a uniform grid so that
    a large level is checked in O(n), not O(n^2)."""
    circles: list[tuple[str, str, float, float, float]] = []  # (path, id, x, y, r)
    for i, o in enumerate(level.obstacles):
        circles.append((f"obstacles[{i}]", o.id, o.x, o.y, o.radius))
    n_obs = len(circles)
    for i, r in enumerate(level.robots):
        circles.append((f"robots[{i}]", r.id, r.x, r.y, r.radius))
    rmax = max((c[4] for c in circles), default=1.0)
    cell = max(2 * rmax, 1e-9)
    grid: dict[tuple[int, int], list[int]] = {}
    for k, (_, _, x, y, _) in enumerate(circles):
        grid.setdefault((int(x // cell), int(y // cell)), []).append(k)
    for k in range(n_obs, len(circles)):
        path, rid, x, y, r = circles[k]
        cx, cy = int(x // cell), int(y // cell)
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for j in grid.get((gx, gy), ()):
                    if j == k or (j >= n_obs and j > k):
                        continue
                    _, oid, ox, oy, orad = circles[j]
                    if math.hypot(x - ox, y - oy) < r + orad:
                        what = "obstacle" if j < n_obs else "robot"
                        raise LevelError(path, f"robot {rid!r} overlaps {what} {oid!r} at its start")
    for kind in ("homes", "goals", "chargers"):
        for i, p in enumerate(getattr(level, kind)):
            cx, cy = int(p.x // cell), int(p.y // cell)
            for gx in (cx - 1, cx, cx + 1):
                for gy in (cy - 1, cy, cy + 1):
                    for j in grid.get((gx, gy), ()):
                        if j >= n_obs:
                            continue
                        _, oid, ox, oy, orad = circles[j]
                        if math.hypot(p.x - ox, p.y - oy) < orad:
                            raise LevelError(f"{kind}[{i}]", f"{kind[:-1]} {p.id!r} lies inside obstacle {oid!r}")


# --------------------------------------------------------------------------------------------
# Overrides, dumping, docs
# --------------------------------------------------------------------------------------------


def apply_overrides(data: dict, overrides: Mapping[str, Any]) -> dict:
    """Return a copy of a level dict with ``section.key`` values replaced (unknown keys: LevelError)."""
    out = json.loads(json.dumps(data))
    for dotted, value in overrides.items():
        if dotted not in PARAM_INDEX:
            close = difflib.get_close_matches(dotted, list(PARAM_INDEX), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise LevelError(dotted, f"unknown parameter{hint}")
        sec, key = dotted.split(".", 1)
        out.setdefault(sec, {})[key] = value
    return out


def dumps_level(level: Level) -> str:
    """Level as pretty JSON text (ends with a newline)."""
    return json.dumps(level.to_dict(), indent=2, allow_nan=False) + "\n"


def save_level(level: Level, path: str | os.PathLike) -> None:
    """Atomically write a level: a temporary sibling file, fsync, then os.replace."""
    text = dumps_level(level)
    parse_level(json.loads(text))  # never write what would not load back
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def params_table() -> str:
    """Markdown table of every parameter (used to generate docs/level-format.md)."""
    rows = ["| key | default | unit | allowed | paper | meaning |", "|---|---|---|---|---|---|"]
    for p in PARAMS:
        if p.kind == "choice":
            allowed = " / ".join(f"`{c}`" for c in p.choices)
        else:
            lo = "" if p.minimum is None else (f"> {p.minimum:g}" if p.exclusive_min else f">= {p.minimum:g}")
            hi = "" if p.maximum is None else f"<= {p.maximum:g}"
            allowed = ", ".join(x for x in (lo, hi) if x) + (" (integer)" if p.kind == "int" else "")
        default = f"`{p.default!r}`" if p.kind == "choice" else f"`{p.default:g}`"
        rows.append(f"| `{p.section}.{p.key}` | {default} | {p.unit} | {allowed} | {p.paper} | {p.doc} |")
    return "\n".join(rows)
