"""``pfarena import FILE -o LEVEL.json`` and ``pfarena export LEVEL --to tiled``.

``import`` reads an IR-SIM YAML world (``.yaml``/``.yml``) or a Tiled JSON map (``.tmj``/``.json``),
prints one warning line on stderr for each key or object that has no pfarena equivalent, checks
the result with the level loader and writes it atomically; a bad source is one error line naming
its path in the source file, exit 2, and nothing written. ``export`` writes a level as a Tiled
JSON map that Tiled opens and ``import`` reads back as the same level, or (``--to irsim``) as an
IR-SIM world of its robots, goals and obstacles. See docs/import.md.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .common import UsageError, check_extension, load, nonneg_int, refuse_existing


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def register(sub) -> None:
    p = sub.add_parser("import", help="convert an IR-SIM world (YAML) or a Tiled map (JSON) into a level",
                       description="Convert an IR-SIM YAML world or a Tiled JSON map into a pfarena level. "
                       "Keys and objects with no pfarena equivalent are listed on stderr, one line each.")
    p.add_argument("source", metavar="FILE", help="IR-SIM world (.yaml, .yml) or Tiled JSON map (.tmj, .json)")
    p.add_argument("-o", "--out", required=True, metavar="LEVEL.json", help="level file to write")
    p.add_argument("--from", dest="fmt", choices=("irsim", "tiled"),
                   help="source format (default: from the file name)")
    p.add_argument("--seed", type=nonneg_int, default=0, metavar="S",
                   help="seed of IR-SIM's random distributions and random shapes (default 0)")
    p.add_argument("--units-per-pixel", type=_positive, metavar="U",
                   help="Tiled: world units per pixel (default: the map property units_per_pixel, "
                   "else one world unit per tile)")
    p.add_argument("--thickness", type=_positive, metavar="T",
                   help="width of walls made from lines that give none, world units (default 0.1)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing level file")
    p.set_defaults(func=run_import)

    q = sub.add_parser("export", help="write a level as a Tiled JSON map (edit it in Tiled, import it back) "
                       "or an IR-SIM world", description="Write a level as a Tiled JSON map (one object layer per "
                       "kind, the parameters as map properties; `pfarena import` reads it back as the same "
                       "level) or as an IR-SIM YAML world (robots, goals and obstacles; what IR-SIM has no "
                       "place for is listed on stderr).")
    q.add_argument("level", help="level JSON file")
    q.add_argument("--to", required=True, choices=("tiled", "irsim"), help="target format")
    q.add_argument("-o", "--out", metavar="FILE", help="file to write (default: LEVEL with .tmj, or .yaml for "
                   "irsim)")
    q.add_argument("--pixels-per-unit", type=int, default=32, metavar="PX",
                   help="pixels per world unit, also the tile size (default 32)")
    q.add_argument("--overwrite", action="store_true", help="replace an existing map file")
    q.set_defaults(func=run_export)


def run_import(args) -> int:
    import json

    from ..formats import FormatError, detect_format, import_text
    from ..level import LevelError, parse_level, read_file_capped, save_level

    check_extension("-o", args.out, (".json",), "a level (JSON)")
    refuse_existing(args.out, args.overwrite)
    src = args.source
    try:
        fmt = args.fmt or detect_format(src)
    except FormatError as e:
        raise UsageError(f"{src}: {e.message}") from None
    try:
        data = read_file_capped(src)
    except FileNotFoundError:
        raise UsageError(f"{src}: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"{src}: is a directory") from None
    except LevelError as e:  # too large, or not a regular file
        raise UsageError(f"{src}: {e.message}") from None
    try:
        result = import_text(data, fmt, name=Path(src).stem or "imported", seed=args.seed,
                             units_per_pixel=args.units_per_pixel, thickness=args.thickness)
    except FormatError as e:
        raise UsageError(f"{src}: {fmt}: {e}") from None
    level = parse_level(json.loads(json.dumps(result.level)))  # validated once more, as the loader reads it
    save_level(level, args.out)
    for line in result.warnings:
        print(f"pfarena: warning: {fmt}: {line}", file=sys.stderr)
    s = result.summary
    shapes = ", ".join(_n(n, k) for k, n in s["shapes"].items() if n)
    counts = ", ".join(_n(s[k], k[:-1]) for k in ("robots", "homes", "goals", "chargers", "obstacles"))
    print(f"{args.out}: imported from {src} ({'IR-SIM' if fmt == 'irsim' else 'Tiled'}): {counts}"
          f"{f' ({shapes})' if shapes else ''}, {level.width:g} x {level.height:g} world"
          f"{f', seed {args.seed}' if fmt == 'irsim' else ''}, {_n(len(result.warnings), 'warning')}")
    return 0


def _n(n: int, word: str) -> str:
    return f"{n} {word}{'s' * (n != 1)}"


def run_export(args) -> int:
    from ..formats import FormatError
    from ..formats.tiled import dumps_tiled, to_tiled
    from ..output import AtomicFile

    irsim = args.to == "irsim"
    out = args.out or str(Path(args.level).with_suffix(".yaml" if irsim else ".tmj"))
    if irsim:
        check_extension("-o", out, (".yaml", ".yml"), "an IR-SIM world (YAML)")
    else:
        check_extension("-o", out, (".tmj", ".json"), "a Tiled JSON map")
    if Path(out).resolve() == Path(args.level).resolve():
        raise UsageError(f"-o {out}: is the level itself")
    refuse_existing(out, args.overwrite)
    level = load(args.level)
    if irsim:
        from ..formats.irsim import dumps_irsim, to_irsim

        try:
            doc, warnings = to_irsim(level)
            text = dumps_irsim(doc, Path(args.level).name)
        except FormatError as e:
            raise UsageError(str(e)) from None
        with AtomicFile(out, "w") as fh:
            fh.write(text)
        for line in warnings:
            print(f"pfarena: warning: irsim: {line}", file=sys.stderr)
        print(f"{out}: IR-SIM world of {args.level}: {_n(len(doc['robot']), 'robot')}, "
              f"{_n(len(doc.get('obstacle', [])), 'obstacle')}, {level.width:g} x {level.height:g}")
        return 0
    try:
        doc = to_tiled(level, pixels_per_unit=args.pixels_per_unit)
    except FormatError as e:
        raise UsageError(str(e)) from None
    with AtomicFile(out, "w") as fh:
        fh.write(dumps_tiled(doc))
    n = sum(len(layer["objects"]) for layer in doc["layers"])
    print(f"{out}: Tiled map of {args.level}: {n} objects in {len(doc['layers'])} layers, "
          f"{doc['width']} x {doc['height']} tiles of {doc['tilewidth']} px")
    return 0
