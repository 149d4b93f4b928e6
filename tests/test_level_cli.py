"""`pfarena level new|add|rm|render|random`: scripted authoring, atomic writes, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from pfarena.cli import main
from pfarena.level import load_level

PAPER = str(Path(__file__).resolve().parent.parent / "levels" / "paper.json")


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_build_a_level_step_by_step(tmp_path, capsys):
    f = str(tmp_path / "lv.json")
    code, out, err = run(capsys, "level", "new", f, "--size", "24", "12")
    assert code == 0 and "not playable yet" in out
    assert json.loads(open(f).read())["world"] == {"width": 24.0, "height": 12.0}
    assert run(capsys, "level", "add", f, "obstacle", "--at", "12", "6", "--radius", "1.5")[0] == 0
    assert run(capsys, "level", "add", f, "home", "--at", "2", "2")[0] == 0
    assert run(capsys, "level", "add", f, "goal", "--at", "22", "10", "--id", "dock")[0] == 0
    assert run(capsys, "level", "add", f, "charger", "--at", "12", "1")[0] == 0
    code, out, _ = run(capsys, "level", "add", f, "robot", "--at", "3", "6", "--battery", "70", "--goal", "dock")
    assert code == 0 and "added robot r1" in out and "not playable" not in out
    lv = load_level(f)
    assert (lv.width, lv.height) == (24, 12)
    assert [o.radius for o in lv.obstacles] == [1.5]
    assert lv.robots[0].battery == 70 and lv.robots[0].goal == "dock"
    assert [c.id for c in lv.chargers] == ["c1"]


def test_refused_edits_leave_the_file_untouched(tmp_path, capsys):
    f = str(tmp_path / "lv.json")
    run(capsys, "level", "new", f)
    run(capsys, "level", "add", f, "obstacle", "--at", "10", "10", "--radius", "2")
    before = open(f, "rb").read()
    code, out, err = run(capsys, "level", "add", f, "home", "--at", "10.5", "10")
    assert code == 2 and out == ""
    assert err.startswith("pfarena: error: ") and err.count("\n") == 1
    assert "homes[0]" in err and "inside obstacle 'o1'" in err
    assert open(f, "rb").read() == before
    run(capsys, "level", "add", f, "home", "--at", "2", "2")
    run(capsys, "level", "add", f, "goal", "--at", "18", "18")
    code, _, err = run(capsys, "level", "add", f, "robot", "--at", "9", "10")
    assert code == 2 and "overlaps obstacle 'o1'" in err and err.count("\n") == 1
    for argv, needle in ((("level", "add", f, "robot", "--at", "3", "3", "--battery", "120"), "battery"),
                         (("level", "add", f, "robot", "--at", "3", "3", "--goal", "nope"), "no goal"),
                         (("level", "add", f, "goal", "--at", "3", "3", "--id", "o1"), "already used"),
                         (("level", "add", f, "home", "--at", "3", "3", "--radius", "1"), "no radius"),
                         (("level", "rm", f, "ghost"), "no item has id 'ghost'"),
                         (("level", "add", f, "robot", "--at", "nan", "3"), "finite")):
        code, _, err = run(capsys, *argv)
        assert code == 2 and needle in err and err.count("\n") == 1, (argv, err)
    assert [p.name for p in tmp_path.iterdir()] == ["lv.json"]  # no temporaries left


def test_rm_and_references(tmp_path, capsys):
    f = str(tmp_path / "lv.json")
    run(capsys, "level", "random", f, "--robots", "3", "--obstacles", "2", "--seed", "1")
    lv = load_level(f)
    code, out, _ = run(capsys, "level", "rm", f, "r2")
    assert code == 0 and [r.id for r in load_level(f).robots] == ["r1", "r3"]
    run(capsys, "level", "add", f, "goal", "--at", "1", "1", "--id", "g9")
    data = json.loads(open(f).read())
    data["robots"][0]["goal"] = "g9"
    open(f, "w").write(json.dumps(data))
    code, out, _ = run(capsys, "level", "rm", f, "g9")
    assert code == 0 and "r1 no longer name it" in out
    assert load_level(f).robots[0].goal == lv.goals[0].id


def test_new_and_random_refuse_to_overwrite(tmp_path, capsys):
    f = tmp_path / "lv.json"
    f.write_text("precious")
    for argv in (("level", "new", str(f)), ("level", "random", str(f), "--robots", "2")):
        code, _, err = run(capsys, *argv)
        assert code == 2 and "--overwrite" in err
    assert f.read_text() == "precious"
    assert run(capsys, "level", "random", str(f), "--robots", "2", "--overwrite")[0] == 0
    assert len(load_level(f).robots) == 2


def test_random_is_deterministic_and_valid(tmp_path, capsys):
    a, b, c = (str(tmp_path / n) for n in ("a.json", "b.json", "c.json"))
    assert run(capsys, "level", "random", a, "--robots", "50", "--obstacles", "10", "--seed", "9")[0] == 0
    run(capsys, "level", "random", b, "--robots", "50", "--obstacles", "10", "--seed", "9")
    run(capsys, "level", "random", c, "--robots", "50", "--obstacles", "10", "--seed", "10", "--size", "30", "25")
    assert open(a).read() == open(b).read() != open(c).read()
    lv = load_level(c)
    assert (lv.width, lv.height, len(lv.robots), len(lv.obstacles)) == (30, 25, 50, 10)
    code, _, err = run(capsys, "level", "random", str(tmp_path / "d.json"), "--robots", "400", "--size", "4", "4")
    assert code == 2 and "larger --size" in err and not (tmp_path / "d.json").exists()


def test_render_matches_plays_first_frame(tmp_path, capsys):
    png = tmp_path / "prev.png"
    code, out, _ = run(capsys, "level", "render", PAPER, "--png", str(png))
    assert code == 0 and "800 x" in out
    assert run(capsys, "play", PAPER, "--frames", str(tmp_path / "fr"), "--steps", "1", "--no-progress")[0] == 0
    a = np.asarray(Image.open(png).convert("RGB"))
    b = np.asarray(Image.open(tmp_path / "fr" / "frame_00000.png").convert("RGB"))
    assert a.shape == b.shape and (a == b).all()
    code, _, err = run(capsys, "level", "render", PAPER, "--png", str(png))
    assert code == 2 and "--overwrite" in err
    # a draft that is not a level yet cannot be rendered: the loader says why
    d = str(tmp_path / "d.json")
    run(capsys, "level", "new", d)
    code, _, err = run(capsys, "level", "render", d, "--png", str(tmp_path / "d.png"))
    assert code == 2 and "at least one" in err and not (tmp_path / "d.png").exists()


def test_missing_and_malformed_files(tmp_path, capsys):
    code, _, err = run(capsys, "level", "add", str(tmp_path / "none.json"), "robot", "--at", "1", "1")
    assert code == 2 and "no such level file" in err
    bad = tmp_path / "bad.json"
    bad.write_text('{"world": {"width": 10, "height": 10}, "robots": [}')
    code, _, err = run(capsys, "level", "add", str(bad), "robot", "--at", "1", "1")
    assert code == 2 and "malformed JSON" in err and "line 1" in err and err.count("\n") == 1


def test_edit_without_display_is_a_clear_error(tmp_path, capsys):
    code, _, err = run(capsys, "edit", str(tmp_path / "x.json"))
    assert code == 1 and "no display" in err and "pfarena level" in err
    f = tmp_path / "y.json"
    f.write_text("{}")
    code, _, err = run(capsys, "edit", str(f), "--size", "5", "5")
    assert code == 2 and "--size is only for a new level" in err


def test_set_moves_and_edits_and_can_fix_a_broken_file(tmp_path, capsys):
    f = tmp_path / "lv.json"
    data = json.loads(open(PAPER).read())
    data["robots"][0].update(x=6.0, y=10.5)  # inside o1: the file does not load
    f.write_text(json.dumps(data))
    code, _, err = run(capsys, "play", str(f), "--steps", "1")
    assert code == 2 and "overlaps obstacle 'o1'" in err
    code, _, err = run(capsys, "level", "set", str(f), "r1", "--battery", "50")  # still broken: refused
    assert code == 2 and "overlaps obstacle 'o1'" in err
    code, out, _ = run(capsys, "level", "set", str(f), "r1", "--at", "1.5", "6", "--battery", "50", "--id", "lead")
    assert code == 0 and "lead" in out
    lv = load_level(f)
    r = lv.robots[0]
    assert (r.id, r.x, r.y, r.battery) == ("lead", 1.5, 6.0, 50.0)
    code, _, err = run(capsys, "level", "set", str(f), "o1", "--battery", "3")
    assert code == 2 and "no field 'battery'" in err
    code, _, err = run(capsys, "level", "set", str(f), "o1")
    assert code == 2 and "nothing to change" in err


def test_level_add_polygon_and_wall(tmp_path, capsys):
    f = str(tmp_path / "lv.json")
    run(capsys, "level", "new", f, "--size", "20", "20")
    for kind, at in (("home", ("2", "2")), ("goal", ("18", "18")), ("robot", ("2", "5"))):
        assert run(capsys, "level", "add", f, kind, "--at", *at)[0] == 0
    code, out, _ = run(capsys, "level", "add", f, "polygon", "--points", "8", "8", "12", "8", "10", "12")
    assert code == 0 and "added polygon o1 through 3 points" in out
    code, out, _ = run(capsys, "level", "add", f, "wall", "--points", "4", "14", "9", "16", "--thickness", "0.3")
    assert code == 0 and "added wall o2" in out
    lv = load_level(f)
    assert [(o.shape, len(o.points)) for o in lv.obstacles] == [("polygon", 3), ("segment", 2)]
    assert lv.obstacles[1].thickness == 0.3
    # bad calls: one line each, exit 2, the file unchanged
    before = open(f).read()
    for argv, msg in ((("polygon", "--points", "1", "2", "3"), "--points needs pairs X Y"),
                      (("polygon", "--at", "3", "3"), "give --points"),
                      (("obstacle", "--points", "1", "1", "2", "2"), "--at X Y is required"),
                      (("polygon", "--points", "1", "1", "5", "3", "1", "3", "3", "1"), "the polygon's edges cross"),
                      (("polygon", "--points", "1", "4", "4", "4", "3", "6"), "overlaps obstacle 'o3'")):
        code, out, err = run(capsys, "level", "add", f, *argv)
        assert code == 2 and msg in err and len(err.strip().splitlines()) == 1, err
        assert open(f).read() == before
