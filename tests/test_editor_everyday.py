"""The editor edits everything: the parameter panel (made from PARAMS), text boxes that give the
keyboard back, the grid snap, the animated preview and the documented controls."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backend_bases import KeyEvent, MouseEvent  # noqa: E402

from pfarena import editing as E  # noqa: E402
from pfarena import editor_gui as G  # noqa: E402
from pfarena import editor_params as EP  # noqa: E402
from pfarena.editor_keys import CONTROLS  # noqa: E402
from pfarena.level import PARAM_INDEX, PARAMS, load_level  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def app(tmp_path):
    import matplotlib.pyplot as plt

    path = tmp_path / "paper.json"
    shutil.copy(ROOT / "levels" / "paper.json", path)
    a = G.LevelEditorApp(E.Editor.open(path), preview_steps=20)
    a.fig.canvas.draw()
    yield a
    plt.close(a.fig)


def key(app, k):
    app.fig.canvas.callbacks.process("key_press_event", KeyEvent("key_press_event", app.fig.canvas, k, 10, 10))


def click_axes(app, ax, button=1):
    bb = ax.get_window_extent()
    X, Y = (bb.x0 + bb.x1) / 2, (bb.y0 + bb.y1) / 2
    for name in ("button_press_event", "button_release_event"):
        app.fig.canvas.callbacks.process(name, MouseEvent(name, app.fig.canvas, X, Y, button=button))


def click_world(app, x, y):
    X, Y = app.ax.transData.transform((x, y))
    for name in ("button_press_event", "button_release_event"):
        app.fig.canvas.callbacks.process(name, MouseEvent(name, app.fig.canvas, X, Y, button=1))


def type_into(app, box, text, end="enter"):
    click_axes(app, box.ax)
    assert box.capturekeystrokes
    for _ in range(len(box.text)):
        key(app, "end")
        key(app, "backspace")
    for ch in text:
        key(app, ch)
    if end:
        key(app, end)


def row_of(app, dotted):
    sec = dotted.split(".")[0]
    app.params.show_section(sec)
    return app.params.rows[app.params.keys.index(dotted)][0]


def test_the_panel_has_every_parameter_of_the_table(app):
    app.show_page("params")
    seen = []
    for sec in EP.sections():
        app.params.show_section(sec)
        for page in range(app.params._pages()):
            app.params.show_section(sec, page)
            seen += [k for k in app.params.keys if k is not None]
            for i, k in enumerate(app.params.keys):
                if k is None:
                    continue
                tb, label, rng = app.params.rows[i]
                assert tb.ax.get_visible() and label.get_text() == PARAM_INDEX[k].key
                assert tb.text == EP.shown_value(E.param_value(app.ed.state, k))
                renderer = app.fig.canvas.get_renderer()
                assert rng.get_window_extent(renderer).x1 <= app.fig.bbox.x1, k  # the range text fits
    assert seen == [f"{p.section}.{p.key}" for p in PARAMS]


def test_a_parameter_added_to_the_table_appears_in_the_panel(monkeypatch, app):
    from pfarena.level import Param

    new = Param("field", "drive_gain", "float", 1.5, "A new gain.", "1/s", 0.0, False, 10.0)
    many = tuple(dataclasses.replace(PARAMS[0], key=f"extra_{k}") for k in range(EP.ROWS))
    monkeypatch.setattr(EP, "PARAMS", PARAMS + (new,) + many)
    monkeypatch.setitem(EP.PARAM_INDEX, "field.drive_gain", new)
    for p in many:
        monkeypatch.setitem(EP.PARAM_INDEX, f"field.{p.key}", p)
    app.show_page("params")
    app.params.show_section("field")
    n_field = sum(p.section == "field" for p in EP.PARAMS)
    assert app.params._pages() == -(-n_field // EP.ROWS) >= 2  # more than ROWS parameters: more pages
    app.params.next_page()
    i = app.params.keys.index("field.drive_gain") if "field.drive_gain" in app.params.keys else None
    if i is None:
        app.params.show_section("field", 0)
        i = app.params.keys.index("field.drive_gain")
    tb, label, rng = app.params.rows[i]
    assert label.get_text() == "drive_gain" and tb.text == "1.5" and rng.get_text() == "[0, 10] 1/s"


def test_typing_a_parameter_sets_it_and_gives_the_keys_back(app):
    app.show_page("params")
    box = row_of(app, "field.beta")
    type_into(app, box, "3")
    assert E.param_value(app.ed.state, "field.beta") == 3
    assert not box.capturekeystrokes  # Enter released the keyboard
    key(app, "ctrl+z")
    assert E.param_value(app.ed.state, "field.beta") == 1.5
    key(app, "ctrl+y")
    key(app, "ctrl+s")
    assert app.info.get_text().startswith("Saved")
    assert load_level(app.ed.path).field.beta == 3
    # a choice and an integer
    type_into(app, row_of(app, "controller.mode"), "sum")
    type_into(app, row_of(app, "run.steps"), "500")
    key(app, "ctrl+s")
    lv = load_level(app.ed.path)
    assert (lv.controller.mode, lv.run.steps) == ("sum", 500)


def test_a_bad_value_is_shown_red_with_the_loaders_reason_and_not_applied(app):
    app.show_page("params")
    box = row_of(app, "field.obstacle_sigma")
    type_into(app, box, "-3")
    assert E.param_value(app.ed.state, "field.obstacle_sigma") == 1.0
    assert box.text == "-3" and box.ax.get_facecolor()[:3] == pytest.approx(matplotlib.colors.to_rgb(EP._BOX_BAD))
    assert app.params.hint.get_text() == "✗ field.obstacle_sigma: must be >= 0.001, got -3"
    type_into(app, box, "0.8")
    assert E.param_value(app.ed.state, "field.obstacle_sigma") == 0.8 and box.ax.get_facecolor()[:3] != \
        pytest.approx(matplotlib.colors.to_rgb(EP._BOX_BAD))
    type_into(app, box, "")  # empty: the default again
    assert E.param_value(app.ed.state, "field.obstacle_sigma") == 1.0


def test_escape_cancels_typing_and_enter_releases_the_keyboard(app):
    name = app.world_boxes["name"]
    type_into(app, name, "arena", end="escape")
    assert not name.capturekeystrokes and name.text == "paper" and app.ed.state["name"] == "paper"
    assert app.tool == "select"
    type_into(app, name, "arena")
    assert app.ed.state["name"] == "arena" and not name.capturekeystrokes
    key(app, "p")  # a shortcut again, not a "p" typed into the name
    assert app.ed.state["name"] == "arena" and app.player.playing
    key(app, "escape")
    assert not app.player.playing
    key(app, "ctrl+s")
    assert load_level(app.ed.path).name == "arena"


def test_ctrl_s_while_typing_applies_the_value_then_saves(app):
    type_into(app, app.world_boxes["name"], "typed", end=None)
    key(app, "ctrl+s")
    assert json.loads(Path(app.ed.path).read_text())["name"] == "typed"


def test_a_keystroke_redraws_the_box_not_the_window(app, monkeypatch):
    draws = []
    monkeypatch.setattr(app.fig.canvas, "draw", lambda *a, **k: draws.append(1))
    monkeypatch.setattr(app.fig.canvas, "draw_idle", lambda *a, **k: draws.append(1))
    box = app.world_boxes["name"]
    click_axes(app, box.ax)
    draws.clear()
    for ch in "abcdef":
        key(app, ch)
    assert box.text_disp.get_text().endswith("abcdef") and draws == []


def test_grid_snap_is_on_by_default_and_toggles(app):
    assert app.snap_on and app.buttons["snap"].label.get_text() == "Snap 0.5  n"
    key(app, "r")
    click_world(app, 14.231, 17.76)
    r = E.get(app.ed.state, app.selected)
    assert (r["x"], r["y"]) == (14.0, 18.0)
    key(app, "right")  # a nudge is one grid step
    assert E.get(app.ed.state, app.selected)["x"] == 14.5
    key(app, "n")
    assert not app.snap_on and app.buttons["snap"].label.get_text() == "Snap off  n"
    key(app, "g")
    click_world(app, 16.981, 12.26)
    g = E.get(app.ed.state, app.selected)
    assert (g["x"], g["y"]) == pytest.approx((16.981, 12.26), abs=2e-3)


def test_snap_helpers():
    from pfarena.editor_widgets import snap, snap_step

    assert snap_step(20, 20) == 0.5 and snap_step(200, 100) == 5.0 and snap_step(2, 2) == 0.05
    assert snap(16.981, 0.5) == 17.0 and snap(0.1 + 0.2, 0.1) == 0.3 and snap(-0.26, 0.5) == -0.5


def test_the_preview_is_an_animation_in_the_window(app):
    n = app.preview()
    assert n == 3 and app.player.playing and app.player.ax.get_visible()
    first = app.player.image.get_array().copy()
    assert "step 0 (1/3)" in app.player.label.get_text().replace("  ", " ")
    app.player.tick()
    app.player.tick()
    assert "step 20 (3/3)" in app.player.label.get_text().replace("  ", " ")  # the final state is shown
    assert not np.array_equal(first, app.player.image.get_array())
    click_axes(app, app.player.ax)
    assert not app.player.playing


def test_edit_help_and_docs_list_every_control(capsys):
    from pfarena.cli import main

    with pytest.raises(SystemExit):
        main(["edit", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    page = (ROOT / "docs" / "editor.md").read_text(encoding="utf-8")
    for control, what in CONTROLS:
        assert f"{control} {what}" in out, control
        assert f"| {control} | {what} |" in page, control


def test_a_level_from_an_empty_world_with_parameters(tmp_path):
    import matplotlib.pyplot as plt

    from pfarena.cli import main

    path = tmp_path / "new.json"
    a = G.LevelEditorApp(E.Editor.create(path, 20, 12))
    a.fig.canvas.draw()
    for k, (x, y) in (("h", (2, 2)), ("g", (18, 10)), ("c", (10, 1)), ("o", (10, 6)), ("r", (3, 3.1)),
                      ("r", (3, 4.4))):
        key(a, k)
        click_world(a, x, y)
    a.show_page("params")
    type_into(a, row_of(a, "field.beta"), "3")
    type_into(a, row_of(a, "controller.mode"), "sum")
    type_into(a, a.world_boxes["name"] if False else row_of(a, "run.steps"), "50")
    key(a, "ctrl+s")
    assert a.info.get_text().startswith("Saved"), a.info.get_text()
    lv = load_level(path)
    assert (lv.field.beta, lv.controller.mode, lv.run.steps) == (3, "sum", 50)
    assert [(r.x, r.y) for r in lv.robots] == [(3.0, 3.0), (3.0, 4.5)]  # snapped
    plt.close(a.fig)
    assert main(["play", str(path), "--frames", str(tmp_path / "f")]) == 0
    assert len(list((tmp_path / "f").iterdir())) == 6  # run.steps 50, every 10: steps 0..50
