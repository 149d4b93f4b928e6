"""The import rules of docs/architecture: who may import what, checked on the source (AST)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "pfarena"


def imports(path: Path) -> set[str]:
    """Top-level module names and pfarena submodules a file imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    rel = path.relative_to(ROOT).with_suffix("").parts
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(rel[: len(rel) - node.level])
                mod = ".".join(base + ([node.module] if node.module else []))
                out.add(mod)
                out.update(f"{mod}.{a.name}" for a in node.names)
            elif node.module:
                out.add(node.module)
    return out


SOURCES = sorted(PKG.rglob("*.py")) + sorted((ROOT / "tools").glob("*.py"))


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_only_physics_imports_pymunk(path):
    names = imports(path)
    uses = any(n == "pymunk" or n.startswith("pymunk.") for n in names)
    allowed = path == PKG / "physics.py"
    assert not uses or allowed, f"{path.name} imports pymunk; only pfarena/physics.py may"


@pytest.mark.parametrize("name", ["field.py", *sorted(f"level/{p.name}" for p in (PKG / "level").glob("*.py")),
                                  "contacts.py", "rules.py", "energy.py"])
def test_pure_modules_use_numpy_and_stdlib_only(name):
    names = imports(PKG / name)
    third_party = {n.split(".")[0] for n in names} - {"pfarena"}
    import sys

    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    assert third_party - stdlib <= {"numpy", "scipy"}, third_party - stdlib
    assert not any(n.startswith("pfarena.") and n.split(".")[1] in ("sim", "physics", "controller", "render", "cli")
                   for n in names)


@pytest.mark.parametrize("path", sorted((PKG / "render").glob("*.py")), ids=lambda p: p.name)
def test_render_never_imports_physics_or_sim(path):
    """Renderers are functions of snapshots: they may use field, level, modes and errors."""
    names = imports(path)
    bad = [n for n in names if n.startswith(("pfarena.physics", "pfarena.sim", "pfarena.controller",
                                              "pfarena.output", "pfarena.cli"))]
    assert not bad, f"{path.name} imports {bad}"


def _prints(tree: ast.AST) -> list[int]:
    """Lines of print() calls outside ``if __name__ == "__main__":`` blocks."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Compare) and \
                isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__":
            skip.update(id(n) for n in ast.walk(node))
    return [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
            and n.func.id == "print" and id(n) not in skip]


@pytest.mark.parametrize("path", [p for p in sorted(PKG.rglob("*.py")) if "cli" not in p.parts],
                         ids=lambda p: str(p.relative_to(PKG)))
def test_only_the_cli_prints(path):
    lines = _prints(ast.parse(path.read_text(encoding="utf-8")))
    assert not lines, f"{path.relative_to(ROOT)} prints at lines {lines}; only pfarena/cli/ may"


def test_package_never_imports_tools():
    for path in PKG.rglob("*.py"):
        names = imports(path)
        assert not any(n == "tools" or n.startswith("tools.") for n in names), path
