"""Tiled JSON maps <-> pfarena levels.

Reading (:func:`read_tiled`): every object layer (also inside group layers) is read; an object's
kind is its ``type`` (Tiled up to 1.8, and 1.10 on) or ``class`` (Tiled 1.9), else its layer's
class or name (``robots``, ``goals``, ...), else ``obstacle`` for shapes:

==========  ===============================================================================
kind        from
==========  ===============================================================================
obstacle    ellipse (a circle; an ellipse that is not round becomes a 32-sided polygon, with a
            warning), rectangle or polygon (a polygon obstacle), polyline (a segment wall, its
            ``thickness`` property or 0.1 units wide), point with a ``radius`` property (circle).
            ``wall`` is the same kind.
robot       ellipse, rectangle or point: the centre; radius from a ``radius`` property, else half
            the shape's smaller side, else 0.2; ``battery`` (default 100), ``goal`` and ``home``
            (names of a goal and a home) properties.
home, goal, point, ellipse or rectangle: the centre.
charger
==========  ===============================================================================

Pixels become world units with the map property ``units_per_pixel``, the ``--units-per-pixel``
flag (which wins), or one world unit per tile. Tiled's y axis points down from the top-left
corner; pfarena's points up from the bottom-left, so ``y_world = H - y_px * units_per_pixel``.
An ellipse's or rectangle's ``x, y`` is its top-left corner; objects turn about that point by
``rotation`` degrees clockwise, as Tiled draws them. Level settings travel as map properties:
``name``, ``description``, ``notes.KEY`` and every parameter as ``section.key``
(``field.beta``), which :func:`to_tiled` writes and pfarena's loader checks.

Writing (:func:`to_tiled`): one object layer per kind, circles as ellipses, polygons, segments as
polylines with a ``thickness`` property, places as points; the world size and the scale are map
properties (``world_width``, ``world_height``, ``units_per_pixel``), so a map exported and read
back is the same level.
"""

from __future__ import annotations

import difflib
import json
import math
from typing import Any

from .common import DEFAULT_THICKNESS, FormatError, ImportResult, LevelBuilder, need_shapely, num, q, short

KINDS = ("obstacle", "robot", "home", "goal", "charger")
ALIASES = {"wall": "obstacle", "obstacles": "obstacle", "walls": "obstacle", "robots": "robot", "homes": "home",
           "goals": "goal", "chargers": "charger"}
#: The properties each kind reads.
OBJECT_PROPS = {"obstacle": ("thickness", "radius"), "robot": ("radius", "battery", "goal", "home"),
                "home": (), "goal": (), "charger": ()}
MAP_PROPS = ("units_per_pixel", "world_width", "world_height", "name", "description", "$schema")
DEFAULT_ROBOT_RADIUS = 0.2
ELLIPSE_SIDES = 32


def _props(value: Any, path: str) -> dict[str, tuple[Any, str]]:
    """Tiled custom properties -> ``{name: (value, path)}``: the array form (Tiled 1.2 on) or the
    older ``{name: value}`` object."""
    if value is None:
        return {}
    if isinstance(value, dict):
        return {str(k): (v, f"{path}.{k}") for k, v in value.items()}
    if not isinstance(value, list):
        raise FormatError(path, f"must be an array of {{name, type, value}} objects, got {short(value)}")
    out = {}
    for i, p in enumerate(value):
        if not isinstance(p, dict) or not isinstance(p.get("name"), str) or "value" not in p:
            raise FormatError(f"{path}[{i}]", "must be a {name, type, value} object")
        if p["name"] in out:
            raise FormatError(f"{path}[{i}]", f"property {p['name']!r} given twice")
        out[p["name"]] = (p["value"], f"{path}[{i}].value")
    return out


def _kind_of(text: Any) -> str | None:
    if not isinstance(text, str) or not text.strip():
        return None
    t = text.strip().lower()
    return t if t in KINDS else ALIASES.get(t, "?" + text)


def read_tiled(data: bytes, *, name: str = "imported", units_per_pixel: float | None = None,
               thickness: float | None = None, validate: bool = True) -> ImportResult:
    """Convert a Tiled JSON map (bytes) to a pfarena level dict; see the module docstring.
    ``validate=False`` skips the final check by pfarena's loader."""
    need_shapely()
    from ..level import LevelError, parse_json_text

    try:
        doc = parse_json_text(data)
    except LevelError as e:
        raise FormatError(e.path, e.message) from None
    if not isinstance(doc, dict) or "layers" not in doc:
        raise FormatError("", "not a Tiled JSON map (no 'layers'); a tileset or template cannot be imported")
    if doc.get("type", "map") != "map":
        raise FormatError("type", f"must be 'map', got {short(doc.get('type'))}")
    if doc.get("orientation", "orthogonal") != "orthogonal":
        raise FormatError("orientation", f"only orthogonal maps can be imported, got {short(doc.get('orientation'))}")
    if doc.get("infinite"):
        raise FormatError("infinite", "an infinite map has no size: turn 'Infinite' off in Tiled's map "
                          "properties and import again")
    cols = num(doc.get("width"), "width", positive=True)
    rows = num(doc.get("height"), "height", positive=True)
    tw = num(doc.get("tilewidth"), "tilewidth", positive=True)
    th = num(doc.get("tileheight"), "tileheight", positive=True)
    mprops = _props(doc.get("properties"), "properties")
    if units_per_pixel is not None:
        s = units_per_pixel
        if not (isinstance(s, (int, float)) and math.isfinite(s) and s > 0):
            raise FormatError("--units-per-pixel", f"must be a number > 0, got {s!r}")
        s = float(s)
    elif "units_per_pixel" in mprops:
        s = num(mprops["units_per_pixel"][0], mprops["units_per_pixel"][1], positive=True)
    elif tw == th:
        s = 1.0 / tw
    else:
        raise FormatError("tilewidth", f"tiles are {tw:g} x {th:g} pixels, not square: give the scale as a map "
                          "property units_per_pixel or with --units-per-pixel")
    W = num(mprops["world_width"][0], mprops["world_width"][1], positive=True) if "world_width" in mprops \
        else cols * tw * s
    H = num(mprops["world_height"][0], mprops["world_height"][1], positive=True) if "world_height" in mprops \
        else rows * th * s
    default_thickness = DEFAULT_THICKNESS if thickness is None else thickness
    b = LevelBuilder("tiled", W, H)
    sections, notes, title, description = _map_settings(mprops, b)

    objects: list[tuple[dict, str, str | None, float, float]] = []  # object, path, layer kind, offset x, y
    _collect(doc["layers"], "layers", None, 0.0, 0.0, objects, b)
    # Names first, so that generated ids never take a name that a later object asks for.
    for obj, path, _, _, _ in objects:
        nm = obj.get("name")
        if isinstance(nm, str) and nm:
            b.reserve(nm)
    named = {}
    for obj, path, _, _, _ in objects:
        nm = obj.get("name")
        if isinstance(nm, str) and nm:
            named.setdefault(nm, path)

    pending_robots = []
    place_ids: dict[str, dict[str, str]] = {"home": {}, "goal": {}}
    for obj, path, layer_kind, ox, oy in objects:
        kind = _kind_of(obj.get("type")) or _kind_of(obj.get("class")) or layer_kind
        geom = _geometry(obj, path, b)
        if geom is None:
            continue
        if kind is None:
            kind = "obstacle" if geom[0] != "point" else None
            if kind is None:
                b.warn(path, "a point with no type (robot, home, goal, charger or obstacle), ignored")
                continue
        if kind.startswith("?"):
            close = difflib.get_close_matches(kind[1:].lower(), KINDS, n=1)
            b.warn(path, f"type {kind[1:]!r} is not a pfarena kind (robot, home, goal, charger, obstacle)"
                   + (f" (did you mean {close[0]!r}?)" if close else "") + ", ignored")
            continue
        props = _props(obj.get("properties"), f"{path}.properties")
        for key in props:
            if key not in OBJECT_PROPS[kind]:
                b.warn(props[key][1].rsplit(".value", 1)[0], f"property {key!r} has no meaning for a {kind}, ignored")
        nm = obj.get("name") if isinstance(obj.get("name"), str) and obj.get("name") else None
        if nm is not None and named.get(nm) != path:
            b.warn(f"{path}.name", f"name {nm!r} is already used by {named[nm]}: a new id is given")
            nm = None
        world = _to_world(geom, s, H, ox, oy)
        if kind == "obstacle":
            _obstacle(b, path, world, props, nm, default_thickness)
        elif kind == "robot":
            pending_robots.append((path, world, props, nm))
        else:
            if world[0] not in ("point", "circle", "rect", "ellipse"):
                raise FormatError(path, f"a {kind} must be a point, ellipse or rectangle, not a {world[0]}")
            cx, cy = world[1][0], world[1][1]
            pid = b.add_place(kind + "s", path, cx, cy, nm)
            if kind in place_ids and nm is not None:
                place_ids[kind][nm] = pid
    for path, world, props, nm in pending_robots:
        _robot(b, path, world, props, nm, place_ids)

    level = b.level(title or name, description, sections, notes)
    if validate:
        if not b.robots:
            raise FormatError("layers", "the map has no robot (an object of type 'robot')")
        b.validate(level)
    return ImportResult(level, b.warnings, b.summary())


def _map_settings(mprops: dict, b: LevelBuilder):
    from ..level import PARAM_INDEX

    sections: dict[str, dict] = {}
    notes: dict[str, str] = {}
    notes_schema = [None]  # the level's "$schema", kept through a round trip
    title = description = None
    for key, (value, path) in mprops.items():
        if key in ("units_per_pixel", "world_width", "world_height"):
            continue
        if key in ("name", "description", "$schema"):
            if not isinstance(value, str):
                raise FormatError(path, f"must be a string, got {short(value)}")
            if key == "$schema":
                notes_schema[0] = value
            else:
                title, description = (value, description) if key == "name" else (title, value)
        elif key.startswith("notes."):
            if not isinstance(value, str):
                raise FormatError(path, f"must be a string, got {short(value)}")
            notes[key[len("notes."):]] = value
        elif key in PARAM_INDEX:
            sec, k = key.split(".", 1)
            sections.setdefault(sec, {})[k] = value
            b.param_sources[key] = path
        else:
            close = difflib.get_close_matches(key, list(PARAM_INDEX) + list(MAP_PROPS), n=1)
            b.warn(path.rsplit(".value", 1)[0], f"map property {key!r} has no meaning for pfarena"
                   + (f" (did you mean {close[0]!r}?)" if close else "") + ", ignored")
    if notes_schema[0] is not None:
        sections["$schema"] = notes_schema[0]
    return sections, notes, title, description or ""


def _collect(layers: Any, path: str, kind: str | None, ox: float, oy: float, out: list, b: LevelBuilder) -> None:
    if not isinstance(layers, list):
        raise FormatError(path, f"must be an array of layers, got {short(layers)}")
    for i, layer in enumerate(layers):
        lp = f"{path}[{i}]"
        if not isinstance(layer, dict):
            raise FormatError(lp, "must be a layer object")
        lkind = _kind_of(layer.get("class")) or _kind_of(layer.get("name"))
        lkind = lkind if lkind and not lkind.startswith("?") else kind
        lox = ox + num(layer.get("offsetx", 0), f"{lp}.offsetx")
        loy = oy + num(layer.get("offsety", 0), f"{lp}.offsety")
        t = layer.get("type")
        if t == "group":
            _collect(layer.get("layers", []), f"{lp}.layers", lkind, lox, loy, out, b)
        elif t == "objectgroup":
            objs = layer.get("objects", [])
            if not isinstance(objs, list):
                raise FormatError(f"{lp}.objects", f"must be an array, got {short(objs)}")
            for k, obj in enumerate(objs):
                if not isinstance(obj, dict):
                    raise FormatError(f"{lp}.objects[{k}]", "must be an object")
                out.append((obj, f"{lp}.objects[{k}]", lkind, lox, loy))
        elif t in ("tilelayer", "imagelayer"):
            b.warn(lp, f"{t} {layer.get('name', '')!r}: only object layers are imported, ignored")
        else:
            raise FormatError(f"{lp}.type", f"unknown layer type {short(t)}")


def _geometry(obj: dict, path: str, b: LevelBuilder):
    """An object's shape in pixels, Tiled's frame (y down), rotation applied:
    ("point", (x, y)), ("ellipse", (cx, cy, w, h, points)), ("rect", (cx, cy, w, h, corners)),
    ("polygon", points) or ("polyline", points); None (with a warning) for tiles and text."""
    for key in ("gid", "text", "template"):
        if key in obj:
            what = {"gid": "a tile object", "text": "a text object", "template": "a template instance "
                    "(detach it in Tiled, or export with --detach-templates)"}[key]
            b.warn(path, f"{what} has no equivalent in pfarena, ignored")
            return None
    x, y = num(obj.get("x", 0), f"{path}.x"), num(obj.get("y", 0), f"{path}.y")
    rot = math.radians(num(obj.get("rotation", 0), f"{path}.rotation"))
    c, s = math.cos(rot), math.sin(rot)

    def turn(dx: float, dy: float) -> tuple[float, float]:  # clockwise on screen, about (x, y)
        return x + dx * c - dy * s, y + dx * s + dy * c

    if obj.get("point"):
        return "point", (x, y)
    for key in ("polygon", "polyline"):
        if key in obj:
            pts = obj[key]
            least = 3 if key == "polygon" else 2
            if not isinstance(pts, list) or len(pts) < least:
                raise FormatError(f"{path}.{key}", f"must be an array of at least {least} {{x, y}} points")
            out = []
            for i, p in enumerate(pts):
                if not isinstance(p, dict):
                    raise FormatError(f"{path}.{key}[{i}]", "must be an {x, y} object")
                out.append(turn(num(p.get("x"), f"{path}.{key}[{i}].x"), num(p.get("y"), f"{path}.{key}[{i}].y")))
            return key, out
    w = num(obj.get("width", 0), f"{path}.width", minimum=0)
    h = num(obj.get("height", 0), f"{path}.height", minimum=0)
    centre = turn(w / 2, h / 2)
    if obj.get("ellipse"):
        if w <= 0 or h <= 0:
            raise FormatError(path, f"an ellipse needs a width and a height > 0, got {w:g} x {h:g}")
        ring = [turn(w / 2 + w / 2 * math.cos(t), h / 2 + h / 2 * math.sin(t))
                for t in (2 * math.pi * k / ELLIPSE_SIDES for k in range(ELLIPSE_SIDES))]
        return "ellipse", (centre[0], centre[1], w, h, ring)
    corners = [turn(0, 0), turn(w, 0), turn(w, h), turn(0, h)]
    return "rect", (centre[0], centre[1], w, h, corners)


def _to_world(geom, s: float, H: float, ox: float, oy: float):
    """Pixels (y down) -> world units (y up); lengths scaled by ``s``. Polygons keep their order,
    which flips their orientation (either is valid)."""
    def p(pt):
        return (pt[0] + ox) * s, H - (pt[1] + oy) * s

    kind, d = geom
    if kind == "point":
        return "point", p(d)
    if kind in ("polygon", "polyline"):
        return kind, [p(v) for v in d]
    cx, cy = p((d[0], d[1]))
    return kind, (cx, cy, d[2] * s, d[3] * s, [p(v) for v in d[4]])


def _obstacle(b: LevelBuilder, path: str, world, props: dict, nm: str | None, default_thickness: float) -> None:
    kind, d = world
    if kind == "point":
        if "radius" not in props:
            raise FormatError(path, "a point obstacle needs a radius property (world units)")
        b.add_circle(path, d[0], d[1], num(props["radius"][0], props["radius"][1], positive=True), nm)
    elif kind == "ellipse":
        cx, cy, w, h, ring = d
        if abs(w - h) <= 1e-9 * max(w, h):
            b.add_circle(path, cx, cy, w / 2, nm)
        else:
            b.warn(path, f"an ellipse {w:g} x {h:g} units is not a circle: it becomes a {ELLIPSE_SIDES}-sided polygon")
            b.add_polygon(path, ring, nm)
    elif kind == "rect":
        if d[2] <= 0 or d[3] <= 0:
            raise FormatError(path, f"a rectangle obstacle needs a width and a height > 0, got {d[2]:g} x {d[3]:g}")
        b.add_polygon(path, d[4], nm)
    elif kind == "polygon":
        from shapely.geometry import Polygon

        if not Polygon(d).is_valid:
            raise FormatError(f"{path}.polygon", "the polygon's edges cross (it must be simple)")
        b.add_polygon(path, d, nm)
    else:
        t = num(props["thickness"][0], props["thickness"][1], positive=True) if "thickness" in props \
            else default_thickness
        b.add_segment(path, d, t, nm)


def _robot(b: LevelBuilder, path: str, world, props: dict, nm: str | None, place_ids: dict) -> None:
    kind, d = world
    if kind not in ("point", "ellipse", "rect"):
        raise FormatError(path, f"a robot must be a point, ellipse or rectangle, not a {kind}")
    x, y = d[0], d[1]
    if "radius" in props:
        r = num(props["radius"][0], props["radius"][1], positive=True)
    elif kind == "point":
        r = DEFAULT_ROBOT_RADIUS
    else:
        r = min(d[2], d[3]) / 2
        if r <= 0:
            raise FormatError(path, "a robot drawn as a shape needs a width and a height > 0")
        if abs(d[2] - d[3]) > 1e-9 * max(d[2], d[3]):
            b.warn(path, f"a {d[2]:g} x {d[3]:g} robot becomes a disc of radius {r:g} (half its smaller side)")
    battery = num(props["battery"][0], props["battery"][1]) if "battery" in props else 100.0
    refs = {}
    for kind_ in ("goal", "home"):
        if kind_ in props:
            value, p = props[kind_]
            if not isinstance(value, str) or value not in place_ids[kind_]:
                known = sorted(place_ids[kind_])
                close = difflib.get_close_matches(str(value), known, n=1)
                raise FormatError(p, f"no {kind_} is named {short(value)}"
                                  + (f" (did you mean {close[0]!r}?)" if close else
                                     f" (named {kind_}s: {', '.join(known) or 'none'})"))
            refs[kind_] = place_ids[kind_][value]
    first = {k: b.places[k + "s"][0]["id"] for k in ("goal", "home") if b.places[k + "s"]}
    for kind_ in ("goal", "home"):
        if kind_ not in refs and kind_ in first:
            if len(b.places[kind_ + "s"]) > 1:
                b.warn(path, f"no {kind_} property and the map has {len(b.places[kind_ + 's'])} {kind_}s: the "
                       f"first, {first[kind_]!r}, is used")
            refs[kind_] = first[kind_]
    b.add_robot(path, x, y, r, battery, refs.get("goal"), refs.get("home"), nm)


# ------------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------------


def _prop(name: str, value: Any) -> dict:
    if isinstance(value, bool):
        t = "bool"
    elif isinstance(value, int):
        t = "int"
    elif isinstance(value, float):
        t = "float"
    else:
        t, value = "string", str(value)
    return {"name": name, "type": t, "value": value}


def to_tiled(level, pixels_per_unit: int = 32) -> dict:
    """A Tiled JSON map (orthogonal, one tile per world unit, ``pixels_per_unit`` pixels a tile)
    that :func:`read_tiled` turns back into the same level. Parameters that differ from their
    defaults, the name, the description and the notes are map properties."""
    from ..level import PARAMS

    if isinstance(pixels_per_unit, bool) or not isinstance(pixels_per_unit, int) or not 1 <= pixels_per_unit <= 4096:
        raise FormatError("--pixels-per-unit", f"must be a whole number in [1, 4096], got {pixels_per_unit!r}")
    k = pixels_per_unit
    H = level.height

    def px(x: float, y: float) -> tuple[float, float]:
        return _num_out(x * k), _num_out((H - y) * k)

    next_id = 1

    def obj(name: str, kind: str, x: float, y: float, **extra) -> dict:
        nonlocal next_id
        o = {"id": next_id, "name": name, "type": kind, "x": x, "y": y, "width": extra.pop("width", 0),
             "height": extra.pop("height", 0), "rotation": 0, "visible": True}
        o.update(extra)
        next_id += 1
        return o

    def disc(name: str, kind: str, cx: float, cy: float, r: float, props=None) -> dict:
        x, y = px(cx - r, cy + r)
        extra = {"width": _num_out(2 * r * k), "height": _num_out(2 * r * k), "ellipse": True}
        if props:
            extra["properties"] = props
        return obj(name, kind, x, y, **extra)

    obstacles = []
    for o in level.obstacles:
        shape = getattr(o, "shape", "circle")
        if shape == "circle":
            obstacles.append(disc(o.id, "obstacle", o.x, o.y, o.radius))
            continue
        pts = [px(a, b_) for a, b_ in o.points]
        x0, y0 = pts[0]
        rel = [{"x": _num_out(a - x0), "y": _num_out(b_ - y0)} for a, b_ in pts]
        if shape == "polygon":
            obstacles.append(obj(o.id, "obstacle", x0, y0, polygon=rel))
        else:
            obstacles.append(obj(o.id, "obstacle", x0, y0, polyline=rel,
                                 properties=[_prop("thickness", float(o.thickness))]))
    robots = [disc(r.id, "robot", r.x, r.y, r.radius,
                   [_prop("battery", float(r.battery)), _prop("goal", r.goal), _prop("home", r.home)])
              for r in level.robots]
    places = {kind: [obj(p.id, kind[:-1], *px(p.x, p.y), point=True) for p in getattr(level, kind)]
              for kind in ("homes", "goals", "chargers")}
    layers = []
    for lid, (lname, objs) in enumerate((("obstacles", obstacles), ("robots", robots), ("homes", places["homes"]),
                                         ("goals", places["goals"]), ("chargers", places["chargers"])), start=1):
        layers.append({"id": lid, "name": lname, "type": "objectgroup", "draworder": "topdown", "opacity": 1,
                       "visible": True, "x": 0, "y": 0, "objects": objs})
    props = [_prop("units_per_pixel", 1.0 / k), _prop("world_width", float(level.width)),
             _prop("world_height", float(level.height)), _prop("name", level.name)]
    if level.description:
        props.append(_prop("description", level.description))
    if level.schema:
        props.append(_prop("$schema", level.schema))
    for p in PARAMS:
        value = getattr(getattr(level, p.section), p.key)
        if value != p.default:
            props.append(_prop(f"{p.section}.{p.key}", value))
    for key, text in level.notes.items():
        props.append(_prop(f"notes.{key}", text))
    return {
        "compressionlevel": -1, "height": max(1, math.ceil(level.height - 1e-9)), "infinite": False,
        "layers": layers, "nextlayerid": len(layers) + 1, "nextobjectid": next_id, "orientation": "orthogonal",
        "properties": props, "renderorder": "right-down", "tiledversion": "1.8.2", "tileheight": k,
        "tilesets": [], "tilewidth": k, "type": "map", "version": "1.8",
        "width": max(1, math.ceil(level.width - 1e-9)),
    }


def _num_out(v: float) -> float | int:
    """Pixels as JSON numbers: whole values as ints (as Tiled writes them), others rounded."""
    v = q(v)
    return int(v) if v == int(v) and abs(v) < 2**53 else v


def dumps_tiled(doc: dict) -> str:
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"
