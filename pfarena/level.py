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
import re
import stat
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
          "world units", 1e-3, False, 1e4, paper="eq. 1"),
    Param("field", "alpha", "float", 0.05, "alpha: strength of the quadratic pull to the task target (goal or home).",
          "1/units^2", 1e-9, False, 1e4, paper="eq. 2"),
    Param("field", "beta", "float", 2.0, "beta: charger coefficient; gamma_i = beta / B_i, switch threshold B = beta/alpha.",
          "percent/units^2", 1e-9, False, 1e6, paper="eq. 3, 15-16"),
    Param("field", "well_strength", "float", 1.0, "Strength of the -1/(d^2+eps^2) well at each attractor (the paper uses 1).",
          "units^2", 0.0, False, 1e6, paper="eq. 2"),
    Param("field", "epsilon", "float", 0.5, "Softening of the -1/d^2 well: -1/(d^2 + eps^2). Keeps forces finite on the target.",
          "world units", 1e-6, False, 1e3, paper="paper-notes 2"),
    Param("field", "robot_amplitude_factor", "float", 0.2, "Robot-robot Gaussian amplitude as a fraction of A (paper: 1/5).",
          "", 0.0, False, 1e3, paper="eq. 17"),
    Param("field", "robot_sigma_factor", "float", 1.0, "Robot-robot Gaussian denominator as a fraction of sigma^2 (paper: 1/16, which lets crowds collide).",
          "", 1e-3, False, 1e3, paper="eq. 17"),
    Param("field", "obstacle_form", "choice", "clearance", "clearance: each obstacle repels as a function of the distance to its surface, A exp(-(c+sigma)^2/(2 sigma^2)), the same at every size; centre: eq. 1, A exp(-d^2/(2 sigma^2)) of the centre distance.",
          choices=("clearance", "centre"), paper="eq. 1 (centre)"),
    Param("field", "target_zone", "float", 2.0, "Within this distance of its active target a robot's obstacle and wall repulsion fades as (d/zone)^2, so targets next to obstacles or walls stay reachable (0: off, as in the paper).",
          "world units", 0.0, False, 1e4),
    Param("field", "wall_factor", "float", 1.0, "The world's walls repel with the clearance form at amplitude wall_factor * A (0: walls have no field, as in the paper).",
          "", 0.0, False, 1e3),
    Param("field", "cutoff_tolerance", "float", 1e-6, "Gaussians are cut off where they fall below this fraction of their peak.",
          "", 1e-12, False, 0.5),
    # --- controller ---------------------------------------------------------------------------
    Param("controller", "mode", "choice", "switch", "sum: eq. 9 literally (all terms summed); switch: eqs. 15/16 (one active attractor).",
          choices=("sum", "switch"), paper="eq. 9 / 15-16"),
    Param("controller", "max_step", "float", 0.5, "Longest commanded displacement per control step (the paper's 0.5).",
          "world units", 1e-6, False, 1e3, paper="sec. 2.2"),
    Param("controller", "arrival_radius", "float", 0.6, "A robot within this distance of its target has arrived.",
          "world units", 1e-6, False, 1e4),
    Param("controller", "stall_window", "int", 40, "Control steps over which progress is measured to detect a stall.",
          "steps", 2, False, 100_000),
    Param("controller", "stall_distance", "float", 0.25, "A robot that moved less than this over stall_window steps is stalled.",
          "world units", 0.0, False, 1e4),
    Param("controller", "noise", "float", 0.0, "Std. dev. of Gaussian noise added to each commanded step (seeded).",
          "world units", 0.0, False, 1e3),
    Param("controller", "arrival_gain", "float", 0.5, "Near its target a robot's step is at most arrival_gain * (distance to the target), so it settles instead of hopping (1: only never past it).",
          "", 0.01, False, 1.0),
    Param("controller", "safety", "choice", "brake", "brake: a robot never approaches an obstacle, wall or robot faster than it can stop, sqrt(2 a c), nor closes more than half the clearance c in a step; none: the field's step as it is (the paper).",
          choices=("brake", "none")),
    Param("controller", "keep_right", "float", 30.0, "The robot-robot repulsion is turned this far counter-clockwise, so two robots meeting head-on both pass on the right (0: straight repulsion, the paper).",
          "degrees", 0.0, False, 90.0),
    Param("controller", "escape", "choice", "path", "What a stalled robot does: path (follow the shortest path on the free-space grid toward its target; before any stall, a robot whose straight line to its target crosses an obstacle is pulled along that path), vortex (circle the strongest repulsor, alternating sides), random (a seeded random heading), virtual (a repulsor left at the trap), none (nothing, the paper).",
          choices=("path", "vortex", "random", "virtual", "none")),
    Param("controller", "escape_steps", "int", 20, "Control steps an escape lasts once the stall detector fires (virtual repulsors last 10x as long).",
          "steps", 1, False, 100_000),
    Param("controller", "divert", "choice", "energy", "When a robot leaves its task for a charger (switch mode): threshold (the paper: battery below beta/alpha); energy (when the energy to reach a charger from the end of the current trip leg, plus the expected wait there and divert_reserve, would exceed what the battery will then hold; path lengths on the free-space grid).",
          choices=("energy", "threshold"), paper="eq. 15-16 (threshold)"),
    Param("controller", "charger_choice", "choice", "least_time", "Which charger a diverting robot heads for: nearest (shortest path on the free-space grid) or least_time (travel plus the expected queue, among the chargers its battery can reach).",
          choices=("least_time", "nearest")),
    Param("controller", "divert_reserve", "float", 5.0, "energy rule: battery kept in hand on arrival at the charger, on top of the predicted cost.",
          "percent", 0.0, False, 100.0),
    Param("controller", "path_factor", "float", 1.3, "energy rule: predicted travel = path_factor x the free-space grid's shortest path (crowds, the field's curves and the brake make real paths longer).",
          "", 1.0, False, 100.0),
    # --- battery ------------------------------------------------------------------------------
    Param("battery", "drain_per_unit", "float", 0.25, "Battery used per world unit travelled.", "percent/unit",
          0.0, False, 1e6),
    Param("battery", "drain_per_second", "float", 0.02, "Battery used per simulated second, moving or not (except while charging, queued or flat).",
          "percent/s", 0.0, False, 1e6),
    Param("battery", "drain_idle", "float", 0.02, "Battery used per simulated second while waiting in a charger's queue (instead of drain_per_second).",
          "percent/s", 0.0, False, 1e6),
    Param("battery", "charging", "choice", "instant", "instant: back to 100 on arrival (as in the paper); rate: charge_rate per second. A charger with its own rate always charges at that rate.",
          choices=("instant", "rate")),
    Param("battery", "charge_rate", "float", 20.0, "Charging speed when charging is 'rate' (for chargers without their own rate).", "percent/s",
          1e-9, False, 1e6),
    # --- physics ------------------------------------------------------------------------------
    Param("physics", "robot_mass", "float", 1.0, "Mass of every robot body.", "mass units", 1e-6, False, 1e6),
    Param("physics", "max_force", "float", 2000.0, "Actuator limit: the largest force a robot's drive applies.",
          "mass*units/s^2", 1e-6, False, 1e9),
    Param("physics", "elasticity", "float", 0.0, "Restitution of every contact (0: no bounce).", "", 0.0, False, 1.0),
    Param("physics", "friction", "float", 0.0, "Coulomb friction of every contact.", "", 0.0, False, 10.0),
    Param("physics", "substeps", "int", 0, "Physics substeps per control step; 0 picks the smallest safe count (no tunnelling).",
          "", 0, False, MAX_SUBSTEPS),
    Param("physics", "solver_iterations", "int", 10, "pymunk solver iterations per substep (pinned for determinism).",
          "", 1, False, 1000),
    # --- run ----------------------------------------------------------------------------------
    Param("run", "dt", "float", 0.1, "Simulated seconds per control step.", "s", 1e-6, False, 1e3),
    Param("run", "steps", "int", 3000, "Control steps in a default run.", "steps", 1, False, MAX_STEPS),
    Param("run", "seed", "int", 0, "Seed of the run's one random generator (used by controller.noise).", "", 0, False, 2**63 - 1),
    Param("run", "frame_every", "int", 10, "Default --every for `pfarena play`: one frame per this many steps.", "steps",
          1, False, MAX_STEPS),
)

SECTIONS = ("field", "controller", "battery", "physics", "run")

#: The paper's controller as printed, without what pfarena adds (no wall field, centre-distance
#: obstacles, no fade near the target, no arrival settling, no brake, no head-on rule, no escape,
#: diversion at the beta/alpha threshold to the nearest charger).
#: ``levels/paper-sum.json`` uses it to show eq. 9's stall; ``Level.with_overrides(PAPER_LITERAL)``
#: gives any level the literal controller.
PAPER_LITERAL: dict[str, Any] = {
    "field.obstacle_form": "centre", "field.wall_factor": 0.0, "field.target_zone": 0.0,
    "controller.arrival_gain": 1.0, "controller.safety": "none", "controller.keep_right": 0.0,
    "controller.escape": "none", "controller.divert": "threshold", "controller.charger_choice": "nearest",
}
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
class Charger(Place):
    """A charger: a point, its slots and its charging speed.

    ``capacity``: robots that can charge at once (``None``: any number, as in the paper);
    ``rate``: percent per second (``None``: the level's ``battery.charging`` rule)."""

    capacity: int | None = None
    rate: float | None = None


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle, world units. ``shape`` is ``circle`` (centre ``x, y`` and ``radius``),
    ``polygon`` (a simple polygon through ``points``) or ``segment`` (a polyline wall through
    ``points``, ``thickness`` wide). For the last two, ``x, y`` and ``radius`` are the centre and
    radius of a circle that encloses the shape (computed by the loader), so code that only needs a
    bound can treat every obstacle as a circle."""

    id: str
    x: float
    y: float
    radius: float
    shape: str = "circle"
    points: tuple[tuple[float, float], ...] = ()
    thickness: float = 0.0

    def to_json(self) -> dict:
        """The obstacle as its level-file object."""
        if self.shape == "circle":
            return {"id": self.id, "x": self.x, "y": self.y, "radius": self.radius}
        out: dict[str, Any] = {"id": self.id, "shape": self.shape, "points": [list(q) for q in self.points]}
        if self.shape == "segment":
            out["thickness"] = self.thickness
        return out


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
    #: The battery's size relative to the level's standard battery: drains and charging rates in
    #: percent are divided by it (2: twice the energy, half the percent per unit and per second).
    battery_capacity: float = 1.0
    #: Per-robot drains in percent (of a standard battery; ``None``: the level's ``battery`` section).
    drain_per_unit: float | None = None
    drain_per_second: float | None = None
    drain_idle: float | None = None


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
    #: The level's ``"$schema"`` value (for editors), kept so that saving does not drop it.
    schema: str = ""

    @property
    def switch_threshold(self) -> float:
        """B = beta/alpha: below this battery (percent) the charger is the global minimum (eq. 16)."""
        return self.field.beta / self.field.alpha

    def to_dict(self) -> dict:
        """The level as a JSON-ready dict in format v1 (round-trips through :func:`parse_level`)."""
        out: dict[str, Any] = {"$schema": self.schema} if self.schema else {}
        out.update({"format": FORMAT, "version": VERSION, "name": self.name})
        if self.description:
            out["description"] = self.description
        out["world"] = {"width": self.width, "height": self.height}
        out["obstacles"] = [o.to_json() for o in self.obstacles]
        out["robots"] = [_entity_dict(r) for r in self.robots]
        for kind in ("homes", "goals", "chargers"):
            out[kind] = [_entity_dict(p) for p in getattr(self, kind)]
        for sec in SECTIONS:
            out[sec] = dataclasses.asdict(getattr(self, sec))
        if self.notes:
            out["notes"] = dict(self.notes)
        return out

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Level":
        """A new level with ``{"field.beta": 3.0, ...}`` applied and everything re-validated."""
        return parse_level(apply_overrides(self.to_dict(), overrides))


def _entity_dict(item) -> dict:
    """An entity as JSON: optional fields left at their default are not written (a v1 file
    that did not have them round-trips unchanged)."""
    out = {}
    for f in dataclasses.fields(item):
        v = getattr(item, f.name)
        if f.default is not dataclasses.MISSING and v == f.default:
            continue
        out[f.name] = v
    return out


# --------------------------------------------------------------------------------------------
# JSON reading
# --------------------------------------------------------------------------------------------

_IDENT_KEY = re.compile(r"[A-Za-z_$][A-Za-z0-9_$]*\Z")
#: One JSON token (after optional whitespace): a string, punctuation, a number or a bare word.
_TOKEN = re.compile(r'[ \t\n\r]*(?:("[^"\\]*(?:\\.[^"\\]*)*")|([{}\[\],:])'
                    r'|(-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?)|(-?[A-Za-z]+))', re.S)
_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.S)
_SURROGATE = re.compile("[\ud800-\udfff]")
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f]")
_CONTROL_TEXT = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")  # as _CONTROL, but tab, CR, LF are fine
#: Longest integer literal read (more digits than any finite 64-bit float has).
MAX_INT_DIGITS = 309


def join_path(parent: str, key: str | int) -> str:
    """``join_path("robots", 2)`` -> ``robots[2]``; ``join_path("robots[2]", "x")`` -> ``robots[2].x``.

    Keys that are not identifiers are quoted: ``notes["my key"]``. The root is ``""`` (shown as ``$``)."""
    if isinstance(key, int):
        return f"{parent}[{key}]"
    if _IDENT_KEY.match(key):
        return f"{parent}.{key}" if parent else key
    return f"{parent}[{json.dumps(key)}]"


def _line_col(text: str, pos: int) -> tuple[int, int]:
    line = text.count("\n", 0, pos) + 1
    return line, pos - (text.rfind("\n", 0, pos) + 1) + 1


class _Literal(Exception):
    """Raised from inside json.loads by the strict hooks; located afterwards by _scan."""


def _scan(text: str, stop: int | None = None) -> tuple[str, int, str] | None:
    """Walk the JSON tokens of ``text`` in order, tracking the JSON path, without recursion.

    The reference implementation, one Python step per token (tens of seconds on a 16 MiB file):
    the loader uses :mod:`pfarena.jsonlocate` instead, and the tests check both agree.

    Returns ``(path, offset, problem)`` for the first duplicate key or non-finite, overflowing or
    over-long number literal; with ``stop``, ``(path, offset, "")`` for the value being read at
    character offset ``stop`` (used to name the path of a syntax error). None if nothing is found.
    """
    stack: list[list] = []  # per open container: [is_object, key or index, seen keys]

    def path() -> str:
        out = ""
        for is_obj, k, _ in stack:
            if k is None:
                break
            out = join_path(out, k)
        return out

    last = len(text) + 1 if stop is None else stop
    for m in _TOKEN.finditer(text):
        kind = m.lastindex  # 1 string, 2 punctuation, 3 number, 4 bare word
        start = m.start(kind)
        if start >= last:
            return path(), start, ""
        tok = m.group(kind)
        if kind == 2:
            if tok == ",":
                if stack:
                    top = stack[-1]
                    if top[0]:
                        top[1] = None
                    else:
                        top[1] += 1
            elif tok == "{":
                stack.append([True, None, set()])
            elif tok == "[":
                stack.append([False, 0, None])
            elif tok != ":" and stack:
                stack.pop()
        elif kind == 1:
            top = stack[-1] if stack else None
            if top is not None and top[0] and top[1] is None:
                if "\\" in tok:
                    try:
                        key = json.loads(tok)
                    except ValueError:
                        key = tok[1:-1]
                else:
                    key = tok[1:-1]
                top[1] = key
                if key in top[2]:
                    return path(), start, f"duplicate key {key!r} (JSON keeps only the last one)"
                top[2].add(key)
        elif kind == 3:
            if len(tok) > 15 or "e" in tok or "E" in tok:
                problem = _number_problem(tok)
                if problem:
                    return path(), start, problem
        elif tok not in ("true", "false", "null"):
            return path(), start, f"invalid number literal {tok} (NaN and Infinity are not allowed)"
    return (path(), len(text), "") if stop is not None else None


def _number_problem(literal: str) -> str:
    if "." in literal or "e" in literal or "E" in literal:
        if not math.isfinite(float(literal)):
            return f"number literal {_clip(literal)} overflows a 64-bit float"
        return ""
    digits = len(literal.lstrip("-"))
    if digits > MAX_INT_DIGITS or not math.isfinite(float(int(literal))):
        return f"integer literal {_clip(literal)} overflows a 64-bit float"
    return ""


def _clip(text: str, n: int = 24) -> str:
    return text if len(text) <= n else f"{text[:n]}... ({len(text)} characters)"


#: Where a number literal could overflow a float: a run of 290+ digits, or a positive exponent of
#: two or more significant digits. Every number is parsed by json's own C code; only the literals
#: at these places (none in most files) are then checked one by one (:func:`_overflowing`).
_RISKY = (re.compile(r"[0-9]{290}"), re.compile(r"[eE]\+?0*[1-9][0-9]"))
_NUMBER = re.compile(r"-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?")


def _risky_at(text: str) -> list[int]:
    """For each of the _RISKY patterns, the offset of its first match (len(text) for none)."""
    out = []
    for rx in _RISKY:
        m = rx.search(text)
        out.append(m.start() if m else len(text))
    return out


def _overflowing(doc, first: list[int], before: int | None = None) -> tuple[int, str, str] | None:
    """``(offset, literal, problem)`` of the first number literal outside strings that overflows a
    float (or has more than MAX_INT_DIGITS digits), before offset ``before`` if given; ``first``
    is what :func:`_risky_at` found (the scan starts there)."""
    import heapq

    import numpy as np

    text, q = doc.text, doc.q
    end = len(text) if before is None else before
    covered = -1
    for at in heapq.merge(*(((m.start() for m in rx.finditer(text, f, end))) for rx, f in zip(_RISKY, first))):
        if at < covered:
            continue  # inside a literal already judged
        start = at
        while start > 0 and text[start - 1] in "0123456789-+.eE":
            start -= 1
            if start < covered:
                break
        tok = _NUMBER.match(text, start)
        if tok is None or int(np.searchsorted(q, start)) % 2:  # not a number, or inside a string
            covered = at + 1
            continue
        covered = tok.end()
        problem = _number_problem(tok.group())
        if problem:
            return start, tok.group(), problem
    return None


class _Hooks:
    """The strict hooks of one ``json.loads`` call. They count their calls, so a refused literal
    is "the n-th NaN/Infinity" or "the n-th object to close", which :mod:`pfarena.jsonlocate`
    turns into an offset without a Python loop over the tokens."""

    __slots__ = ("counts", "kind")

    def __init__(self):
        self.counts = {"const": 0, "object": 0}
        self.kind = ""

    def parse_constant(self, name: str):
        self.counts["const"] += 1
        self.kind = "const"
        raise _Literal(name)

    def pairs(self, pairs: list[tuple[str, Any]]) -> dict:
        self.counts["object"] += 1
        out: dict[str, Any] = {}
        for k, v in pairs:
            if k in out:
                self.kind = "object"
                raise _Literal(k)
            out[k] = v
        return out

    def locate(self, doc, literal: str) -> tuple[str, int, str] | None:
        """``(path, offset, problem)`` of the literal or key the hooks refused."""
        from . import jsonlocate as JL

        n = self.counts[self.kind]
        if self.kind == "object":
            hit = JL.duplicate_key_offset(doc, n)
            if hit is None:
                return None
            pos, key = hit
            return (join_path(JL.path_at(doc, pos), key), pos,
                    f"duplicate key {key!r} (JSON keeps only the last one)")
        pos = JL.nth_value_offset(doc, n, "const")
        if pos is None:
            return None
        return JL.path_at(doc, pos), pos, f"invalid number literal {literal} (NaN and Infinity are not allowed)"


def _located(text: str, path: str, pos: int, problem: str) -> LevelError:
    line, col = _line_col(text, pos)
    return LevelError(path, f"{problem} at line {line} column {col}", line=line, column=col)


def _depth(obj: Any, limit: int) -> int:
    """Nesting depth of a parsed JSON value: the number of arrays/objects on the deepest path
    (as in the text: ``[[1]]`` is 2, a scalar 0). Iterative (no recursion); stops once over ``limit``."""
    stack = [(obj, 1)]
    worst = 0
    while stack:
        o, d = stack.pop()
        if isinstance(o, dict):
            children = o.values()
        elif isinstance(o, (list, tuple)):
            children = o
        else:
            continue
        worst = max(worst, d)
        if d > limit:
            return d
        stack.extend((v, d + 1) for v in children)
    return worst


_NOT_BRACKET = re.compile(r"[^\[\]{}]+")
_PAIR = re.compile(r"\[\]|\{\}")


def _too_deep(text: str) -> bool:
    """Might ``text`` nest deeper than MAX_NESTING? Without a Python loop over characters: drop the
    strings and everything but brackets, then strip innermost ``[]``/``{}`` pairs MAX_NESTING
    times; a well-formed text within the limit is then empty. True also for unbalanced brackets."""
    skeleton = _NOT_BRACKET.sub("", _STRING.sub("", text))
    for _ in range(MAX_NESTING):
        reduced = _PAIR.sub("", skeleton)
        if reduced == skeleton:
            break
        skeleton = reduced
    return bool(skeleton)


#: Above this many characters the nesting check runs vectorised (numpy) rather than by regex passes.
_BIG_TEXT = 1 << 20


def parse_json_text(text: str | bytes) -> Any:
    """Strict JSON: UTF-8, no NaN/Infinity/overflowing literals, no duplicate keys, bounded size and
    nesting. Raises LevelError naming the JSON path and, for text-level problems, line and column."""
    if isinstance(text, (bytes, bytearray)):
        if len(text) > MAX_FILE_BYTES:
            raise LevelError("", f"file is {len(text)} bytes, over the {MAX_FILE_BYTES}-byte limit")
        try:
            text = bytes(text).decode("utf-8-sig")
        except UnicodeDecodeError as e:
            line = text.count(b"\n", 0, e.start) + 1
            col = e.start - (text.rfind(b"\n", 0, e.start) + 1) + 1
            raise LevelError("", f"not UTF-8: invalid byte 0x{text[e.start]:02x} at line {line} column {col} "
                             f"(byte offset {e.start})", line=line, column=col) from None
    elif text.startswith("\ufeff"):
        text = text[1:]
    if len(text) > MAX_FILE_BYTES:
        raise LevelError("", f"text is {len(text)} characters, over the {MAX_FILE_BYTES} limit")
    # Bound nesting before json recurses into it (a deep file would raise RecursionError).
    doc = None  # the vectorised analysis of the text, made at most once (pfarena.jsonlocate)
    if text.count("[") + text.count("{") > MAX_NESTING and (len(text) > _BIG_TEXT or _too_deep(text)):
        from .jsonlocate import Doc, first_too_deep, path_at

        doc = Doc(text)
        pos = first_too_deep(doc, MAX_NESTING)  # None: brackets unbalanced, json says where
        if pos is not None:
            raise _located(text, path_at(doc, pos), pos, f"nesting deeper than {MAX_NESTING} levels")
    hooks = _Hooks()
    failure: tuple | None = None
    try:
        value = json.loads(text, parse_constant=hooks.parse_constant, object_pairs_hook=hooks.pairs)
    except json.JSONDecodeError as e:
        failure = (e.pos, f"malformed JSON: {e.msg}")
    except _Literal as e:
        failure = ("literal", str(e))
    except ValueError:  # an integer literal too long for int(): found below
        failure = (len(text), "")
    except RecursionError:  # pragma: no cover - the bracket scan above bounds the depth
        raise LevelError("", f"nesting deeper than {MAX_NESTING} levels") from None
    first = _risky_at(text)
    risky = min(first) < len(text)
    if failure is None and not risky:
        return value
    from . import jsonlocate as JL

    doc = doc or JL.Doc(text)
    if failure is not None and failure[0] == "literal":
        found = hooks.locate(doc, failure[1])
        if found is None:  # pragma: no cover - the locator and json disagree
            raise LevelError("", f"invalid JSON literal or duplicate key {_clip(failure[1])}")
    elif failure is not None:
        found = (None, failure[0], failure[1])
    else:
        found = None
    big = _overflowing(doc, first, None if found is None else found[1]) if risky else None
    if big is not None:  # a number before the other problem (or the only problem)
        found = (None, big[0], big[2])
    if found is None:
        return value
    path, pos, problem = found
    if not problem:  # pragma: no cover - json refused a number the scan did not find
        raise LevelError("", "a number literal cannot be read")
    raise _located(text, JL.path_at(doc, pos) if path is None else path, pos, problem) from None


def _file_kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def read_file_capped(path: str | os.PathLike, limit: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes, for any reader of user files.

    Never blocks and never reads without bound: the file is opened non-blocking (a FIFO with no
    writer does not hang), must be a regular file (not a FIFO, device or socket: LevelError),
    and is read to at most ``limit + 1`` bytes (a file that grows past the limit while read is
    refused too). A directory raises IsADirectoryError; a missing file FileNotFoundError."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(21, "Is a directory", os.fspath(path))
        if not stat.S_ISREG(st.st_mode):
            raise LevelError("", f"is {_file_kind(st.st_mode)}, not a regular file; levels are read only "
                             "from regular files")
        if st.st_size > limit:
            raise LevelError("", f"file is {st.st_size} bytes, over the {limit}-byte limit")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        chunks, total = [], 0
        while total <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > limit:
            raise LevelError("", f"file is over the {limit}-byte limit")
        return b"".join(chunks)
    finally:
        os.close(fd)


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
    """Validate a parsed JSON value (or JSON text) and build a :class:`Level`.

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
            from . import shapes  # numpy geometry, only for the rarer shapes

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
    from . import shapes

    return shapes.thin_size(o)


def _clear(o: Obstacle, x: float, y: float, r: float) -> float:
    """Clearance of a disc of radius ``r`` at ``(x, y)`` from a polygon or segment obstacle."""
    from . import shapes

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


def check_param(dotted: str, value: Any) -> Any:
    """Check one ``section.key`` value as the loader would; returns the value as the loader keeps
    it (an ``int`` for integer parameters). Raises LevelError with the loader's message (an
    unknown key gets "did you mean ...?")."""
    if dotted not in PARAM_INDEX:
        close = difflib.get_close_matches(dotted, list(PARAM_INDEX), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise LevelError(dotted, f"unknown parameter{hint}")
    p = PARAM_INDEX[dotted]
    section = _parse_section({p.section: {p.key: value}}, p.section)
    return getattr(section, p.key)


def dumps_level(level: Level) -> str:
    """Level as pretty JSON text (ends with a newline)."""
    return json.dumps(level.to_dict(), indent=2, allow_nan=False) + "\n"


def save_level(level: Level, path: str | os.PathLike) -> None:
    """Atomically write a level: a temporary sibling file, fsync, then os.replace."""
    text = dumps_level(level)
    parse_level(json.loads(text))  # never write what would not load back
    from .output import AtomicFile  # a hidden, exclusive-create temporary sibling, fsync, os.replace

    with AtomicFile(path, "w") as fh:
        fh.write(text)


def _fmt_num(v: float) -> str:
    """``1e+06`` -> ``1e6``, ``2000.0`` -> ``2000``, ints exactly."""
    if isinstance(v, int) and not isinstance(v, bool):
        return str(v)
    s = f"{v:g}"
    if "e" in s:
        mant, exp = s.split("e")
        s = f"{mant}e{int(exp)}"
    return s


def param_range(p: Param) -> str:
    """The allowed values of a parameter, e.g. ``[0, 1e6]``, ``(0, 100]``, ``sum / switch``."""
    if p.kind == "choice":
        return " / ".join(f"`{c}`" for c in p.choices)
    lo = "-inf" if p.minimum is None else _fmt_num(p.minimum)
    hi = "inf" if p.maximum is None else _fmt_num(p.maximum)
    text = f"{'(' if p.exclusive_min or p.minimum is None else '['}{lo}, {hi}{']' if p.maximum is not None else ')'}"
    return text + (" integer" if p.kind == "int" else "")


def params_table(section: str | None = None) -> str:
    """Markdown table of every parameter, or of one section's (docs/level-format.md embeds these)."""
    rows = ["| key | default | unit | allowed | paper | meaning |", "|---|---|---|---|---|---|"]
    for p in PARAMS:
        if section is not None and p.section != section:
            continue
        default = f"`{p.default}`" if p.kind == "choice" else f"`{_fmt_num(p.default)}`"
        rows.append(f"| `{p.section}.{p.key}` | {default} | {p.unit} | {param_range(p)} | {p.paper} | {p.doc} |")
    return "\n".join(rows)


# --------------------------------------------------------------------------------------------
# JSON Schema
# --------------------------------------------------------------------------------------------

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
#: Where the generated schema is shipped (package data) and committed.
SCHEMA_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "level.schema.json")


def _param_schema(p: Param) -> dict:
    doc = f"{p.doc} Unit: {p.unit}." if p.unit else p.doc
    if p.paper:
        doc += f" Paper: {p.paper}."
    if p.kind == "choice":
        return {"description": doc, "enum": list(p.choices), "default": p.default}
    out: dict[str, Any] = {"description": doc, "type": "integer" if p.kind == "int" else "number"}
    if p.minimum is not None:
        out["exclusiveMinimum" if p.exclusive_min else "minimum"] = p.minimum
    if p.maximum is not None:
        out["maximum"] = p.maximum
    out["default"] = p.default
    return out


def json_schema() -> dict:
    """The level format v1 as a JSON Schema (draft 2020-12), generated from :data:`PARAMS` and the
    entity definitions. ``pfarena/data/level.schema.json`` is this, written by :func:`schema_text`.

    The schema checks structure, types, required and unknown keys, and per-value ranges. It cannot
    check what needs the whole level: unique ids, goal/home references, bounds relative to the
    world size, overlaps, the total entity count, duplicate keys or NaN literals -- the loader does."""
    coord = {"type": "number", "minimum": 0, "maximum": MAX_WORLD,
             "description": "Position in world units; must also lie inside the world (checked by the loader)."}
    radius = {"type": "number", "minimum": MIN_RADIUS, "maximum": MAX_WORLD, "description": "Radius in world units."}
    ident = {"type": "string", "minLength": 1, "maxLength": MAX_ID_CHARS, "pattern": r"^[^\s\x00-\x1f\x7f-\x9f]*$",
             "description": "Unique id across all entities (no spaces or control characters)."}
    fields = {
        "id": ident, "x": coord, "y": coord, "radius": radius,
        "battery": {"type": "number", "exclusiveMinimum": 0, "maximum": 100, "description": "Start battery, percent."},
        "goal": {"type": "string", "description": "Id of this robot's goal (default: the first goal)."},
        "home": {"type": "string", "description": "Id of this robot's home (default: the first home)."},
        "battery_capacity": {"type": "number", "exclusiveMinimum": 0, "maximum": 1e6, "default": 1.0,
                             "description": "The robot's battery size relative to the standard battery: drains and "
                                            "charging rates in percent are divided by it (default 1)."},
        "drain_per_unit": {"type": "number", "minimum": 0, "maximum": 1e6,
                           "description": "This robot's battery.drain_per_unit (percent/unit; default: the level's)."},
        "drain_per_second": {"type": "number", "minimum": 0, "maximum": 1e6,
                             "description": "This robot's battery.drain_per_second (percent/s; default: the level's)."},
        "drain_idle": {"type": "number", "minimum": 0, "maximum": 1e6,
                       "description": "This robot's battery.drain_idle (percent/s; default: the level's)."},
        "capacity": {"type": "integer", "minimum": 1, "maximum": MAX_CHARGER_SLOTS,
                     "description": "Charging slots: robots that can charge here at once; others wait in a queue "
                                    "outside the dock (default: no limit)."},
        "rate": {"type": "number", "exclusiveMinimum": 0, "maximum": 1e6,
                 "description": "Charging speed here, percent per second (default: the battery section's rule)."},
    }
    what = {"obstacles": "A static circular obstacle: centre and radius.", "robots": "A robot's start state.",
            "homes": "A home: the robot's depot.", "goals": "A goal: where a robot delivers.",
            "chargers": "A charger: where a robot recharges."}
    defs: dict[str, Any] = {}
    for kind, (req, opt) in ENTITY_FIELDS.items():
        defs[kind[:-1]] = {"type": "object", "description": what[kind], "additionalProperties": False,
                           "required": list(req), "properties": {k: fields[k] for k in (*req, *opt)}}
    circle = defs.pop("obstacle")
    circle["properties"]["shape"] = {"const": "circle", "description": "Optional: the default shape."}
    point = {"type": "array", "prefixItems": [coord, coord], "minItems": 2, "maxItems": 2,
             "description": "[x, y], world units."}
    defs["circle_obstacle"] = circle
    defs["polygon_obstacle"] = {
        "type": "object", "description": "A static simple polygon (either orientation, concave allowed).",
        "additionalProperties": False, "required": ["id", "shape", "points"],
        "properties": {"id": ident, "shape": {"const": "polygon"},
                       "points": {"type": "array", "items": point, "minItems": 3, "maxItems": MAX_POINTS}}}
    defs["segment_obstacle"] = {
        "type": "object", "description": "A static polyline wall of full width thickness.",
        "additionalProperties": False, "required": ["id", "shape", "points", "thickness"],
        "properties": {"id": ident, "shape": {"const": "segment"},
                       "points": {"type": "array", "items": point, "minItems": 2, "maxItems": MAX_POINTS},
                       "thickness": {**radius, "description": "Full width of the wall, world units."}}}
    defs["obstacle"] = {"description": "A static obstacle: a circle, a polygon or a segment wall.",
                        "oneOf": [{"$ref": "#/$defs/circle_obstacle"}, {"$ref": "#/$defs/polygon_obstacle"},
                                  {"$ref": "#/$defs/segment_obstacle"}]}
    for sec in SECTIONS:
        defs[sec] = {"type": "object", "description": f"The {sec} parameters (all optional, defaults below).",
                     "additionalProperties": False,
                     "properties": {p.key: _param_schema(p) for p in PARAMS if p.section == sec}}
    line = {"type": "string", "maxLength": MAX_TEXT_CHARS, "pattern": r"^[^\x00-\x1f\x7f-\x9f]*$"}
    text = {"type": "string", "maxLength": MAX_TEXT_CHARS, "pattern": r"^[^\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]*$"}
    props: dict[str, Any] = {
        "$schema": {"type": "string", "description": "Optional: where editors find this schema."},
        "format": {"const": FORMAT},
        "version": {"const": VERSION, "description": "Level format version."},
        "name": {**line, "description": "Shown in reports, figures and command output (default: untitled); one line."},
        "description": {**text, "description": "Free text."},
        "world": {"type": "object", "description": "The world rectangle [0, width] x [0, height], world units.",
                  "additionalProperties": False, "required": ["width", "height"],
                  "properties": {k: {"type": "number", "minimum": MIN_WORLD, "maximum": MAX_WORLD}
                                 for k in ("width", "height")}},
    }
    for kind in LISTS:
        arr: dict[str, Any] = {"type": "array", "items": {"$ref": f"#/$defs/{kind[:-1]}"}, "maxItems": MAX_ENTITIES}
        if kind in TOP_REQUIRED:
            arr["minItems"] = 1
        props[kind] = arr
    props["notes"] = {"type": "object", "maxProperties": MAX_NOTES, "additionalProperties": text,
                      "propertyNames": {"maxLength": MAX_TEXT_CHARS, "pattern": line["pattern"]},
                      "description": "Free-form string notes."}
    for sec in SECTIONS:
        props[sec] = {"$ref": f"#/$defs/{sec}"}
    return {
        "$schema": SCHEMA_DIALECT,
        "title": "pfarena level, format v1",
        "description": "A pfarena level. Generated from pfarena.level (PARAMS and the entity definitions); "
                       "the loader checks more (ids, references, bounds, overlaps).",
        "type": "object",
        "required": list(TOP_REQUIRED),
        "additionalProperties": False,
        "properties": {k: props[k] for k in (*TOP_REQUIRED, *TOP_OPTIONAL)},
        "$defs": defs,
    }


def schema_text() -> str:
    """:func:`json_schema` as the exact text of ``pfarena/data/level.schema.json``."""
    return json.dumps(json_schema(), indent=2, ensure_ascii=True) + "\n"


#: Markers around each generated table in docs/level-format.md: ``<!-- params:SECTION -->``.
DOC_MARK = "<!-- params:{} -->"
DOC_END = "<!-- /params -->"


def render_doc(doc: str) -> str:
    """``doc`` with the text between each ``<!-- params:SECTION -->`` / ``<!-- /params -->`` pair
    replaced by ``params_table(SECTION)`` (how docs/level-format.md is kept in sync)."""
    for sec in SECTIONS:
        start = DOC_MARK.format(sec)
        a = doc.find(start)
        if a < 0:
            continue
        b = doc.index(DOC_END, a)
        doc = doc[:a] + f"{start}\n{params_table(sec)}\n" + doc[b:]
    return doc


if __name__ == "__main__":  # python -m pfarena.level: regenerate the schema file and the doc tables
    import sys

    with open(SCHEMA_PATH, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(schema_text())
    docs = os.path.join(os.path.dirname(os.path.dirname(SCHEMA_PATH)), "..", "docs", "level-format.md")
    if os.path.exists(docs):
        with open(docs, encoding="utf-8") as fh:
            text = fh.read()
        with open(docs, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(render_doc(text))
    print(f"wrote {SCHEMA_PATH}" + (f" and {os.path.normpath(docs)}" if os.path.exists(docs) else ""), file=sys.stderr)
