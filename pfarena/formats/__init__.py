"""Worlds from elsewhere: import IR-SIM YAML worlds and Tiled JSON maps, export Tiled maps.

Each reader turns a file into a pfarena level *dict* (format v1) plus a list of warning lines,
one per key or object that has no pfarena equivalent, so nothing is dropped silently::

    result = import_file("world.yaml", seed=0)
    result.level        # {"format": "pfarena-level", "version": 1, ...}
    result.warnings     # ["robot[0].sensors: no equivalent in pfarena, ignored", ...]

Bad input raises :class:`pfarena.formats.common.FormatError`, one line naming the path inside the source file
(``robot[0].shape.radius: must be a number > 0, got -1``). The readers depend on
:mod:`pfarena.level`; the level module never imports them. This package never prints: the
command line (``pfarena import``/``pfarena export``) shows the warnings.

PyYAML (IR-SIM) and Shapely (clipping shapes to the world, placing random objects) are the
``import`` extra: ``pip install 'pfarena[import]'``.
"""

from __future__ import annotations

from pathlib import Path

# re-exported (no ``__all__``, so that the API reference lists the submodules too)
from .common import FORMATS as FORMATS
from .common import FormatError as FormatError
from .common import ImportResult as ImportResult
from .common import missing_extra as missing_extra


def detect_format(path: str | Path, text: bytes | None = None) -> str:
    """``"irsim"`` for ``.yaml``/``.yml``, ``"tiled"`` for ``.tmj``/``.json``; a ``.tmx`` file
    (Tiled's XML) is refused with a hint. FormatError when the name says nothing."""
    suffix = Path(path).suffix.lower()
    if suffix in (".yaml", ".yml"):
        return "irsim"
    if suffix in (".tmj", ".json"):
        return "tiled"
    if suffix == ".tmx":
        raise FormatError("", "a TMX (XML) map: save it from Tiled as a JSON map (File > Export As, "
                          "'JSON map files (*.tmj *.json)') and import that")
    raise FormatError("", f"cannot tell the format from the name {Path(path).name!r}: give --from irsim "
                      "or --from tiled")


def import_text(data: bytes, fmt: str, *, name: str = "imported", seed: int = 0,
                units_per_pixel: float | None = None, thickness: float | None = None) -> ImportResult:
    """Convert the bytes of an IR-SIM world (``fmt="irsim"``) or a Tiled JSON map (``"tiled"``)
    to a validated level dict. ``name`` is the level's name when the source gives none; ``seed``
    drives IR-SIM's random distributions and random shapes; ``units_per_pixel`` (Tiled) overrides
    the map's scale; ``thickness`` (world units) is the width of walls made from lines that have
    none. Raises FormatError (one line, with the source path)."""
    if fmt == "irsim":
        from .irsim import read_irsim

        return read_irsim(data, name=name, seed=seed, thickness=thickness)
    if fmt == "tiled":
        from .tiled import read_tiled

        return read_tiled(data, name=name, units_per_pixel=units_per_pixel, thickness=thickness)
    raise FormatError("", f"unknown format {fmt!r} (one of {', '.join(FORMATS)})")


def import_file(path: str | Path, fmt: str | None = None, **kw) -> ImportResult:
    """:func:`import_text` on a file; the format is taken from the name unless ``fmt`` is given."""
    from ..level import read_file_capped

    fmt = fmt or detect_format(path)
    data = read_file_capped(path)
    return import_text(data, fmt, name=Path(path).stem or "imported", **kw)


def export_tiled(level, pixels_per_unit: int = 32) -> dict:
    """A :class:`pfarena.level.Level` as a Tiled JSON map (a dict); see :mod:`pfarena.formats.tiled`."""
    from .tiled import to_tiled

    return to_tiled(level, pixels_per_unit=pixels_per_unit)

