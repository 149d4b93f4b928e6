"""The API reference, generated from the docstrings with pdoc (``pip install '.[test]'`` has it).

    python tools/api_docs.py              # writes build/api/index.html, build/api/pfarena/level.html, ...
    python tools/api_docs.py OUT_DIR

Every module of the package gets a page (the package's ``__all__`` holds only ``__version__``, so
the modules are listed here rather than found through it). Docstrings are reStructuredText: a
reference such as :func:`pfarena.level.load_level` becomes a link. After building, every
``:func:``/``:class:``/``:meth:``/``:data:``/``:mod:``/``:attr:``/``:exc:`` reference in a public
docstring must have become a link; one that did not (a renamed function, a typo, a private name) is
printed, and the exit code is 1. ``tests/test_api_docs.py`` runs the same check.
"""

from __future__ import annotations

import re
import sys
import warnings
from pathlib import Path

ROLE = re.compile(r":(?:py:)?(?:func|class|data|mod|meth|attr|exc|obj):`~?([A-Za-z_][\w.]*)`")


def modules() -> list[str]:
    """Every importable module of the package, parents first (``pfarena.__main__`` excluded)."""
    import pkgutil

    import pfarena

    names = ["pfarena"]
    for m in pkgutil.walk_packages(pfarena.__path__, "pfarena."):
        if not m.name.endswith("__main__"):
            names.append(m.name)
    return names


def build(out_dir: str | Path) -> list[str]:
    """Write the HTML reference into ``out_dir``; returns the documented module names."""
    import pdoc
    import pdoc.render

    pdoc.render.configure(docformat="restructuredtext", show_source=False)
    names = modules()
    top = [n for n in names if n.count(".") <= 1]  # pdoc walks the subpackages' modules itself
    with warnings.catch_warnings():
        # annotations naming lazily imported classes (matplotlib widgets) cannot be resolved: not ours to link
        warnings.filterwarnings("ignore", message="Error parsing type annotation")
        pdoc.pdoc(*top, output_directory=Path(out_dir))
    return names


def _public(qualname: str) -> bool:
    return not any(p.startswith("_") and not p.startswith("__") for p in qualname.split("."))


def broken_references(out_dir: str | Path, names: list[str]) -> list[str]:
    """``module: :role:`target``` for each reference in a rendered docstring that is not a link."""
    import pdoc.doc

    bad = []
    for name in names:
        page = Path(out_dir, *name.split(".")).with_suffix(".html").read_text(encoding="utf-8")
        mod = pdoc.doc.Module.from_name(name)
        docs = [mod.docstring] + [d.docstring for d in mod.flattened_own_members
                                  if d.docstring and _public(d.qualname)]
        for doc in docs:
            for target in ROLE.findall(doc):
                link = re.compile(r'<a href="[^"]*">' + re.escape(target) + r"(?:\(\))?</a>")
                if not link.search(page):
                    bad.append(f"{name}: {target}")
    return sorted(set(bad))


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0] if args else "build/api")
    names = build(out)
    bad = broken_references(out, names)
    for line in bad:
        print(f"broken reference: {line}", file=sys.stderr)
    print(f"{out}/index.html: {len(names)} modules, {len(bad)} broken references")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
