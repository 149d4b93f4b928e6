"""Parameter overrides, dumping and saving levels, and the parameter tables of the docs."""

from __future__ import annotations

import difflib
import json
import os
from typing import Any, Mapping

from .limits import LevelError
from .model import Level
from .params import PARAM_INDEX, PARAMS, Param, _fmt_num
from .validation import _parse_section, parse_level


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
    from ..output import AtomicFile  # a hidden, exclusive-create temporary sibling, fsync, os.replace

    with AtomicFile(path, "w") as fh:
        fh.write(text)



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
