"""IR-SIM YAML worlds -> pfarena levels.

An IR-SIM world has a ``world`` section (``width``, ``height``, ``offset``, ``step_time``, ...) and
``robot`` and ``obstacle`` sections, each one object or a list of object groups. A group makes
``number`` objects placed by its ``distribution`` (``manual``: the listed ``state``/``goal``
values, the last one repeated; ``random``: uniform in ``range_low``..``range_high`` with
``min_distance`` between points; ``circle``: evenly on a circle, goals opposite). Per-object
values given as lists are spread over the group the same way.

What becomes what (IR-SIM coordinates minus ``world.offset`` are pfarena's; both have y up):

* a robot -> a pfarena robot (a disc: circle radius, or the disc around the robot's point that
  covers a rectangle or polygon), its start ``state`` -> a home ``h<n>`` and its ``goal`` -> a
  goal ``g<n>``, one of each per robot; battery 100. Kinematics other than ``omni`` become
  holonomic, with a warning.
* an obstacle (``unobstructed: true`` ones, which nothing collides with, are left out) ->
  ``circle`` -> circle; ``rectangle`` and ``polygon`` -> polygon (vertices in the
  object's frame, turned by the state's theta and moved to its x, y, as IR-SIM does);
  ``linestring`` -> a segment wall (``thickness``, default 0.1 units, since IR-SIM lines have no
  width). Parts outside the world are cut off, with a warning.
* ``world.step_time`` -> ``run.dt``; ``sample_time`` -> ``run.frame_every``; the robots' speed
  (``vel_max``, IR-SIM's default 1) x ``step_time`` -> ``controller.max_step``;
  ``goal_threshold`` -> ``controller.arrival_radius``.

Every other key gets one warning line (``robot[0].sensors: no equivalent in pfarena, ignored``);
a key IR-SIM does not know either gets a "did you mean" suggestion. Random placements and random
shapes come from one ``numpy.random.default_rng(seed)``, and are re-drawn until the level is
valid and playable: a random obstacle keeps every robot, home and goal clear by the robot's
radius plus :data:`CLEARANCE_MARGIN`, and the straight line between each robot's home and goal by
as much (so a robot fits at its targets, out of the worst of the repulsion, and a field-driven
robot is not led into a dead end on its way), and leaves a gap of at least the largest robot's diameter plus the margin to every
other obstacle (so robots can pass between any two). Where a world is too dense for that gap
within :data:`MAX_TRIES` draws, the gap is relaxed in steps (half of it, then none: obstacles
may touch, as IR-SIM lets them), with one warning naming the group. Random robots and goals keep
the same clearance from the obstacles (a random goal its straight line too, where the first 60 %
of its draws can find one).
"""

from __future__ import annotations

import difflib
import math
from typing import Any

import numpy as np

from .common import (
    DEFAULT_THICKNESS,
    MAX_OBJECTS,
    FormatError,
    ImportResult,
    LevelBuilder,
    missing_extra,
    need_shapely,
    num,
    q,
    short,
)

#: The object keys IR-SIM documents (robots and obstacles alike).
OBJECT_KEYS = ("number", "distribution", "kinematics", "shape", "state", "velocity", "goal", "behavior",
               "role", "color", "static", "vel_min", "vel_max", "acce", "angle_range", "goal_threshold",
               "sensors", "arrive_mode", "description", "unobstructed", "plot", "state_dim", "vel_dim",
               "fov", "fov_radius", "name", "group")
WORLD_KEYS = ("name", "height", "width", "step_time", "sample_time", "offset", "control_mode",
              "collision_mode", "obstacle_map", "mdownsample", "status", "plot")
SHAPE_KEYS = {
    "circle": ("name", "radius", "random_shape", "radius_range", "center", "wheelbase"),
    "rectangle": ("name", "length", "width", "wheelbase"),
    "polygon": ("name", "vertices", "random_shape", "is_convex", "number", "center_range", "avg_radius_range",
                "irregularity_range", "spikeyness_range", "num_vertices_range"),
}
SHAPE_KEYS["linestring"] = SHAPE_KEYS["polygon"]
DISTRIBUTIONS = ("manual", "random", "circle")
MAX_TRIES = 1000
#: Free space (world units) a random obstacle leaves around a robot's disc at its home or goal, and
#: on top of the largest robot's diameter between two obstacles: the reach of the default
#: field's clearance repulsion (``field.obstacle_sigma`` = 1).
CLEARANCE_MARGIN = 1.0
#: (share of an obstacle's draws, share of the full gap to the other obstacles they must keep): the
#: first 60 % keep all of it, the next 30 % half, the last 10 % need only not overlap another one.
GAP_TIERS = ((0.6, 1.0), (0.9, 0.5), (1.0, 0.0))

#: IR-SIM's defaults (its object factory), used when a key is missing.
DEFAULT_STATE = [1.0, 1.0, 0.0]
DEFAULT_GOAL = [1.0, 9.0, 0.0]
DEFAULT_SPEED = 1.0


def read_irsim(data: bytes, *, name: str = "imported", seed: int = 0, thickness: float | None = None,
               validate: bool = True) -> ImportResult:
    """Convert an IR-SIM world (YAML bytes) to a pfarena level dict; see the module docstring.
    ``validate=False`` skips the final check by pfarena's loader."""
    need_shapely()
    doc = load_yaml(data)
    return _Reader(doc, name, seed, DEFAULT_THICKNESS if thickness is None else thickness).run(validate)


def load_yaml(data: bytes) -> Any:
    """YAML with PyYAML's safe loader, refusing duplicate keys (YAML keeps the last one silently)."""
    try:
        import yaml
    except ImportError:  # pragma: no cover - the import extra is part of the test extra
        raise missing_extra("pyyaml") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise FormatError("", f"not UTF-8: invalid byte 0x{data[e.start]:02x} at byte offset {e.start}") from None

    class Loader(yaml.SafeLoader):
        pass

    def mapping(loader, node, deep=False):
        loader.flatten_mapping(node)
        seen = set()
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=True)
            try:
                dup = key in seen
                seen.add(key)
            except TypeError:
                raise yaml.constructor.ConstructorError(None, None, "a key that is not a scalar",
                                                        key_node.start_mark) from None
            if dup:
                raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r} (YAML keeps only "
                                                        "the last one)", key_node.start_mark)
        return yaml.SafeLoader.construct_mapping(loader, node, deep)

    Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    try:
        return yaml.load(text, Loader=Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f" at line {mark.line + 1} column {mark.column + 1}" if mark else ""
        raise FormatError("", f"YAML: {e.problem or e.context}{where}") from None
    except yaml.YAMLError as e:
        raise FormatError("", f"YAML: {' '.join(str(e).split())}") from None


# ------------------------------------------------------------------------------------------------
# small readers
# ------------------------------------------------------------------------------------------------


def _numbers(v: Any) -> bool:
    return isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)


def spread(value: Any, n: int, path: str) -> list[tuple[Any, str]]:
    """IR-SIM's rule for per-object values: a single value (or a list of numbers) is repeated, a
    list of values is cut to ``n`` or padded with its last item. Returns ``(value, path)`` pairs."""
    if n == 0:
        return []
    if not isinstance(value, list) or _numbers(value):
        return [(value, path)] * n
    if not value:
        raise FormatError(path, "must not be an empty list")
    out = [(v, f"{path}[{k}]") for k, v in enumerate(value[:n])]
    return out + [out[-1]] * (n - len(out))


def _vec(value: Any, path: str, least: int = 2) -> list[float]:
    if not isinstance(value, list) or len(value) < least:
        raise FormatError(path, f"must be a list of at least {least} numbers, got {short(value)}")
    return [num(v, f"{path}[{k}]") for k, v in enumerate(value)]


def _state(value: Any, path: str) -> tuple[float, float, float]:
    """``[x, y, theta]`` (theta 0 when missing; further entries are IR-SIM's, unused here)."""
    v = _vec(value, path)
    return v[0], v[1], v[2] if len(v) > 2 else 0.0


def _named(value: Any, path: str, default: str | None = None) -> tuple[str | None, dict]:
    """A ``{name: ..., ...}`` parameter dict (IR-SIM's form for shape, distribution, kinematics)."""
    if value is None:
        return default, {}
    if not isinstance(value, dict):
        raise FormatError(path, f"must be a mapping like {{name: ...}}, got {short(value)}")
    nm = value.get("name", default)
    if nm is not None and not isinstance(nm, str):
        raise FormatError(f"{path}.name", f"must be a string, got {short(nm)}")
    return nm, value


def _range(value: Any, path: str, default: list[float]) -> list[float]:
    if value is None:
        return default
    v = _vec(value, path)
    if len(v) != 2 or v[0] > v[1]:
        raise FormatError(path, f"must be [low, high] with low <= high, got {short(value)}")
    return v


def _transform(points, state) -> list[tuple[float, float]]:
    """Vertices in an object's frame -> world: turned by theta, then moved by (x, y) (IR-SIM's rule)."""
    x, y, th = state
    c, s = math.cos(th), math.sin(th)
    return [(px * c - py * s + x, px * s + py * c + y) for px, py in points]


def random_polygon(rng: np.random.Generator, center_range, radius_range, irregularity_range,
                   spikeyness_range, vertices_range) -> list[tuple[float, float]]:
    """A random star-shaped (so simple) polygon: ``n`` vertices around a centre drawn in
    ``center_range`` ([min_x, min_y, max_x, max_y]), at angles spaced 2 pi/n apart give or take
    ``irregularity`` (0..1) of that, and at radii drawn around the average radius with a spread of
    ``spikeyness`` (0..1) of it, kept within [0.1, 2] times the average. Each parameter is drawn
    from its ``[low, high]`` range; ``n`` from ``[low, high)`` like numpy's ``integers``."""
    cx = rng.uniform(center_range[0], center_range[2])
    cy = rng.uniform(center_range[1], center_range[3])
    avg = rng.uniform(*radius_range)
    irregularity = min(max(rng.uniform(*irregularity_range), 0.0), 1.0) * 2 * math.pi
    spikeyness = min(max(rng.uniform(*spikeyness_range), 0.0), 1.0) * avg
    lo, hi = int(vertices_range[0]), int(vertices_range[1])
    n = max(3, lo if hi <= lo else int(rng.integers(lo, hi)))
    base = 2 * math.pi / n
    steps = rng.uniform(base - irregularity / n, base + irregularity / n, n)
    steps *= 2 * math.pi / steps.sum()
    angle = rng.uniform(0, 2 * math.pi)
    pts = []
    for step in steps:
        r = min(max(rng.normal(avg, spikeyness) if spikeyness > 0 else avg, 0.1 * avg), 2 * avg)
        pts.append((cx + r * math.cos(angle), cy + r * math.sin(angle)))
        angle += step
    return pts


# ------------------------------------------------------------------------------------------------
# the reader
# ------------------------------------------------------------------------------------------------


class _Reader:
    def __init__(self, doc: Any, name: str, seed: int, thickness: float):
        self.doc = doc
        self.name = name
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        if not (isinstance(thickness, (int, float)) and math.isfinite(thickness) and thickness > 0):
            raise FormatError("--thickness", f"must be a number > 0, got {thickness!r}")
        self.thickness = float(thickness)
        self.speeds: list[tuple[float, str]] = []
        self.thresholds: list[tuple[float, str]] = []
        self.robot_discs: list[tuple[float, float, float]] = []  # x, y, r of robots placed so far
        #: Each robot placed so far: its home, its goal and its radius. Random obstacles keep the
        #: straight line between the two clear by the radius + CLEARANCE_MARGIN.
        self.routes: list[tuple[tuple[float, float], tuple[float, float], float]] = []
        self.passage = 0.0  # gap random obstacles leave between them: the largest robot's diameter + margin

    # ------------------------------------------------------------- top level

    def run(self, validate: bool) -> ImportResult:
        doc = self.doc
        if doc is None:
            raise FormatError("", "the file is empty (an IR-SIM world has world, robot and obstacle sections)")
        if not isinstance(doc, dict):
            raise FormatError("", f"must be a mapping with world, robot and obstacle sections, got {short(doc)}")
        world = doc.get("world", {})
        if world is None:
            world = {}
        if not isinstance(world, dict):
            raise FormatError("world", f"must be a mapping, got {short(world)}")
        width = num(world.get("width", 10), "world.width", positive=True)
        height = num(world.get("height", 10), "world.height", positive=True)
        offset = _vec(world.get("offset", [0, 0]), "world.offset")
        self.ox, self.oy = offset[0], offset[1]
        self.b = b = LevelBuilder("irsim", width, height)
        for key in doc:
            if key not in ("world", "robot", "obstacle"):
                b.warn(str(key), self._why(key, ("world", "robot", "obstacle")))
        dt = num(world["step_time"], "world.step_time", positive=True) if "step_time" in world else None
        # IR-SIM robots have no battery: nothing drains, so an imported world plays as it does there
        sections: dict[str, dict] = {"run": {}, "controller": {},
                                     "battery": {"drain_per_unit": 0.0, "drain_per_second": 0.0}}
        if dt is not None:
            sections["run"]["dt"] = dt
            b.param_sources["run.dt"] = "world.step_time"
        if "sample_time" in world:
            sample = num(world["sample_time"], "world.sample_time", positive=True)
            sections["run"]["frame_every"] = max(1, round(sample / (dt or 0.1)))
        title = world.get("name")
        if title is not None and not isinstance(title, str):
            raise FormatError("world.name", f"must be a string, got {short(title)}")
        for key in world:
            if key in ("width", "height", "offset", "step_time", "sample_time", "name"):
                continue
            if key == "obstacle_map":
                b.warn(f"world.{key}", "grid (image) maps have no equivalent in pfarena, ignored: the level "
                       "has none of the map's obstacles")
            else:
                b.warn(f"world.{key}", self._why(key, WORLD_KEYS))

        robots = self._groups(doc.get("robot"), "robot")
        obstacles = self._groups(doc.get("obstacle"), "obstacle")
        if not robots:
            raise FormatError("robot", "the world has no robot (a pfarena level needs at least one)")
        self.passage = 2.0 * self._largest_robot_radius(robots) + CLEARANCE_MARGIN
        # Fixed things first, random ones after, so that random draws can avoid everything fixed.
        for g in obstacles:
            if not g["random"]:
                self._obstacles(g)
        for g in robots:
            if not g["random"]:
                self._robots(g)
        for g in obstacles:
            if g["random"]:
                self._obstacles(g)
        for g in robots:
            if g["random"]:
                self._robots(g)

        notes = {"import": f"Imported from the IR-SIM world '{self.name}' by pfarena import (seed {self.seed}).",
                 "battery": "IR-SIM robots have no battery: battery.drain_per_unit and drain_per_second are 0, so "
                            "no robot runs flat. Set them (and add chargers) to study energy."}
        if self.speeds:
            speed, where = min(self.speeds)
            if len({s for s, _ in self.speeds}) > 1:
                b.warn(where, f"robots have different top speeds; pfarena has one controller.max_step for "
                       f"all, set from the smallest, {speed:g}")
            if speed <= 0:
                raise FormatError(where, f"the robot's top speed must be > 0, got {speed:g}")
            step = dt or 0.1
            sections["controller"]["max_step"] = q(speed * step)
            b.param_sources["controller.max_step"] = where
            notes["controller.max_step"] = (f"IR-SIM top speed {speed:g} units/s (vel_max) x step_time "
                                            f"{step:g} s.")
        if self.thresholds:
            thr, where = min(self.thresholds)
            if len({t for t, _ in self.thresholds}) > 1:
                b.warn(where, f"robots have different goal_threshold values; pfarena has one "
                       f"controller.arrival_radius, the smallest, {thr:g}")
            sections["controller"]["arrival_radius"] = thr
            b.param_sources["controller.arrival_radius"] = where
        if any(o.get("shape") == "segment" for o in b.obstacles):
            notes["segments"] = (f"IR-SIM linestrings have no width; they are walls {self.thickness:g} units "
                                 "thick (pfarena import --thickness).")
        level = b.level(title or self.name, f"Imported from the IR-SIM world '{self.name}'.", sections, notes)
        if validate:
            b.validate(level)
        return ImportResult(level, b.warnings, b.summary())

    def _why(self, key: Any, known) -> str:
        """The warning for a key: no equivalent, or not IR-SIM's either (with a suggestion)."""
        if key in known:
            return "no equivalent in pfarena, ignored"
        close = difflib.get_close_matches(str(key), known, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return f"not an IR-SIM key{hint}, ignored"

    def _groups(self, section: Any, kind: str) -> list[dict]:
        if section is None:
            return []
        items = [(section, kind)] if isinstance(section, dict) else \
            [(g, f"{kind}[{i}]") for i, g in enumerate(section)] if isinstance(section, list) else None
        if items is None:
            raise FormatError(kind, f"must be a mapping or a list of mappings, got {short(section)}")
        out = []
        for g, path in items:
            if not isinstance(g, dict):
                raise FormatError(path, f"must be a mapping, got {short(g)}")
            number = g.get("number", 1)
            if isinstance(number, bool) or not isinstance(number, int) or number < 0:
                raise FormatError(f"{path}.number", f"must be a whole number >= 0, got {short(number)}")
            if number > MAX_OBJECTS:
                raise FormatError(f"{path}.number", f"{number} objects, over the level format's limit of {MAX_OBJECTS}")
            dist, dparams = _named(g.get("distribution"), f"{path}.distribution", "manual")
            if dist not in DISTRIBUTIONS:
                close = difflib.get_close_matches(str(dist), DISTRIBUTIONS, n=1)
                raise FormatError(f"{path}.distribution.name", f"must be one of {', '.join(DISTRIBUTIONS)}, got "
                                  f"{short(dist)}" + (f" (did you mean {close[0]!r}?)" if close else ""))
            shapes = spread(g.get("shape", {"name": "circle"}), number, f"{path}.shape")
            random_shape = any(isinstance(s, dict) and s.get("random_shape") for s, _ in shapes)
            out.append({"g": g, "path": path, "kind": kind, "number": number, "dist": dist, "dparams": dparams,
                        "shapes": shapes, "random": dist == "random" or random_shape})
            known = {"manual": ("name",), "random": ("name", "range_low", "range_high", "min_distance"),
                     "circle": ("name", "center", "radius")}[dist]
            for key in dparams:
                if key not in known:
                    self.b.warn(f"{path}.distribution.{key}", self._why(key, known))
        return out

    # ------------------------------------------------------------- placement

    def _positions(self, grp: dict, what: str) -> list[tuple[tuple[float, float, float], str] | None]:
        """Per-object states (``what="state"``) or goals for a manual or circle group; None for
        each object of a random group (drawn later)."""
        g, path, n, dist = grp["g"], grp["path"], grp["number"], grp["dist"]
        if dist != "manual" and what in g and (what == "state" or grp["kind"] == "robot"):
            self.b.warn(f"{path}.{what}", f"ignored by the {dist} distribution (as in IR-SIM)")
        if dist == "random":
            return [None] * n
        if dist == "circle":
            centre = _vec(grp["dparams"].get("center", [self.b.width / 2 + self.ox, self.b.height / 2 + self.oy]),
                          f"{path}.distribution.center")
            radius = num(grp["dparams"].get("radius", min(self.b.width, self.b.height) / 2 - 0.5),
                         f"{path}.distribution.radius", positive=True)
            out = []
            for i in range(n):
                th = 2 * math.pi * i / n
                sign = 1 if what == "state" else -1
                out.append(((centre[0] + sign * radius * math.cos(th), centre[1] + sign * radius * math.sin(th),
                             th - math.pi), f"{path}.distribution"))
            return out
        default = DEFAULT_STATE if what == "state" else DEFAULT_GOAL
        if what not in g:
            if grp["kind"] == "robot" or what == "state":
                self.b.warn(f"{path}.{what}", f"not given: IR-SIM's default {_fmt(default)} is used")
            value = default
        else:
            value = g[what]
        if isinstance(value, list) and not _numbers(value) and len(value) > n > 0:
            extra = len(value) - n
            self.b.warn(f"{path}.{what}", f"{len(value)} values for {n} object{'s' * (n != 1)}: the last "
                        + ("one is" if extra == 1 else f"{extra} are") + " ignored (as in IR-SIM)")
        out = []
        for v, p in spread(value, n, f"{path}.{what}"):
            if what == "goal" and isinstance(v, list) and v and isinstance(v[0], list):
                if len(v) > 1:
                    self.b.warn(p, f"{len(v)} goals in a row; a pfarena robot shuttles between one home and "
                                "one goal: the first is used")
                v, p = v[0], f"{p}[0]"
            out.append((_state(v, p), p))
        return out

    def _draw(self, grp: dict, taken: list[tuple[float, float]]) -> tuple[float, float, float]:
        """One random state of a random group, at least min_distance from ``taken``."""
        path, d = grp["path"], grp["dparams"]
        low = _vec(d.get("range_low", [self.ox + 0.5, self.oy + 0.5, -math.pi]), f"{path}.distribution.range_low")
        high = _vec(d.get("range_high", [self.ox + self.b.width - 0.5, self.oy + self.b.height - 0.5, math.pi]),
                    f"{path}.distribution.range_high")
        md = num(d.get("min_distance", 1.0), f"{path}.distribution.min_distance", minimum=0)
        for k in range(min(len(low), len(high), 3)):
            if low[k] > high[k]:
                raise FormatError(f"{path}.distribution", f"range_low[{k}] = {low[k]:g} is above range_high[{k}] = "
                                  f"{high[k]:g}")
        for _ in range(MAX_TRIES):
            x = self.rng.uniform(low[0], high[0])
            y = self.rng.uniform(low[1], high[1])
            th = self.rng.uniform(low[2], high[2]) if len(low) > 2 and len(high) > 2 else 0.0
            if all(math.hypot(x - a, y - b) >= md for a, b in taken):
                return x, y, th
        raise FormatError(f"{path}.distribution", f"could not draw {grp['number']} points at least min_distance "
                          f"{md:g} apart in the range after {MAX_TRIES} tries each")

    # ------------------------------------------------------------- obstacles

    def _obstacles(self, grp: dict) -> None:
        g, path, n = grp["g"], grp["path"], grp["number"]
        if n and g.get("unobstructed") is True:
            self.b.warn(f"{path}.unobstructed", "nothing collides with it in IR-SIM, and pfarena has no such "
                        f"obstacle: left out ({n} object{'s' * (n != 1)})")
            return
        for key in g:
            if key in ("number", "distribution", "shape", "state", "static", "unobstructed"):
                continue  # static: pfarena obstacles are static; unobstructed: False
            if key == "goal":
                self.b.warn(f"{path}.goal", "no equivalent in pfarena (obstacles do not move), ignored")
            elif key in ("behavior", "kinematics", "velocity"):
                self.b.warn(f"{path}.{key}", "no equivalent in pfarena (obstacles do not move), ignored: "
                            "the obstacle stays at its start")
            else:
                self.b.warn(f"{path}.{key}", self._why(key, OBJECT_KEYS))
        states = self._positions(grp, "state")
        taken: list[tuple[float, float]] = []
        narrow = 0  # obstacles of this group placed with less than the full gap to the others
        for k in range(n):
            src = path if n == 1 else f"{path} #{k + 1}"
            shape, spath = grp["shapes"][k]
            tier = 0
            for attempt in range(MAX_TRIES):
                while attempt >= GAP_TIERS[tier][0] * MAX_TRIES:
                    tier += 1
                st = states[k][0] if states[k] is not None else self._draw(grp, taken)
                geom = self._shape(shape, spath, st, k == 0 and attempt == 0)
                if not grp["random"] or self._obstacle_fits(geom, GAP_TIERS[tier][1] * self.passage):
                    break
                if states[k] is not None and not (isinstance(shape, dict) and shape.get("random_shape")):
                    break  # nothing to re-draw
            else:
                raise FormatError(src, f"could not place the obstacle clear of the robots and targets (by their "
                                  f"radius + {CLEARANCE_MARGIN:g}) after {MAX_TRIES} tries: the world is too "
                                  "crowded for it")
            narrow += grp["random"] and tier > 0
            taken.append((st[0], st[1]))
            kind, data = geom
            if kind == "circle":
                x, y, r = data
                self.b.add_circle(src, x, y, r)
            elif kind == "polygon":
                self.b.add_polygon(src, data)
            else:
                self.b.add_segment(src, data, self.thickness)
        if narrow:
            self.b.warn(path, f"{narrow} of its {n} random obstacles could only be placed less than "
                        f"{self.passage:g} (the largest robot's diameter + {CLEARANCE_MARGIN:g}) from another "
                        "obstacle: the range is crowded, and robots may not pass everywhere")

    def _largest_robot_radius(self, robots: list[dict]) -> float:
        """The largest disc radius any robot of these groups can get (a random radius: the top of its
        range), without drawing a random number."""
        best = 0.0
        for grp in robots:
            if not grp["number"]:
                continue
            for shape, spath in grp["shapes"]:
                nm, s = _named(shape, spath, "circle")
                if nm == "circle" and s.get("random_shape"):
                    best = max(best, _range(s.get("radius_range"), f"{spath}.radius_range", [0.1, 1.0])[1])
                elif nm == "polygon" and s.get("random_shape"):
                    best = max(best, 2.0 * _range(s.get("avg_radius_range"), f"{spath}.avg_radius_range",
                                                  [0.1, 1.0])[1])
                else:
                    best = max(best, self._robot_radius(shape, spath)[0])
        return best

    def _obstacle_fits(self, geom, gap: float) -> bool:
        """Whether a random obstacle keeps every robot placed so far and every home/goal clear by
        the robot's radius + CLEARANCE_MARGIN, and is at least ``gap`` from every other obstacle
        (not overlapping one when ``gap`` is 0)."""
        from shapely.geometry import LineString, Point, Polygon

        kind, data = geom
        if kind == "circle":
            shp, pad = Point(data[0], data[1]), data[2]
        elif kind == "polygon":
            shp, pad = Polygon(data), 0.0
        else:
            shp, pad = LineString(data), 0.5 * self.thickness
        for x, y, r in self.robot_discs:
            if shp.distance(Point(x, y)) < r + pad + CLEARANCE_MARGIN:
                return False
        for a, b, r in self.routes:
            if shp.distance(LineString([a, b]) if a != b else Point(a)) < r + pad + CLEARANCE_MARGIN:
                return False
        d = self.b.gap(shp, pad)
        return d >= gap if gap > 0.0 else d > 0.0

    def _shape(self, shape: Any, path: str, state, first: bool):
        """An obstacle's shape at ``state`` in pfarena coordinates: ("circle", (x, y, r)),
        ("polygon", points) or ("segment", points)."""
        nm, s = _named(shape, path, "circle")
        if nm not in SHAPE_KEYS:
            close = difflib.get_close_matches(str(nm), list(SHAPE_KEYS), n=1)
            raise FormatError(f"{path}.name", f"must be one of {', '.join(SHAPE_KEYS)}, got {short(nm)}"
                              + (f" (did you mean {close[0]!r}?)" if close else ""))
        if first:
            for key in s:
                if key not in SHAPE_KEYS[nm]:
                    self.b.warn(f"{path}.{key}", self._why(key, SHAPE_KEYS[nm]))
        x, y, th = state[0] - self.ox, state[1] - self.oy, state[2]
        st = (x, y, th)
        if nm == "circle":
            if s.get("random_shape"):
                lo, hi = _range(s.get("radius_range"), f"{path}.radius_range", [0.1, 1.0])
                r = self.rng.uniform(lo, hi)
            else:
                r = num(s.get("radius", 0.2), f"{path}.radius", positive=True)
            centre = _vec(s.get("center", [0, 0]), f"{path}.center")
            if s.get("wheelbase") is not None:
                centre = [centre[0] + num(s["wheelbase"], f"{path}.wheelbase") / 2, centre[1]]
            (cx, cy), = _transform([centre[:2]], st)
            return "circle", (cx, cy, r)
        if nm == "rectangle":
            ln = num(s.get("length", 1.0), f"{path}.length", positive=True)
            wd = num(s.get("width", 1.0), f"{path}.width", positive=True)
            x0 = -ln / 2 if s.get("wheelbase") is None else -(ln - num(s["wheelbase"], f"{path}.wheelbase")) / 2
            local = [(x0, -wd / 2), (x0 + ln, -wd / 2), (x0 + ln, wd / 2), (x0, wd / 2)]
            return "polygon", _transform(local, st)
        if s.get("random_shape"):
            local = random_polygon(
                self.rng, _vec(s.get("center_range", [0, 0, 10, 10]), f"{path}.center_range", 4),
                _range(s.get("avg_radius_range"), f"{path}.avg_radius_range", [0.1, 1.0]),
                _range(s.get("irregularity_range"), f"{path}.irregularity_range", [0.0, 1.0]),
                _range(s.get("spikeyness_range"), f"{path}.spikeyness_range", [0.0, 1.0]),
                _range(s.get("num_vertices_range"), f"{path}.num_vertices_range", [4, 10]))
            if s.get("is_convex") and first:
                self.b.warn(f"{path}.is_convex", "convex random shapes are not drawn: the random polygon is "
                            "star-shaped (simple, possibly concave)")
        elif "vertices" in s:
            vs = s["vertices"]
            least = 3 if nm == "polygon" else 2
            if not isinstance(vs, list) or len(vs) < least:
                raise FormatError(f"{path}.vertices", f"must be a list of at least {least} [x, y] points, "
                                  f"got {short(vs)}")
            local = [tuple(_vec(v, f"{path}.vertices[{i}]")[:2]) for i, v in enumerate(vs)]
        elif nm == "polygon":
            if first:
                self.b.warn(f"{path}.vertices", "not given: IR-SIM's default square [-1, 1] x [-1, 1] is used")
            local = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
        else:
            raise FormatError(f"{path}.vertices", "a linestring needs its vertices (or random_shape: true)")
        pts = _transform(local, st)
        if nm == "linestring":
            return "segment", pts
        from shapely.geometry import Polygon

        poly = Polygon(pts)
        if not poly.is_valid:
            self.b.warn(path, "the polygon's edges cross; IR-SIM then uses its bounding box, and so does pfarena")
            x0, y0, x1, y1 = poly.bounds
            pts = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        return "polygon", pts

    # ------------------------------------------------------------- robots

    def _robots(self, grp: dict) -> None:
        g, path, n = grp["g"], grp["path"], grp["number"]
        kin, _ = _named(g.get("kinematics"), f"{path}.kinematics")
        if n and kin is None:
            self.b.warn(f"{path}.kinematics", "not given (IR-SIM keeps such a robot still): imported as a "
                        "holonomic robot")
        elif n and kin != "omni":
            self.b.warn(f"{path}.kinematics", f"{kin!r} becomes holonomic (pfarena robots are omnidirectional "
                        "discs)")
        for key in g:
            if key in ("number", "distribution", "shape", "state", "goal", "kinematics", "vel_max",
                       "goal_threshold"):
                continue
            self.b.warn(f"{path}.{key}", self._why(key, OBJECT_KEYS))
        if n and "vel_max" in g:
            for k, (v, p) in enumerate(spread(g["vel_max"], n, f"{path}.vel_max")):
                vm = _vec(v, p, least=1)
                speed = min(abs(vm[0]), abs(vm[1])) if kin == "omni" and len(vm) > 1 else abs(vm[0])
                self.speeds.append((speed, p))
        elif n:
            self.speeds.append((DEFAULT_SPEED, f"{path}.vel_max"))
        if n and "goal_threshold" in g:
            for v, p in spread(g["goal_threshold"], n, f"{path}.goal_threshold"):
                self.thresholds.append((num(v, p, positive=True), p))
        states = self._positions(grp, "state")
        goals = self._positions(grp, "goal")
        taken_s: list[tuple[float, float]] = []
        taken_g: list[tuple[float, float]] = []
        warned_shape = False
        for k in range(n):
            src = path if n == 1 else f"{path} #{k + 1}"
            shape, spath = grp["shapes"][k]
            r, (dx, dy), note = self._robot_radius(shape, spath)
            if note and not warned_shape:
                self.b.warn(spath, note)
                warned_shape = True
            if states[k] is None:
                start = self._draw_robot(grp, taken_s, r, (dx, dy), src)
            else:
                start = states[k][0]
            c, sn = math.cos(start[2]), math.sin(start[2])
            sx, sy = start[0] - self.ox + dx * c - dy * sn, start[1] - self.oy + dx * sn + dy * c
            goal = self._draw_goal(grp, taken_g, r, (sx, sy), src) if states[k] is None else goals[k][0]
            taken_s.append(start[:2])
            taken_g.append(goal[:2])
            gx, gy = goal[0] - self.ox, goal[1] - self.oy
            num_ = len(self.b.robots) + 1
            home_id = self.b.add_place("homes", f"{src}.state" if states[k] is not None else src, sx, sy, f"h{num_}")
            goal_id = self.b.add_place("goals", f"{src}.goal" if goals[k] is not None else src, gx, gy, f"g{num_}")
            self.b.add_robot(src, sx, sy, r, 100.0, goal_id, home_id, f"r{num_}")
            self.robot_discs.append((sx, sy, r))
            self.routes.append(((sx, sy), (gx, gy), r))

    def _robot_radius(self, shape: Any, path: str) -> tuple[float, tuple[float, float], str]:
        """A robot's disc: radius, centre in the robot's frame, and a warning for a shape that is
        not a circle (the disc then covers it, centred on its bounding box, as IR-SIM's own
        bounding radius does)."""
        nm, s = _named(shape, path, "circle")
        if nm == "circle":
            if s.get("random_shape"):
                lo, hi = _range(s.get("radius_range"), f"{path}.radius_range", [0.1, 1.0])
                return self.rng.uniform(lo, hi), (0.0, 0.0), ""
            return num(s.get("radius", 0.2), f"{path}.radius", positive=True), (0.0, 0.0), ""
        if nm in ("rectangle", "polygon"):
            kind, pts = self._shape(shape, path, (0.0 + self.ox, 0.0 + self.oy, 0.0), False)
            xs, ys = [x for x, _ in pts], [y for _, y in pts]
            cx, cy = 0.5 * (min(xs) + max(xs)), 0.5 * (min(ys) + max(ys))
            r = max(math.hypot(x - cx, y - cy) for x, y in pts)
            moved = f", whose centre is ({cx:.6g}, {cy:.6g}) from its state" if (cx, cy) != (0, 0) else ""
            return r, (cx, cy), (f"a {nm} robot becomes a disc of radius {r:.6g} around the shape's centre"
                                 f"{moved} (pfarena robots are discs)")
        raise FormatError(f"{path}.name", f"a robot must be a circle, rectangle or polygon, got {short(nm)}")

    def _draw_robot(self, grp: dict, taken, r: float, centre: tuple[float, float], src: str):
        W, H = self.b.width, self.b.height
        for _ in range(MAX_TRIES):
            x, y, th = self._draw(grp, taken)
            c, s = math.cos(th), math.sin(th)
            px = x - self.ox + centre[0] * c - centre[1] * s
            py = y - self.oy + centre[0] * s + centre[1] * c
            if not (r <= px <= W - r and r <= py <= H - r):
                continue
            if self.b.clearance(px, py) < r + CLEARANCE_MARGIN:
                continue
            if any(math.hypot(px - a, py - b) < r + rb for a, b, rb in self.robot_discs):
                continue
            return x, y, th
        raise FormatError(src, f"could not place the robot clear of the obstacles and other robots after "
                          f"{MAX_TRIES} tries")

    def _draw_goal(self, grp: dict, taken, r: float, home: tuple[float, float], src: str):
        """A random goal where the robot's disc fits, clear of the obstacles by CLEARANCE_MARGIN;
        in the first draws also with the straight line from ``home`` to it clear by as much."""
        from shapely.geometry import LineString

        for attempt in range(MAX_TRIES):
            x, y, th = self._draw(grp, taken)
            px, py = x - self.ox, y - self.oy
            if r <= px <= self.b.width - r and r <= py <= self.b.height - r \
                    and self.b.clearance(px, py) >= r + CLEARANCE_MARGIN:
                if attempt >= GAP_TIERS[0][0] * MAX_TRIES or (px, py) == home \
                        or self.b.gap(LineString([home, (px, py)])) >= r + CLEARANCE_MARGIN:
                    return x, y, th
        raise FormatError(src, f"could not place the goal clear of the obstacles (by the robot's radius + "
                          f"{CLEARANCE_MARGIN:g}) after {MAX_TRIES} tries")


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v) + "]"


# ------------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------------


def to_irsim(level) -> tuple[dict, list[str]]:
    """A :class:`pfarena.level.Level` as an IR-SIM world (a dict for YAML) and the warning lines
    for what IR-SIM has no place for. Each robot is one ``omni`` robot with the ``dash``
    behaviour, starting where the level starts it and heading for its goal, at the level's speed
    (``controller.max_step / run.dt``); circles, polygons and segment walls become circles,
    polygons and linestrings (IR-SIM lines have no width). Homes, chargers, batteries and the
    field and controller parameters have no IR-SIM equivalent."""
    warnings: list[str] = []
    dt = level.run.dt
    speed = level.controller.max_step / dt
    goals = {g.id: g for g in level.goals}
    # no world.name: IR-SIM 2.12 names the world after the file and refuses a second name
    world = {"width": level.width, "height": level.height, "step_time": dt,
             "sample_time": dt * level.run.frame_every, "offset": [0, 0]}
    robots = []
    for r in level.robots:
        g = goals[r.goal]
        robots.append({"kinematics": {"name": "omni"}, "shape": {"name": "circle", "radius": r.radius},
                       "state": [r.x, r.y, 0], "goal": [g.x, g.y, 0], "vel_max": [speed, speed],
                       "goal_threshold": level.controller.arrival_radius, "behavior": {"name": "dash"}})
    obstacles = []
    thick = False
    for o in level.obstacles:
        shape = getattr(o, "shape", "circle")
        if shape == "circle":
            obstacles.append({"shape": {"name": "circle", "radius": o.radius}, "state": [o.x, o.y, 0]})
        else:
            obstacles.append({"shape": {"name": "polygon" if shape == "polygon" else "linestring",
                                        "vertices": [list(p) for p in o.points]}, "state": [0, 0, 0]})
            thick = thick or shape == "segment"
    if thick:
        warnings.append("obstacles: segment walls become IR-SIM linestrings, which have no thickness")
    homes = [h.id for h in level.homes]
    warnings.append(f"homes: IR-SIM robots have a start and a goal, not a home: {len(homes)} home"
                    f"{'s' * (len(homes) != 1)} not exported (robots start where the level starts them)")
    if level.chargers:
        warnings.append(f"chargers: IR-SIM has no batteries: {len(level.chargers)} charger"
                        f"{'s' * (len(level.chargers) != 1)} not exported")
    warnings.append("field, controller (except max_step and arrival_radius), battery, physics: no IR-SIM "
                    "equivalent, not exported")
    doc = {"world": world, "robot": robots}
    if obstacles:
        doc["obstacle"] = obstacles
    return doc, warnings


def dumps_irsim(doc: dict, source: str = "") -> str:
    """An IR-SIM world dict as YAML text (PyYAML's safe dumper), with a one-line header."""
    try:
        import yaml
    except ImportError:  # pragma: no cover - the import extra is part of the test extra
        raise missing_extra("pyyaml") from None
    head = f"# IR-SIM world written by pfarena export{f' from {source}' if source else ''}\n"
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
