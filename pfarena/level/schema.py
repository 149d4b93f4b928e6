"""The level format's JSON Schema (generated from the parameter table and the entity fields) and
the docs' generated tables (``python -m pfarena.level`` rewrites both)."""

from __future__ import annotations

import json
import os
from typing import Any

from .dumping import params_table
from .limits import (
    FORMAT,
    MAX_ENTITIES,
    MAX_ID_CHARS,
    MAX_NOTES,
    MAX_POINTS,
    MAX_TEXT_CHARS,
    MAX_WORLD,
    MIN_RADIUS,
    MIN_WORLD,
    VERSION,
)
from .params import PARAMS, SECTIONS, Param
from .validation import ENTITY_FIELDS, LISTS, MAX_CHARGER_SLOTS, TOP_OPTIONAL, TOP_REQUIRED

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
#: Where the generated schema is shipped (package data) and committed.
SCHEMA_PATH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data",
                           "level.schema.json")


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
    """The level format v1 as a JSON Schema (draft 2020-12), generated from :data:`~pfarena.level.PARAMS` and the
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
