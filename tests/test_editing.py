"""pfarena.editing: pure operations, validation in the loader's words, undo/redo, atomic save."""

from __future__ import annotations

import json
import os

import pytest

from pfarena import editing as E
from pfarena.level import LevelError, load_level


@pytest.fixture
def paper(paper_level):
    return E.from_level(paper_level)


def _complete(width=20, height=20):
    d = E.new_level(width, height)
    d, _ = E.add_item(d, "home", 2, 2)
    d, _ = E.add_item(d, "goal", 18, 18)
    d, _ = E.add_item(d, "robot", 5, 5)
    return d


def test_new_level_is_incomplete_not_broken():
    d = E.new_level(30, 12, "x")
    assert E.world_size(d) == (30.0, 12.0)
    v = E.validate(d)
    assert not v.ok and v.incomplete and "at least one" in v.message
    with pytest.raises(E.EditError):
        E.new_level(0, 5)


def test_add_items_get_fresh_ids_and_defaults():
    d = _complete()
    assert [r["id"] for r in d["robots"]] == ["r1"]
    d2, oid = E.add_item(d, "obstacle", 10, 10, radius=1.5)
    assert oid == "o1" and E.get(d2, "o1")["radius"] == 1.5
    d3, rid = E.add_item(d2, "robot", 15, 3, battery=40)
    assert rid == "r2" and E.get(d3, "r2")["battery"] == 40 and E.get(d3, "r2")["radius"] == 0.2
    assert E.validate(d3).ok
    with pytest.raises(E.EditError, match="already used"):
        E.add_item(d3, "goal", 1, 1, item_id="r1")
    with pytest.raises(E.EditError, match="no radius"):
        E.add_item(d3, "home", 1, 1, radius=2)
    with pytest.raises(E.EditError, match="battery"):
        E.add_item(d3, "robot", 1, 1, battery=150)
    with pytest.raises(E.EditError, match="no goal"):
        E.add_item(d3, "robot", 1, 1, goal="nope")


def test_operations_never_mutate_their_input(paper):
    before = json.dumps(paper, sort_keys=True)
    E.move_item(paper, "r1", 1, 1)
    E.resize_item(paper, "o1", factor=2)
    E.delete_item(paper, "o2")
    E.set_field(paper, "r1", "battery", "12")
    E.add_item(paper, "charger", 3, 3)
    assert json.dumps(paper, sort_keys=True) == before


def test_move_resize_delete(paper):
    d = E.move_item(paper, "r2", 7.5, 2.25)
    assert (E.get(d, "r2")["x"], E.get(d, "r2")["y"]) == (7.5, 2.25)
    d = E.resize_item(d, "o1", factor=1.5)
    assert E.get(d, "o1")["radius"] == pytest.approx(1.5)
    d = E.resize_item(d, "o1", 0.5)
    assert E.get(d, "o1")["radius"] == 0.5
    with pytest.raises(E.EditError, match="no radius"):
        E.resize_item(d, paper["goals"][0]["id"], factor=2)
    d = E.delete_item(d, "o1")
    with pytest.raises(E.EditError, match="no item has id 'o1'"):
        E.find(d, "o1")


def test_robot_in_obstacle_reports_the_loaders_message_and_both_ids(paper):
    o = E.get(paper, "o1")
    d = E.move_item(paper, "r1", o["x"], o["y"])
    v = E.validate(d)
    assert not v.ok and not v.incomplete
    # the loader's own words, path first
    with pytest.raises(LevelError) as exc:
        from pfarena.level import parse_level

        parse_level(d)
    assert v.message == str(exc.value)
    assert v.path == "robots[0]"
    assert {"r1", "o1"} <= v.fault_ids
    assert v.faults["r1"] == exc.value.message


def test_all_overlaps_are_flagged_not_just_the_first(paper):
    d = E.move_item(paper, "r1", E.get(paper, "o1")["x"], E.get(paper, "o1")["y"])
    d = E.move_item(d, "r3", E.get(paper, "o2")["x"], E.get(paper, "o2")["y"])
    gid = paper["goals"][0]["id"]
    d = E.move_item(d, gid, E.get(paper, "o3")["x"], E.get(paper, "o3")["y"])
    v = E.validate(d)
    assert {"r1", "o1", "r3", "o2", gid, "o3"} <= v.fault_ids
    assert "r2" not in v.fault_ids
    # every problem, in the loader's words; the first is what parse_level raises
    assert len(v.problems) == 3 and v.problems[0] == v.message
    assert any("'r3'" in p and "'o2'" in p for p in v.problems)
    assert any(p.startswith("goals[0]") and "'o3'" in p for p in v.problems)
    assert "'o3'" in v.faults[gid]


def test_out_of_bounds_and_robot_robot(paper):
    d = E.move_item(paper, "r1", 0.05, 5)
    v = E.validate(d)
    assert not v.ok and "r1" in v.fault_ids and "outside" in v.message
    r2 = E.get(paper, "r2")
    d = E.move_item(paper, "r1", r2["x"] + 0.1, r2["y"])
    v = E.validate(d)
    assert {"r1", "r2"} <= v.fault_ids and "overlaps robot" in v.message


def test_set_field_and_references(paper):
    d, gid = E.add_item(paper, "goal", 18, 2)
    d = E.set_field(d, "r1", "goal", gid)
    assert E.get(d, "r1")["goal"] == gid
    d = E.set_field(d, gid, "id", "far_goal")
    assert E.get(d, "r1")["goal"] == "far_goal"  # rename follows the reference
    assert E.validate(d).ok
    d = E.set_field(d, "r1", "radius", "0.3")
    assert E.get(d, "r1")["radius"] == 0.3
    with pytest.raises(E.EditError, match="number"):
        E.set_field(d, "r1", "battery", "lots")
    with pytest.raises(E.EditError, match="no field"):
        E.set_field(d, "o1", "battery", 5)
    # deleting a referenced goal drops the explicit reference: nothing dangles
    d = E.delete_item(d, "far_goal")
    assert "goal" not in E.get(d, "r1") and E.validate(d).ok


def test_hit_test_prefers_points_then_nearest(paper):
    o = E.get(paper, "o1")
    assert E.hit_test(paper, o["x"] + 0.5 * o["radius"], o["y"]) == "o1"
    g = paper["goals"][0]
    assert E.hit_test(paper, g["x"] + 0.1, g["y"]) == g["id"]
    assert E.hit_test(paper, 0.01, 19.99) is None


def test_undo_redo_and_merge(paper):
    ed = E.Editor(paper)
    assert not ed.can_undo
    rid = ed.do(E.add_item, "robot", 2, 18)
    for k in range(5):  # a drag: one undo step
        ed.do(E.move_item, rid, 2 + k * 0.1, 18, merge=("drag", rid, 1))
    ed.end_merge()
    ed.do(E.resize_item, "o1", factor=1.1)
    assert E.get(ed.state, "o1")["radius"] == pytest.approx(1.1)
    assert ed.undo()
    assert E.get(ed.state, "o1")["radius"] == 1.0
    assert ed.undo()  # the whole drag
    assert E.get(ed.state, rid)["x"] == 2
    assert ed.undo()  # the add
    with pytest.raises(E.EditError):
        E.find(ed.state, rid)
    assert not ed.undo()
    assert ed.redo() and ed.redo()
    assert E.get(ed.state, rid)["x"] == pytest.approx(2.4)
    ed.do(E.delete_item, rid)
    assert not ed.can_redo  # a new edit clears the redo stack


def test_save_is_atomic_and_round_trips(tmp_path, paper):
    path = tmp_path / "lvl.json"
    ed = E.Editor(paper, path)
    ed.do(E.add_item, "obstacle", 14, 17, radius=0.8)
    level = ed.save()
    assert not ed.dirty
    assert load_level(path) == level
    assert E.get(json.loads(path.read_text()), "o6")["radius"] == 0.8
    good = path.read_bytes()
    # an invalid state is not saved, and the old file is untouched
    ed.do(E.move_item, "r1", E.get(paper, "o1")["x"], E.get(paper, "o1")["y"])
    with pytest.raises(LevelError, match="overlaps obstacle 'o1'"):
        ed.save()
    assert path.read_bytes() == good and ed.dirty
    assert [p.name for p in tmp_path.iterdir()] == ["lvl.json"]  # no temporary left behind


def test_save_failure_leaves_old_file(tmp_path, paper, monkeypatch):
    path = tmp_path / "lvl.json"
    E.save(paper, path)
    good = path.read_bytes()
    d = E.move_item(paper, "r1", 1.0, 1.0)

    def full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError):
        E.save(d, path)
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["lvl.json"]


def test_drafts_open_even_when_invalid(tmp_path, paper):
    d = E.move_item(paper, "r1", E.get(paper, "o1")["x"], E.get(paper, "o1")["y"])
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    ed = E.Editor.open(p)
    assert "r1" in ed.validation().fault_ids
    p.write_text(json.dumps(dict(d, world={"width": "wide", "height": 3})))
    with pytest.raises(LevelError, match="world.width"):
        E.load_draft(p)
    bad = json.loads(json.dumps(d))
    bad["robots"][1]["raduis"] = bad["robots"][1].pop("radius")
    p.write_text(json.dumps(bad))
    with pytest.raises(LevelError, match=r"robots\[1\].raduis.*did you mean 'radius'"):
        E.load_draft(p)
    p.write_text('{"world": ')
    with pytest.raises(LevelError, match="malformed JSON"):
        E.load_draft(p)


def test_save_draft_allows_incomplete_only(tmp_path):
    p = tmp_path / "d.json"
    d = E.new_level(10, 10)
    d, _ = E.add_item(d, "obstacle", 5, 5)
    E.save_draft(d, p)
    assert json.loads(p.read_text())["obstacles"][0]["id"] == "o1"
    d, _ = E.add_item(d, "home", 5, 5)  # inside the obstacle
    with pytest.raises(LevelError, match="inside obstacle"):
        E.save_draft(d, p)
    assert len(json.loads(p.read_text())["homes"]) == 0


def test_shaped_obstacles_have_their_own_fields():
    d = {"world": {"width": 20, "height": 20}, "obstacles": [
        {"id": "p", "shape": "polygon", "points": [[0, 0], [2, 0], [0, 2]]},
        {"id": "w", "shape": "segment", "points": [[1, 1], [1, 5]], "thickness": 0.2}]}
    assert E.item_fields(d, "p") == ("id",) and E.item_fields(d, "w") == ("id", "thickness")
    s = E.shape_summary(d["obstacles"][0])
    assert s["kind"] == "polygon" and s["area"] == 2.0 and s["centroid"] == pytest.approx((2 / 3, 2 / 3))
    out = E.set_field(d, "w", "thickness", "0.4")
    assert out["obstacles"][1]["thickness"] == 0.4 and d["obstacles"][1]["thickness"] == 0.2
    with pytest.raises(E.EditError, match="a polygon obstacle has no field 'x'"):
        E.set_field(d, "p", "x", "3")
    with pytest.raises(E.EditError, match="thickness must be > 0"):
        E.set_field(d, "w", "thickness", "0")
