"""The level editor, driven headlessly: synthetic matplotlib mouse and key events on Agg."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backend_bases import KeyEvent, MouseEvent  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402

from pfarena import editing as E  # noqa: E402
from pfarena import editor_gui as G  # noqa: E402
from pfarena.level import LevelError, load_level, parse_level  # noqa: E402

LEVELS = Path(__file__).resolve().parent.parent / "levels"



@pytest.fixture
def app(tmp_path):
    import matplotlib.pyplot as plt

    path = tmp_path / "paper.json"
    shutil.copy(LEVELS / "paper.json", path)
    a = G.LevelEditorApp(E.Editor.open(path), preview_steps=20)
    a.snap_on = False  # these tests place items at exact positions; tests/test_editor_everyday.py covers the snap
    a.fig.canvas.draw()
    yield a
    plt.close(a.fig)


def _px(app, x, y):
    return app.ax.transData.transform((x, y))


def mouse(app, name, x, y, button=1, step=0):
    X, Y = _px(app, x, y)
    ev = MouseEvent(name, app.fig.canvas, X, Y, button=button, step=step)
    app.fig.canvas.callbacks.process(name, ev)


def click_axes(app, ax, button=1):
    bb = ax.get_window_extent()
    X, Y = (bb.x0 + bb.x1) / 2, (bb.y0 + bb.y1) / 2
    for name in ("button_press_event", "button_release_event"):
        app.fig.canvas.callbacks.process(name, MouseEvent(name, app.fig.canvas, X, Y, button=button))


def key(app, k):
    app.fig.canvas.callbacks.process("key_press_event", KeyEvent("key_press_event", app.fig.canvas, k, 10, 10))


def drag(app, x0, y0, x1, y1, steps=5):
    mouse(app, "button_press_event", x0, y0)
    for t in np.linspace(0, 1, steps)[1:]:
        mouse(app, "motion_notify_event", x0 + t * (x1 - x0), y0 + t * (y1 - y0))
    mouse(app, "button_release_event", x1, y1)


def robot_facecolor(app, rid):
    """The drawn face colour of a robot, read back from the scene's robot PatchCollection."""
    from matplotlib.collections import PatchCollection

    robots = E.items(app.ed.state, "robots")
    i = [r["id"] for r in robots].index(rid)
    colls = [c for c in app.ax.collections if isinstance(c, PatchCollection) and len(c.get_paths()) == len(robots)
             and c.get_zorder() == 4]
    assert len(colls) == 1
    return tuple(colls[0].get_facecolors()[i])


def test_place_drag_into_obstacle_undo_save(app):
    path = app.ed.path
    original = open(path).read()
    key(app, "r")
    assert app.tool == "robot"
    mouse(app, "button_press_event", 14.0, 2.0)
    mouse(app, "button_release_event", 14.0, 2.0)
    rid = app.selected
    assert rid == "r6" and E.get(app.ed.state, rid)["x"] == pytest.approx(14.0, abs=1e-3)
    assert app.ed.validation().ok
    assert robot_facecolor(app, rid)[:3] != to_rgba(G._RED)[:3]

    o = E.get(app.ed.state, "o2")  # (10.5, 5.5), radius 1.2
    drag(app, 14.0, 2.0, o["x"] + 0.3, o["y"])
    r = E.get(app.ed.state, rid)
    assert r["x"] == pytest.approx(o["x"] + 0.3, abs=1e-3)
    # flagged red, and the status bar says why in the loader's words
    with pytest.raises(LevelError) as exc:
        parse_level(app.ed.state)
    assert "overlaps obstacle 'o2'" in str(exc.value)
    assert str(exc.value) in app.status.get_text()
    assert rid in app.ed.validation().fault_ids and "o2" in app.ed.validation().fault_ids
    assert robot_facecolor(app, rid) == pytest.approx(to_rgba(G._RED))

    key(app, "ctrl+s")  # refused: the level is invalid
    assert open(path).read() == original
    assert app.info.get_text().startswith("Not saved:") and "overlaps obstacle 'o2'" in app.info.get_text()

    key(app, "ctrl+z")  # the whole drag is one undo step
    r = E.get(app.ed.state, rid)
    assert (r["x"], r["y"]) == pytest.approx((14.0, 2.0), abs=1e-3)
    assert app.ed.validation().ok and "valid" in app.status.get_text()
    assert robot_facecolor(app, rid)[:3] != to_rgba(G._RED)[:3]

    key(app, "ctrl+s")
    assert app.info.get_text().startswith("Saved")
    saved = json.loads(open(path).read())
    assert [x["id"] for x in saved["robots"]] == ["r1", "r2", "r3", "r4", "r5", "r6"]
    assert saved["robots"][-1]["x"] == pytest.approx(14.0, abs=1e-3)
    assert saved["robots"][-1]["y"] == pytest.approx(2.0, abs=1e-3)
    level = load_level(path)
    assert level.to_dict() == parse_level(app.ed.state).to_dict()
    assert not app.ed.dirty


def test_toolbar_buttons_scroll_resize_and_fields(app):
    click_axes(app, app.buttons["obstacle"].ax)
    assert app.tool == "obstacle"
    mouse(app, "button_press_event", 15.0, 15.0)
    mouse(app, "button_release_event", 15.0, 15.0)
    oid = app.selected
    assert E.kind_of(app.ed.state, oid) == "obstacles" and E.get(app.ed.state, oid)["radius"] == 1.0
    heat_before = app.heat.get_array().copy()
    for _ in range(3):
        mouse(app, "scroll_event", 15.0, 15.0, button="up", step=1)
    assert E.get(app.ed.state, oid)["radius"] == pytest.approx(1.1**3, rel=1e-6)
    # moving the obstacle moves its Gaussian in the heatmap
    drag(app, 15.0, 15.0, 15.0, 18.0)
    heat_after = app.heat.get_array()
    assert not np.allclose(heat_before, heat_after)
    ny, nx = heat_after.shape
    assert heat_after[int(18 / 20 * ny), int(15 / 20 * nx)] > heat_after[int(15 / 20 * ny), int(15 / 20 * nx)]
    # one scroll run = one undo step, then the drag, then the add
    key(app, "ctrl+z")
    assert E.get(app.ed.state, oid)["y"] == pytest.approx(15.0)
    key(app, "ctrl+z")
    assert E.get(app.ed.state, oid)["radius"] == 1.0
    key(app, "ctrl+y")
    assert E.get(app.ed.state, oid)["radius"] == pytest.approx(1.331, rel=1e-6)
    key(app, "ctrl+z")
    key(app, "ctrl+Z")  # ctrl+shift+z is redo too
    assert E.get(app.ed.state, oid)["radius"] == pytest.approx(1.331, rel=1e-6)

    # edit the selected robot's fields in the text boxes
    key(app, "v")
    r1 = E.get(app.ed.state, "r1")
    mouse(app, "button_press_event", r1["x"], r1["y"])
    mouse(app, "button_release_event", r1["x"], r1["y"])
    assert app.selected == "r1"
    app.boxes["battery"].set_val("42")
    app.boxes["radius"].set_val("0.35")
    app.boxes["id"].set_val("scout")
    s = E.get(app.ed.state, "scout")
    assert (s["battery"], s["radius"]) == (42.0, 0.35) and app.selected == "scout"
    app.boxes["battery"].set_val("-5")  # refused, with the reason
    assert E.get(app.ed.state, "scout")["battery"] == 42.0 and "battery" in app.info.get_text()


def test_delete_tool_right_click_and_keys(app):
    o1 = E.get(app.ed.state, "o1")
    mouse(app, "button_press_event", o1["x"], o1["y"], button=3)
    assert "o1" not in E.all_ids(app.ed.state)
    key(app, "x")
    r2 = E.get(app.ed.state, "r2")
    mouse(app, "button_press_event", r2["x"], r2["y"])
    assert "r2" not in E.all_ids(app.ed.state)
    key(app, "ctrl+z")
    key(app, "ctrl+z")
    assert {"o1", "r2"} <= E.all_ids(app.ed.state)
    # arrows nudge the selection, Delete removes it
    key(app, "v")
    r3 = E.get(app.ed.state, "r3")
    mouse(app, "button_press_event", r3["x"], r3["y"])
    mouse(app, "button_release_event", r3["x"], r3["y"])
    key(app, "shift+right")
    key(app, "up")
    assert (E.get(app.ed.state, "r3")["x"], E.get(app.ed.state, "r3")["y"]) == pytest.approx(
        (r3["x"] + 1.0, r3["y"] + 0.1))
    key(app, "delete")
    assert "r3" not in E.all_ids(app.ed.state) and app.selected is None
    # the plain pyplot keymap (s = save figure, o = zoom, ...) is not in the way: 'o' picks a tool
    key(app, "o")
    assert app.tool == "obstacle"


def test_preview_writes_the_same_frames_as_play(app, tmp_path):
    from PIL import Image

    from pfarena.cli import main

    level = load_level(app.ed.path)
    n = G.write_preview(level, tmp_path / "pv", 20, scale=40)
    assert n == 3
    assert main(["play", str(app.ed.path), "--frames", str(tmp_path / "play"), "--steps", "20",
                 "--every", "10", "--no-progress"]) == 0
    for k in range(3):
        a = np.asarray(Image.open(tmp_path / "pv" / f"frame_{k:05d}.png").convert("RGB"))
        b = np.asarray(Image.open(tmp_path / "play" / f"frame_{k:05d}.png").convert("RGB"))
        assert a.shape == b.shape and (a == b).all()
    # from the GUI: 'p' writes <level>.preview/ next to the level
    key(app, "p")
    out = app.preview_path()
    assert out.name == "paper.preview" and sorted(p.name for p in out.iterdir()) == ["frame_00000.png",
                                                                                    "frame_00001.png",
                                                                                    "frame_00002.png"]
    assert "3 frames" in app.info.get_text()


def test_invalid_level_is_not_previewed(app):
    o = E.get(app.ed.state, "o1")
    app.ed.do(E.move_item, "r1", o["x"], o["y"])
    app.refresh()
    assert app.preview() == 0
    assert "Cannot preview" in app.info.get_text() and not app.preview_path().exists()


def test_new_level_and_screenshot(tmp_path):
    import matplotlib.pyplot as plt

    ed = E.Editor.create(tmp_path / "new.json", 30, 15)
    a = G.LevelEditorApp(ed)
    a.fig.canvas.draw()
    assert a.ax.get_xlim()[1] > 30 and "incomplete" in a.status.get_text()
    key(a, "ctrl+s")
    assert not (tmp_path / "new.json").exists() and "at least one" in a.info.get_text()
    for k, (x, y) in (("h", (2, 2)), ("g", (28, 13)), ("r", (4, 4))):
        key(a, k)
        mouse(a, "button_press_event", x, y)
        mouse(a, "button_release_event", x, y)
    key(a, "ctrl+s")
    lv = load_level(tmp_path / "new.json")
    assert (lv.width, lv.height, len(lv.robots)) == (30, 15, 1)
    a.fig.savefig(tmp_path / "shot.png")
    assert (tmp_path / "shot.png").stat().st_size > 10_000
    plt.close(a.fig)


def test_open_editor_without_display_says_so(tmp_path):
    with pytest.raises(G.NoDisplay, match="pfarena level"):
        G.open_editor(tmp_path / "x.json")
    app = G.open_editor(tmp_path / "x.json", size=(12, 8), require_display=False)
    assert E.world_size(app.ed.state) == (12, 8)


def test_closing_with_unsaved_changes_keeps_them(app):
    from matplotlib.backend_bases import CloseEvent

    original = open(app.ed.path).read()
    app.fig.canvas.callbacks.process("close_event", CloseEvent("close_event", app.fig.canvas))
    assert app.recovered is None  # nothing to keep
    o = E.get(app.ed.state, "o1")
    app.ed.do(E.move_item, "r1", o["x"], o["y"])  # unsaved, and invalid
    app.fig.canvas.callbacks.process("close_event", CloseEvent("close_event", app.fig.canvas))
    assert app.recovered == app.recovery_path() and app.recovered.name == "paper.unsaved.json"
    kept = E.load_draft(app.recovered)
    assert E.get(kept, "r1")["x"] == o["x"]
    assert open(app.ed.path).read() == original


def test_tools_launcher_runs_the_same_command(tmp_path):
    import os
    import subprocess
    import sys

    script = Path(__file__).resolve().parent.parent / "tools" / "level_editor.py"
    env = dict(os.environ, MPLBACKEND="Agg")
    p = subprocess.run([sys.executable, str(script), str(tmp_path / "new.json")], capture_output=True, text=True,
                       env=env, timeout=60)
    assert p.returncode == 1 and p.stderr.startswith("pfarena: error: no display") and p.stderr.count("\n") == 1
    assert not (tmp_path / "new.json").exists()


def test_polygons_and_walls_are_drawn_selected_dragged_and_saved(tmp_path):
    """A level with a polygon and a wall opens in the editor; clicking inside the polygon selects
    it, dragging moves all its points, arrow keys nudge the wall, and the saved file loads."""
    import matplotlib.pyplot as plt

    d = load_level(LEVELS / "paper.json").to_dict()
    d["obstacles"] += [{"id": "L", "shape": "polygon", "points": [[8, 6], [12, 6], [12, 7], [9, 7], [9, 12], [8, 12]]},
                       {"id": "w", "shape": "segment", "points": [[13, 16], [16, 19]], "thickness": 0.3}]
    path = tmp_path / "shapes.json"
    path.write_text(json.dumps(d))
    a = G.LevelEditorApp(E.Editor.open(path), preview_steps=20)
    a.snap_on = False
    try:
        a.fig.canvas.draw()
        assert E.hit_test(a.ed.state, 8.5, 10.0) == "L"  # inside the L
        assert E.hit_test(a.ed.state, 10.5, 9.5) is None  # its open corner is not the L
        drag(a, 8.5, 10.0, 9.5, 10.5)
        pts = E.get(a.ed.state, "L")["points"]
        assert pts[0] == pytest.approx([9.0, 6.5]) and pts[4] == pytest.approx([10.0, 12.5])
        a.selected = "w"
        key(a, "right")
        assert E.get(a.ed.state, "w")["points"][0][0] > 13.0
        key(a, "ctrl+s")
        lv = load_level(path)
        assert [o.shape for o in lv.obstacles[-2:]] == ["polygon", "segment"]
        a.fig.savefig(tmp_path / "shot.png")
    finally:
        plt.close(a.fig)


def test_drawing_a_polygon_and_a_wall_with_the_mouse(app):
    """y: click three corners, Enter -> a polygon obstacle; w: two points, Enter -> a wall; Esc
    drops a shape in progress."""
    n0 = len(E.items(app.ed.state, "obstacles"))
    key(app, "y")
    for x, y in ((14.0, 16.0), (16.0, 16.0), (15.0, 18.5)):
        mouse(app, "button_press_event", x, y)
        mouse(app, "button_release_event", x, y)
    assert len(app.pending) == 3
    key(app, "enter")
    obs = E.items(app.ed.state, "obstacles")
    assert len(obs) == n0 + 1 and obs[-1]["shape"] == "polygon"
    assert obs[-1]["points"] == [[14.0, 16.0], [16.0, 16.0], [15.0, 18.5]]
    key(app, "w")
    for x, y in ((2.0, 18.0), (8.0, 18.0)):
        mouse(app, "button_press_event", x, y)
    key(app, "enter")
    assert E.items(app.ed.state, "obstacles")[-1]["shape"] == "segment"
    mouse(app, "button_press_event", 3.0, 19.0)
    key(app, "escape")
    assert app.pending == [] and len(E.items(app.ed.state, "obstacles")) == n0 + 2
    key(app, "ctrl+z")  # undo removes the wall
    assert len(E.items(app.ed.state, "obstacles")) == n0 + 1
    key(app, "ctrl+s")
    assert [o.shape for o in load_level(app.ed.path).obstacles][-1] == "polygon"


def test_selecting_a_polygon_or_wall_shows_its_shape_and_the_wall_thickness_box(tmp_path):
    """A selected polygon shows its kind, points, area and centroid (no empty x/y/radius boxes); a
    wall also shows a thickness box that edits it; a circle still shows x, y and radius."""
    import matplotlib.pyplot as plt

    d = load_level(LEVELS / "paper.json").to_dict()
    d["obstacles"] += [{"id": "sq", "shape": "polygon", "points": [[8, 6], [12, 6], [12, 8], [8, 8]]},
                       {"id": "w", "shape": "segment", "points": [[13, 16], [16, 16]], "thickness": 0.3}]
    path = tmp_path / "shapes.json"
    path.write_text(json.dumps(d))
    a = G.LevelEditorApp(E.Editor.open(path), preview_steps=20)
    try:
        visible = lambda: [n for n, tb in a.boxes.items() if tb.ax.get_visible()]  # noqa: E731
        a.selected = "sq"
        a.refresh()
        assert visible() == ["id"]
        assert a.sel_title.get_text() == "Polygon obstacle sq"
        assert "4 points" in a.shape_text.get_text() and "area 8" in a.shape_text.get_text()
        assert "centroid (10, 7)" in a.shape_text.get_text()
        a.selected = "w"
        a.refresh()
        assert visible() == ["id", "thickness"] and a.sel_title.get_text() == "Wall w"
        assert a.boxes["thickness"].text_disp.get_text() == "0.3"
        assert "length 3" in a.shape_text.get_text() and "centroid (14.5, 16)" in a.shape_text.get_text()
        a._field_submit("thickness", "0.5")
        assert E.get(a.ed.state, "w")["thickness"] == 0.5
        key(a, "ctrl+s")
        assert load_level(path).obstacles[-1].thickness == 0.5
        a._field_submit("radius", "2")  # not a wall's field: ignored, nothing changes
        assert "radius" not in E.get(a.ed.state, "w")
        a.selected = d["obstacles"][0]["id"]
        a.refresh()
        assert visible() == ["id", "x", "y", "radius"] and a.shape_text.get_text() == ""
    finally:
        plt.close(a.fig)


def test_help_lists_the_polygon_and_wall_tools(app):
    text = app.help_text.get_text()
    assert "y polygon" in text and "w wall" in text
