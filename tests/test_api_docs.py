"""The API reference builds from the docstrings with pdoc, and no reference in it is broken."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytest.importorskip("pdoc", reason="the test extra installs pdoc")


def _tool():
    spec = importlib.util.spec_from_file_location("api_docs", ROOT / "tools" / "api_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tool = _tool()
    out = tmp_path_factory.mktemp("api")
    return tool, out, tool.build(out)


def test_every_module_has_a_page(built):
    tool, out, names = built
    assert {"pfarena.level", "pfarena.sim", "pfarena.editor_params", "pfarena.cli.play", "pfarena.render.frames"} <= set(names)
    for name in names:
        assert Path(out, *name.split(".")).with_suffix(".html").is_file(), name
    level = (out / "pfarena" / "level.html").read_text()
    assert "load_level" in level and "PARAMS" in level


def test_no_reference_is_broken(built):
    tool, out, names = built
    assert tool.broken_references(out, names) == []


def test_a_broken_reference_is_caught(built, tmp_path):
    tool, out, names = built
    page = out / "pfarena" / "level.html"
    text = page.read_text()
    assert '<a href="#load_level">load_level' in text or 'load_level()</a>' in text
    # the same page with the link gone (as if load_level had been renamed) is reported
    broken = tmp_path / "pfarena"
    broken.mkdir()
    import re

    (broken / "__init__.html").write_text("")
    (tmp_path / "pfarena.html").write_text(re.sub(r'<a href="[^"]*">(pfarena\.level\.load_level(\(\))?)</a>', r"\1",
                                                  (out / "pfarena.html").read_text()))
    assert "pfarena: pfarena.level.load_level" in tool.broken_references(tmp_path, ["pfarena"])
