"""What both readers share: the error type, the result, and :class:`LevelBuilder`, which collects
entities in world units, clips shapes to the world, names them, and validates the finished level
with pfarena's own loader (mapping its complaints back to the source file's paths)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

from ..errors import InputError
from ..level.limits import MAX_ENTITIES

FORMATS = ("irsim", "tiled")
#: Coordinates are rounded to this many decimals (1e-9 world units), so that a level exported to
#: pixels and read back gives the very same numbers.
DECIMALS = 9
#: Wall thickness (world units) for lines that have none (IR-SIM linestrings, Tiled polylines).
DEFAULT_THICKNESS = 0.1
#: Most objects one import may create (the level format's entity limit).
MAX_OBJECTS = MAX_ENTITIES


class FormatError(InputError):
    """The source file cannot be converted. ``str(err)`` is one line: ``path: what is wrong``,
    where ``path`` names the place in the source file (``robot[0].shape.radius``)."""

    def __init__(self, path: str, message: str):
        self.path = path
        self.message = " ".join(str(message).splitlines())
        super().__init__(f"{path or '$'}: {self.message}")


@dataclass
class ImportResult:
    """A converted level: ``level`` (a dict in format v1, validated by the loader unless asked
    not to), ``warnings`` (one line each, ``path: what was ignored or changed``) and ``summary``
    (counts for the command line)."""

    level: dict
    warnings: list[str] = field(default_factory=list)
    summary: dict = field(default_factory=dict)


def missing_extra(module: str) -> FormatError:
    return FormatError("", f"importing needs the {module!r} package: pip install 'pfarena[import]'")


def need_shapely():
    """The shapely module, or a FormatError naming the extra to install."""
    try:
        import shapely
        import shapely.geometry  # noqa: F401
    except ImportError:  # pragma: no cover - the import extra is part of the test extra
        raise missing_extra("shapely") from None
    return shapely


def num(value: Any, path: str, *, positive: bool = False, minimum: float | None = None) -> float:
    """A finite number (never a bool), or a FormatError at ``path``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FormatError(path, f"must be a number, got {short(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise FormatError(path, f"must be a finite number, got {short(value)}")
    if positive and v <= 0:
        raise FormatError(path, f"must be a number > 0, got {short(value)}")
    if minimum is not None and v < minimum:
        raise FormatError(path, f"must be >= {minimum:g}, got {short(value)}")
    return v


def short(value: Any, n: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= n else text[: n - 3] + "..."


def q(v: float) -> float:
    """Round to :data:`DECIMALS` places (and never write ``-0.0``)."""
    return round(float(v), DECIMALS) + 0.0


_IDENT = re.compile(r"[^\s\x00-\x1f\x7f-\x9f]{1,64}\Z")


def is_ident(text: Any) -> bool:
    """Whether ``text`` can be a level id as it is (1-64 characters, no whitespace or control)."""
    return isinstance(text, str) and bool(_IDENT.match(text))


class LevelBuilder:
    """Collects a level in pfarena world units (origin bottom-left, y up).

    Every ``add_*`` takes ``src``, the path of the object in the source file; it is used in
    warnings and to name the source of a problem the loader finds in the finished level."""

    def __init__(self, fmt: str, width: float, height: float):
        self.fmt = fmt
        self.width = width
        self.height = height
        self.obstacles: list[dict] = []
        self.robots: list[dict] = []
        self.places: dict[str, list[dict]] = {"homes": [], "goals": [], "chargers": []}
        self.sources: dict[str, list[str]] = {"obstacles": [], "robots": [], "homes": [], "goals": [],
                                              "chargers": []}
        self.warnings: list[str] = []
        self.used: set[str] = set()
        self.reserved: set[str] = set()  # names the source gives, kept free for their owners
        #: where each parameter (``"field.beta"``) came from in the source, for error messages
        self.param_sources: dict[str, str] = {}
        self._geoms: list[tuple[Any, float]] = []  # shapely geometry, padding (half a wall's thickness)
        self._box = None

    # ---------------------------------------------------------------- bookkeeping

    def warn(self, path: str, message: str) -> None:
        self.warnings.append(f"{path or '$'}: {message}")

    def reserve(self, name: str) -> None:
        """Keep ``name`` out of the generated ids (an object further on asks for it)."""
        self.reserved.add(name)

    def new_id(self, prefix: str, wanted: str | None = None) -> str:
        """``wanted`` if it is a usable, unused id; else the first free ``prefix<n>``."""
        if wanted is not None and is_ident(wanted) and wanted not in self.used:
            self.used.add(wanted)
            return wanted
        n = 1
        while f"{prefix}{n}" in self.used or f"{prefix}{n}" in self.reserved:
            n += 1
        self.used.add(f"{prefix}{n}")
        return f"{prefix}{n}"

    def _count(self) -> int:
        return len(self.obstacles) + len(self.robots) + sum(len(v) for v in self.places.values())

    def _room(self, src: str) -> None:
        if self._count() >= MAX_OBJECTS:
            raise FormatError(src, f"more than {MAX_OBJECTS} objects in all (the level format's limit)")

    # ---------------------------------------------------------------- geometry

    def _world_box(self):
        if self._box is None:
            from shapely.geometry import box

            self._box = box(0.0, 0.0, self.width, self.height)
        return self._box

    def _inside(self, x: float, y: float) -> bool:
        return 0.0 <= x <= self.width and 0.0 <= y <= self.height

    def _clean(self, pts, closed: bool) -> list[list[float]]:
        """Round and clamp into the world, then drop repeated points (and, for a polygon, a
        last point that repeats the first)."""
        out: list[list[float]] = []
        for x, y in pts:
            p = [min(max(q(x), 0.0), q(self.width)), min(max(q(y), 0.0), q(self.height))]
            if not out or p != out[-1]:
                out.append(p)
        while closed and len(out) > 1 and out[0] == out[-1]:
            out.pop()
        return out

    def add_circle(self, src: str, x: float, y: float, r: float, name: str | None = None) -> None:
        """A circle; one whose centre lies outside the world but that reaches into it becomes
        its part inside, a polygon (the level format wants circle centres inside)."""
        self._room(src)
        if self._inside(x, y):
            oid = self.new_id("o", name)
            self.obstacles.append({"id": oid, "x": q(x), "y": q(y), "radius": q(r)})
            self.sources["obstacles"].append(src)
            from shapely.geometry import Point

            self._geoms.append((Point(x, y).buffer(r, 32), 0.0))
            return
        from shapely.geometry import Point

        disc = Point(x, y).buffer(r, 16)
        if not disc.intersects(self._world_box()) or disc.intersection(self._world_box()).area < 1e-6:
            self.warn(src, f"circle at ({x:g}, {y:g}) lies outside the {self.width:g} x {self.height:g} "
                      "world, left out")
            return
        self.warn(src, f"circle centre ({x:g}, {y:g}) lies outside the world: its part inside becomes a polygon")
        self._polygon_pieces(src, list(disc.exterior.coords)[:-1], name, already_warned=True)

    def add_polygon(self, src: str, pts, name: str | None = None) -> None:
        """A simple polygon (world units); the part outside the world is cut off, with a warning."""
        self._polygon_pieces(src, pts, name)

    def _polygon_pieces(self, src: str, pts, name: str | None, already_warned: bool = False) -> None:
        from shapely.geometry import Polygon

        if all(self._inside(x, y) for x, y in pts):
            pieces = [pts]
        else:
            inter = Polygon(pts).intersection(self._world_box())
            parts = [g for g in getattr(inter, "geoms", [inter]) if g.geom_type == "Polygon" and g.area > 1e-6]
            if not parts:
                self.warn(src, f"polygon lies outside the {self.width:g} x {self.height:g} world, left out")
                return
            if not already_warned:
                self.warn(src, "polygon reaches past the world's border: cut to its part inside"
                          + (f" ({len(parts)} pieces)" if len(parts) > 1 else ""))
            pieces = [list(g.exterior.coords)[:-1] for g in parts]
        for k, piece in enumerate(pieces):
            self._room(src)
            points = self._clean(piece, closed=True)
            if len(points) < 3 or Polygon(points).area < 1e-6:
                self.warn(src, "polygon has no area once rounded to the world, left out")
                continue
            oid = self.new_id("p", name if k == 0 else None)
            self.obstacles.append({"id": oid, "shape": "polygon", "points": points})
            self.sources["obstacles"].append(src)
            self._geoms.append((Polygon(points), 0.0))

    def add_segment(self, src: str, pts, thickness: float, name: str | None = None) -> None:
        """A polyline wall ``thickness`` wide; the part outside the world is cut off, with a warning."""
        from shapely.geometry import LineString

        if all(self._inside(x, y) for x, y in pts):
            pieces = [pts]
        else:
            inter = LineString(pts).intersection(self._world_box())
            parts = [g for g in getattr(inter, "geoms", [inter]) if g.geom_type == "LineString" and g.length > 1e-9]
            if not parts:
                self.warn(src, f"line lies outside the {self.width:g} x {self.height:g} world, left out")
                return
            self.warn(src, "line reaches past the world's border: cut to its part inside"
                      + (f" ({len(parts)} pieces)" if len(parts) > 1 else ""))
            pieces = [list(g.coords) for g in parts]
        for k, piece in enumerate(pieces):
            self._room(src)
            points = self._clean(piece, closed=False)
            if len(points) < 2:
                self.warn(src, "line has no length once rounded to the world, left out")
                continue
            oid = self.new_id("w", name if k == 0 else None)
            self.obstacles.append({"id": oid, "shape": "segment", "points": points, "thickness": q(thickness)})
            self.sources["obstacles"].append(src)
            self._geoms.append((LineString(points), 0.5 * thickness))

    def clearance(self, x: float, y: float) -> float:
        """Distance from ``(x, y)`` to the nearest obstacle surface added so far (negative or zero
        inside one; ``inf`` with no obstacles)."""
        from shapely.geometry import Point

        p = Point(x, y)
        best = math.inf
        for geom, pad in self._geoms:
            d = geom.distance(p) - pad
            if geom.geom_type == "Polygon" and d <= 0.0:
                d = -geom.exterior.distance(p)
            best = min(best, d)
        return best

    def gap(self, geom, pad: float = 0.0) -> float:
        """Smallest distance from a shapely geometry (grown by ``pad``) to the obstacles added so
        far (0 where they touch or overlap; ``inf`` with no obstacles)."""
        return min((geom.distance(g) - pad - p for g, p in self._geoms), default=math.inf)

    # ---------------------------------------------------------------- robots and places

    def add_place(self, kind: str, src: str, x: float, y: float, name: str | None = None) -> str:
        self._room(src)
        pid = self.new_id({"homes": "h", "goals": "g", "chargers": "c"}[kind], name)
        self.places[kind].append({"id": pid, "x": q(x), "y": q(y)})
        self.sources[kind].append(src)
        return pid

    def add_robot(self, src: str, x: float, y: float, radius: float, battery: float = 100.0,
                  goal: str | None = None, home: str | None = None, name: str | None = None) -> str:
        self._room(src)
        rid = self.new_id("r", name)
        item = {"id": rid, "x": q(x), "y": q(y), "radius": q(radius), "battery": q(battery)}
        if goal is not None:
            item["goal"] = goal
        if home is not None:
            item["home"] = home
        self.robots.append(item)
        self.sources["robots"].append(src)
        return rid

    # ---------------------------------------------------------------- the level

    def level(self, name: str, description: str, sections: dict | None = None,
              notes: dict | None = None) -> dict:
        sections = dict(sections or {})
        schema = sections.pop("$schema", None)
        out: dict[str, Any] = {"$schema": schema} if schema else {}
        out.update({"format": "pfarena-level", "version": 1, "name": name})
        if description:
            out["description"] = description
        out["world"] = {"width": q(self.width), "height": q(self.height)}
        out["obstacles"] = self.obstacles
        out["robots"] = self.robots
        out.update(self.places)
        for sec, values in sections.items():
            if values:
                out[sec] = values
        if notes:
            out["notes"] = notes
        return out

    def summary(self) -> dict:
        shapes = {"circle": 0, "polygon": 0, "segment": 0}
        for o in self.obstacles:
            shapes[o.get("shape", "circle")] += 1
        return {"robots": len(self.robots), **{k: len(v) for k, v in self.places.items()},
                "obstacles": len(self.obstacles), "shapes": shapes, "width": self.width, "height": self.height}

    def validate(self, level: dict) -> None:
        """Check ``level`` with pfarena's loader; its first problem becomes a FormatError at the
        source path of the entity it names."""
        from ..level import validate_level

        problems = validate_level(level, limit=1)
        if not problems:
            return
        e = problems[0]
        m = re.match(r"(obstacles|robots|homes|goals|chargers)\[(\d+)\]", e.path)
        src = ""
        if m and int(m.group(2)) < len(self.sources[m.group(1)]):
            src = self.sources[m.group(1)][int(m.group(2))]
        elif e.path in self.param_sources:
            src = self.param_sources[e.path]
        raise FormatError(src, f"{e.message} (in the imported level: {e.path or '$'})")
