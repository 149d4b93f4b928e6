#!/usr/bin/env python3
"""Launch the interactive level editor: ``python tools/level_editor.py LEVEL [--size W H]``.

A thin launcher, equivalent to ``pfarena edit LEVEL``. The editor itself is
:class:`pfarena.editor_gui.LevelEditorApp`, inside the package, because an installed pfarena has
no ``tools/`` directory and the package never imports ``tools/``; keeping the GUI in the package
lets ``pfarena edit`` work everywhere while this script stays a convenience for a source checkout.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":
    try:
        import pfarena  # noqa: F401
    except ImportError:  # running from a checkout without installing
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from pfarena.cli import main

    sys.exit(main(["edit", *sys.argv[1:]]))
