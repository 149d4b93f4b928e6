"""Level format v1: frozen dataclasses, strict JSON loading, validation and dumping.

This package parses at the edge and nothing past it re-checks: every value that reaches the
simulator (and through it pymunk) has been checked here, so a bad file fails with a one-line
:class:`LevelError` whose message starts with the JSON path of the bad field::

    robots[2].radius: must be > 0, got -1

The parameter sections (``field``, ``controller``, ``battery``, ``physics``, ``run``) are
declared once in :data:`PARAMS`; the loader, :func:`params_table` (which generates
``docs/level-format.md``) and the sweep overrides all read that one table.

One module per concept, all re-exported here (``from pfarena.level import X`` is the API):

* :mod:`~pfarena.level.limits` -- format name and version, hard limits, :class:`LevelError`;
* :mod:`~pfarena.level.params` -- the parameter table and the frozen section classes;
* :mod:`~pfarena.level.model` -- the dataclasses :class:`Level`, :class:`Robot`, :class:`Obstacle`, ...;
* :mod:`~pfarena.level.reading` -- strict JSON text parsing and the capped file reader;
* :mod:`~pfarena.level.validation` -- JSON document -> :class:`Level` (:func:`load_level`,
  :func:`parse_level`, :func:`validate_level`);
* :mod:`~pfarena.level.dumping` -- overrides, dumping and saving, the docs' parameter tables;
* :mod:`~pfarena.level.schema` -- the JSON Schema and the generated doc tables.

Only numpy-free standard library code lives here, so loading a level is cheap.
"""

from __future__ import annotations

from .dumping import (  # noqa: F401
    apply_overrides,
    check_param,
    dumps_level,
    param_range,
    params_table,
    save_level,
)
from .limits import (  # noqa: F401
    FORMAT,
    MAX_ENTITIES,
    MAX_FILE_BYTES,
    MAX_ID_CHARS,
    MAX_NESTING,
    MAX_NOTES,
    MAX_POINTS,
    MAX_STALL_HISTORY,
    MAX_STEPS,
    MAX_SUBSTEPS,
    MAX_TEXT_CHARS,
    MAX_WORLD,
    MIN_RADIUS,
    MIN_WORLD,
    OBSTACLE_SHAPES,
    ROOT,
    SUBSTEP_TRAVEL,
    VERSION,
    LevelError,
)
from .model import (  # noqa: F401
    Charger,
    Level,
    Obstacle,
    Place,
    Robot,
)
from .params import (  # noqa: F401
    PAPER_LITERAL,
    PARAM_INDEX,
    PARAMS,
    SECTIONS,
    BatteryParams,
    ControllerParams,
    FieldParams,
    Param,
    PhysicsParams,
    RunParams,
)
from .reading import (  # noqa: F401
    MAX_INT_DIGITS,
    _depth,
    _scan,
    join_path,
    parse_json_text,
    read_file_capped,
)
from .schema import (  # noqa: F401
    DOC_END,
    DOC_MARK,
    SCHEMA_DIALECT,
    SCHEMA_PATH,
    json_schema,
    render_doc,
    schema_text,
)
from .validation import (  # noqa: F401
    ENTITY_FIELDS,
    LISTS,
    MAX_CHARGER_SLOTS,
    TOP_OPTIONAL,
    TOP_REQUIRED,
    _check_geometry,
    load_level,
    parse_level,
    validate_file,
    validate_level,
)

__all__ = [
    # the modules
    "limits", "params", "model", "reading", "validation", "dumping", "schema",
    # the API
    "FORMAT",
    "VERSION",
    "MAX_FILE_BYTES",
    "MAX_ENTITIES",
    "MAX_NESTING",
    "MAX_WORLD",
    "MIN_WORLD",
    "MIN_RADIUS",
    "MAX_STEPS",
    "MAX_ID_CHARS",
    "MAX_TEXT_CHARS",
    "MAX_NOTES",
    "MAX_SUBSTEPS",
    "SUBSTEP_TRAVEL",
    "OBSTACLE_SHAPES",
    "MAX_POINTS",
    "MAX_STALL_HISTORY",
    "ROOT",
    "LevelError",
    "Param",
    "PARAMS",
    "SECTIONS",
    "PAPER_LITERAL",
    "PARAM_INDEX",
    "FieldParams",
    "ControllerParams",
    "BatteryParams",
    "PhysicsParams",
    "RunParams",
    "Place",
    "Charger",
    "Obstacle",
    "Robot",
    "Level",
    "MAX_INT_DIGITS",
    "join_path",
    "parse_json_text",
    "read_file_capped",
    "load_level",
    "validate_file",
    "TOP_REQUIRED",
    "TOP_OPTIONAL",
    "LISTS",
    "ENTITY_FIELDS",
    "MAX_CHARGER_SLOTS",
    "parse_level",
    "validate_level",
    "apply_overrides",
    "check_param",
    "dumps_level",
    "save_level",
    "param_range",
    "params_table",
    "SCHEMA_DIALECT",
    "SCHEMA_PATH",
    "json_schema",
    "schema_text",
    "DOC_MARK",
    "DOC_END",
    "render_doc",
]
