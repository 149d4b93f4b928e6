"""``pfarena edit LEVEL [--size W H]``: open (or create) a level in the interactive editor.

The editor is :mod:`pfarena.editor_gui` (matplotlib; ``tools/level_editor.py`` is a thin
launcher for the same class). With no display, use ``pfarena level ...`` instead.
"""

from __future__ import annotations

from pathlib import Path

from .common import UsageError


def register(sub) -> None:
    import argparse

    from ..editor_keys import controls_text
    from .level_cmd import _positive

    p = sub.add_parser("edit", help="open a level in the interactive editor (needs a display)",
                       description="Open LEVEL in the interactive level editor; a missing file is created "
                       "when you first save. Every parameter is edited in the Parameters tab.",
                       epilog=f"controls:\n{controls_text()}\n\nSee docs/editor.md.",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("level", help="level JSON file to open or create")
    p.add_argument("--size", nargs=2, type=_positive, metavar=("W", "H"),
                   help="world size of a new level (default 20 20); only for a file that does not exist")
    p.add_argument("--preview-steps", type=int, default=200, metavar="N",
                   help="control steps the Preview button runs (default 200)")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import editor_gui

    path = Path(args.level)
    if path.is_dir():
        raise UsageError(f"{args.level}: is a directory, not a level file")
    if not path.exists():
        from .common import check_extension

        check_extension("edit", args.level, (".json",), "a level (JSON)")
    if path.exists() and args.size:
        raise UsageError(f"{args.level}: exists; --size is only for a new level (resize it in the editor)")
    if args.preview_steps < 1:
        raise UsageError(f"--preview-steps: must be >= 1, got {args.preview_steps}")
    try:
        app = editor_gui.open_editor(args.level, size=tuple(args.size) if args.size else None,
                                     preview_steps=args.preview_steps)
    except FileNotFoundError:
        raise UsageError(f"{args.level}: no such file") from None
    except editor_gui.NoDisplay:
        raise  # a RuntimeError: exit 1, like `play --show` without a display
    try:
        app.show()
    finally:
        if app.ed.dirty and app.recovered is None:
            app.on_close()
        if app.recovered is not None:
            print(f"{args.level}: closed with unsaved changes; they are kept in {app.recovered}")
    return 0
