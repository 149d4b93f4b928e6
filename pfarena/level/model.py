"""The level model: frozen dataclasses for places, chargers, obstacles, robots and the level."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from dataclasses import field as dc_field
from typing import Any, Mapping

from .limits import FORMAT, VERSION
from .params import SECTIONS, BatteryParams, ControllerParams, FieldParams, PhysicsParams, RunParams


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
    """A validated level. Build it with :func:`~pfarena.level.load_level` or :func:`~pfarena.level.parse_level`."""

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
        """The level as a JSON-ready dict in format v1 (round-trips through :func:`~pfarena.level.parse_level`)."""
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
        from .dumping import apply_overrides
        from .validation import parse_level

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
