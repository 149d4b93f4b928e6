"""``pfarena level new|add|set|rm|render|random``: author levels from scripts, without a display.

* ``new FILE --size W H`` writes an empty draft (no robot, home or goal yet);
* ``add FILE KIND --at X Y [--radius R] [--id ID] [--battery B] [--goal G] [--home H]`` adds an
  obstacle, robot, home, goal or charger;
* ``set FILE ID [--at X Y] [--radius R] [--battery B] [--goal G] [--home H] [--id NEW]`` moves an
  item or changes its fields; ``set FILE SECTION.KEY VALUE`` sets a parameter (``field.beta 3``),
  checked by the loader;
* ``rm FILE ID`` removes an item;
* ``render FILE --png OUT.png`` draws the level's first frame with the renderer of ``play``;
* ``random FILE --robots N --obstacles M --seed S [--size W H]`` writes a valid random level
  (:func:`pfarena.generate.random_level`).

Every write is atomic (temporary sibling, fsync, ``os.replace``). ``new``/``add``/``rm`` may
write a draft that is still *incomplete* (it lacks a robot, home or goal: say so on stdout), but
never one with any other problem: that is refused with the loader's message, exit 2, and the
file is left as it was. Existing files are replaced by ``new``/``random`` only with ``--overwrite``.
"""

from __future__ import annotations

import argparse
import math

from ..level import PARAM_INDEX
from .common import UsageError, check_extension, load, nonneg_int, refuse_existing


def _float(text: str) -> float:
    """argparse type: a finite number (ArgumentTypeError keeps our message in argparse's line)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def _positive(text: str) -> float:
    v = _float(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def register(sub) -> None:
    p = sub.add_parser("level", help="create and edit level files from the command line",
                       description="Create and edit level files from the command line (no display needed).")
    lsub = p.add_subparsers(dest="level_command", metavar="ACTION")
    lsub.required = True

    q = lsub.add_parser("new", help="write an empty level of a given world size")
    q.add_argument("file", help="level JSON file to create")
    q.add_argument("--size", nargs=2, type=_positive, metavar=("W", "H"), default=(20.0, 20.0),
                   help="world width and height in world units (default 20 20)")
    q.add_argument("--name", help="level name (default: untitled)")
    q.add_argument("--overwrite", action="store_true", help="replace an existing file")
    q.set_defaults(func=run_new)

    q = lsub.add_parser("add", help="add an obstacle (circle, polygon or wall), robot, home, goal or charger",
                        description="Add an item. A circle obstacle, robot or place goes --at X Y; a polygon "
                                    "obstacle or a wall takes --points X1 Y1 X2 Y2 ... (a wall also --thickness).")
    q.add_argument("file", help="level JSON file to edit")
    q.add_argument("kind", choices=("obstacle", "polygon", "wall", "robot", "home", "goal", "charger"),
                   help="obstacle: a circle; polygon: a polygon obstacle; wall: a segment wall (polyline)")
    q.add_argument("--at", nargs=2, type=_float, metavar=("X", "Y"), help="position, world units")
    q.add_argument("--points", nargs="+", type=_float, metavar="X Y",
                   help="polygon corners or wall points, world units: X1 Y1 X2 Y2 ...")
    q.add_argument("--thickness", type=_positive, help="wall width, world units (default 0.2)")
    q.add_argument("--radius", type=_positive, help="radius, world units (obstacle default 1, robot 0.2)")
    q.add_argument("--id", dest="item_id", help="item id (default: next free, e.g. r6)")
    q.add_argument("--battery", type=_positive, help="robot battery, percent in (0, 100] (default 100)")
    q.add_argument("--goal", help="id of the goal this robot serves (default: the first goal)")
    q.add_argument("--home", help="id of the home this robot returns to (default: the first home)")
    q.set_defaults(func=run_add)

    q = lsub.add_parser("set", help="set a parameter (field.beta 3), or move an item / change its fields",
                        description="Set a parameter: `pfarena level set FILE SECTION.KEY VALUE`, e.g. "
                        "`field.beta 3` (keys and ranges as in docs/level-format.md; `default` puts back the "
                        "default value). Or change an item: `pfarena level set FILE ID --at X Y ...`.")
    q.add_argument("file", help="level JSON file to edit")
    q.add_argument("item_id", metavar="ID|SECTION.KEY", help="id of the item to change, or a parameter key")
    q.add_argument("value", nargs="?", metavar="VALUE", help="the parameter's new value (with SECTION.KEY)")
    q.add_argument("--at", nargs=2, type=_float, metavar=("X", "Y"), help="new position, world units")
    q.add_argument("--radius", type=_positive, help="new radius (obstacles and robots)")
    q.add_argument("--battery", type=_positive, help="new battery, percent (robots)")
    q.add_argument("--goal", help="goal id this robot serves ('' for the first goal)")
    q.add_argument("--home", help="home id this robot returns to ('' for the first home)")
    q.add_argument("--id", dest="new_id", help="rename the item (robots' references follow)")
    for name, what in (("capacity", "charging slots (chargers; '' for no limit)"),
                       ("rate", "charging rate, percent/s (chargers; '' for the battery section's rule)"),
                       ("battery-capacity", "battery size relative to the standard battery (robots; '' for 1)"),
                       ("drain-per-unit", "this robot's drain, percent/unit ('' for the level's)"),
                       ("drain-per-second", "this robot's drain, percent/s ('' for the level's)"),
                       ("drain-idle", "this robot's drain while queued, percent/s ('' for the level's)")):
        q.add_argument(f"--{name}", dest=name.replace("-", "_"), metavar="V", help=what)
    q.set_defaults(func=run_set)

    q = lsub.add_parser("rm", help="remove an item by id")
    q.add_argument("file", help="level JSON file to edit")
    q.add_argument("item_id", metavar="ID", help="id of the item to remove")
    q.set_defaults(func=run_rm)

    q = lsub.add_parser("render", help="draw a preview PNG (the first frame, as play draws it)")
    q.add_argument("file", help="level JSON file")
    q.add_argument("--png", required=True, metavar="OUT.png", help="output image")
    q.add_argument("--scale", type=_positive, default=40.0, metavar="PX_PER_UNIT",
                   help="pixels per world unit (default 40)")
    q.add_argument("--overwrite", action="store_true", help="replace an existing image")
    q.set_defaults(func=run_render)

    q = lsub.add_parser("random", help="write a valid random level (no overlaps, reachable targets)")
    q.add_argument("file", help="level JSON file to create")
    q.add_argument("--robots", type=nonneg_int, required=True, metavar="N", help="number of robots (required)")
    q.add_argument("--obstacles", type=nonneg_int, default=0, metavar="M", help="number of circular obstacles (default 0)")
    q.add_argument("--seed", type=nonneg_int, default=0, metavar="S",
                   help="seed of the layout generator: the same seed gives the same level (default 0)")
    q.add_argument("--size", nargs=2, type=_positive, metavar=("W", "H"),
                   help="world size (default: chosen from the counts, at least 20 x 20)")
    q.add_argument("--overwrite", action="store_true", help="replace an existing file")
    q.set_defaults(func=run_random)


def _open_draft(path: str) -> dict:
    from ..editing import load_draft

    return load(path, load_draft, f" (create it with `pfarena level new {path}`)")


def _write(data: dict, path: str) -> str:
    """Write a draft; returns a note for stdout about what is still missing (or "")."""
    from ..editing import save_draft, validate
    from ..level import LevelError

    try:
        save_draft(data, path)
    except LevelError as e:
        e.file = path
        raise
    v = validate(data)
    return "" if v.ok else f" (not playable yet: {v.message})"


def _edit(args, op, *a, **kw):
    from ..editing import EditError

    data = _open_draft(args.file)
    try:
        result = op(data, *a, **kw)
    except EditError as e:
        raise UsageError(f"{args.file}: {e}") from None
    new, value = result if isinstance(result, tuple) else (result, None)
    return new, value


def run_new(args) -> int:
    from ..editing import EditError, new_level

    check_extension("level new", args.file, (".json",), "a level (JSON)")
    refuse_existing(args.file, args.overwrite)
    try:
        data = new_level(args.size[0], args.size[1], args.name or "untitled")
    except EditError as e:
        raise UsageError(str(e)) from None
    note = _write(data, args.file)
    print(f"{args.file}: new {args.size[0]:g} x {args.size[1]:g} level{note}")
    return 0


def run_add(args) -> int:
    from ..editing import add_item, add_shape

    if args.kind in ("polygon", "wall"):
        if args.at is not None or args.radius is not None:
            raise UsageError(f"level add {args.kind}: give --points X1 Y1 X2 Y2 ..., not --at or --radius")
        if not args.points or len(args.points) % 2:
            raise UsageError(f"level add {args.kind}: --points needs pairs X Y, got {len(args.points or [])} numbers")
        pts = list(zip(args.points[::2], args.points[1::2]))
        shape = "polygon" if args.kind == "polygon" else "segment"
        new, item_id = _edit(args, add_shape, shape, pts, thickness=args.thickness, item_id=args.item_id)
        note = _write(new, args.file)
        print(f"{args.file}: added {args.kind} {item_id} through {len(pts)} points{note}")
        return 0
    if args.at is None:
        raise UsageError(f"level add {args.kind}: --at X Y is required")
    if args.points is not None or args.thickness is not None:
        raise UsageError(f"level add {args.kind}: --points and --thickness are for polygons and walls")
    new, item_id = _edit(args, add_item, args.kind, args.at[0], args.at[1], item_id=args.item_id,
                         radius=args.radius, battery=args.battery, goal=args.goal, home=args.home)
    note = _write(new, args.file)
    print(f"{args.file}: added {args.kind} {item_id} at ({args.at[0]:g}, {args.at[1]:g}){note}")
    return 0


def run_set(args) -> int:
    from ..editing import EditError, move_item, set_field

    data = _open_draft(args.file)
    if args.value is not None or args.item_id in PARAM_INDEX:
        return _set_param(args, data)
    changes = []
    try:
        item_id = args.item_id
        if args.at is not None:
            data = move_item(data, item_id, args.at[0], args.at[1])
            changes.append(f"at ({args.at[0]:g}, {args.at[1]:g})")
        for name in ("radius", "battery", "goal", "home", "capacity", "rate", "battery_capacity", "drain_per_unit",
                     "drain_per_second", "drain_idle"):
            value = getattr(args, name)
            if value is not None:
                data = set_field(data, item_id, name, value)
                changes.append(f"{name} {value if value != '' else '(first)'}")
        if args.new_id is not None:
            data = set_field(data, item_id, "id", args.new_id)
            changes.append(f"id {args.new_id}")
    except EditError as e:
        raise UsageError(f"{args.file}: {e}") from None
    if not changes:
        raise UsageError("level set: nothing to change (give --at, --radius, --battery, --goal, --home, --id, "
                         "--capacity, --rate, --battery-capacity or a --drain-...)")
    note = _write(data, args.file)
    print(f"{args.file}: {args.item_id}: {', '.join(changes)}{note}")
    return 0


def _set_param(args, data: dict) -> int:
    from ..editing import param_from_text, param_value, set_param
    from ..level import LevelError

    key = args.item_id
    if args.value is None:
        raise UsageError(f"level set {key}: give the new value, e.g. `pfarena level set {args.file} {key} "
                         f"{param_value(data, key)}`")
    given = [f for f in ("at", "radius", "battery", "goal", "home", "new_id") if getattr(args, f) is not None]
    if given:
        raise UsageError(f"level set {key} VALUE sets a parameter; --{given[0].replace('new_', '')} is for items")
    try:
        default = args.value.strip() == "default" and key in PARAM_INDEX
        value = PARAM_INDEX[key].default if default else param_from_text(key, args.value)
        new = set_param(data, key, value)
    except LevelError as e:  # unknown key or bad value: the loader's words, nothing written
        raise UsageError(f"{args.file}: {e}") from None
    old = param_value(data, key)
    if new is data:
        print(f"{args.file}: {key} is already {old} (unchanged)")
        return 0
    note = _write(new, args.file)
    print(f"{args.file}: {key} {old} -> {param_value(new, key)}{' (default)' if default else ''}{note}")
    return 0


def run_rm(args) -> int:
    from ..editing import delete_item, kind_of, referencing

    data = _open_draft(args.file)
    refs = referencing(data, args.item_id)
    new, _ = _edit(args, delete_item, args.item_id)
    kind = kind_of(data, args.item_id)[:-1]
    note = _write(new, args.file)
    extra = f"; {', '.join(refs)} no longer name it (the first {kind} is used)" if refs else ""
    print(f"{args.file}: removed {kind} {args.item_id}{extra}{note}")
    return 0


def run_render(args) -> int:
    from ..output import AtomicFile
    from ..render.frames import FrameRenderer
    from ..sim import Simulation
    check_extension("--png", args.png, (".png",), "a PNG image")
    refuse_existing(args.png, args.overwrite)
    if args.scale > 200:
        raise UsageError(f"--scale: must be in (0, 200], got {args.scale:g}")
    level = load(args.file)
    renderer = FrameRenderer(level, scale=args.scale)
    snap = Simulation(level).snapshot()
    renderer.observe(snap)
    img = renderer.render(snap)
    with AtomicFile(args.png, "wb") as fh:
        img.save(fh, format="PNG")
    print(f"{args.png}: {img.width} x {img.height} preview of {args.file}")
    return 0


def run_random(args) -> int:
    from ..generate import GenerateError, random_level
    from ..level import save_level

    check_extension("level random", args.file, (".json",), "a level (JSON)")
    refuse_existing(args.file, args.overwrite)
    try:
        level = random_level(args.robots, args.obstacles, args.seed, size=tuple(args.size) if args.size else None)
    except GenerateError as e:
        raise UsageError(str(e)) from None
    save_level(level, args.file)
    print(f"{args.file}: random level, {len(level.robots)} robots, {len(level.obstacles)} obstacles, "
          f"{len(level.homes)} homes, {len(level.goals)} goals, {len(level.chargers)} chargers, "
          f"{level.width:g} x {level.height:g} world, seed {args.seed}")
    return 0
