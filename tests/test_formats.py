"""pfarena.formats and `pfarena import`/`pfarena export`: IR-SIM worlds and Tiled maps in, Tiled maps out.

The sample files under tests/formats/ were written for these tests from IR-SIM's YAML documentation
and Tiled's JSON map format reference. Every imported level is checked by pfarena's own loader.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pfarena.cli import main
from pfarena.formats import FormatError, import_file, import_text
from pfarena.formats.irsim import random_polygon, read_irsim
from pfarena.formats.tiled import read_tiled, to_tiled
from pfarena.level import load_level, parse_level

HERE = Path(__file__).resolve().parent / "formats"
IRSIM = HERE / "irsim"
TILED = HERE / "tiled"
BAD = HERE / "bad"
EXPECTED = json.loads((BAD / "expected.json").read_text(encoding="utf-8"))["files"]
PAPER = Path(__file__).resolve().parent.parent / "levels" / "paper.json"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def irsim(name: str, **kw):
    """Import a sample world (validated by the loader)."""
    return read_irsim((IRSIM / name).read_bytes(), name=Path(name).stem, **kw)


def tiled(name: str, **kw):
    return read_tiled((TILED / name).read_bytes(), name=Path(name).stem, **kw)


def warned(result, path: str) -> list[str]:
    return [w for w in result.warnings if w.startswith(path + ":")]


# ------------------------------------------------------------------------------------------------
# IR-SIM
# ------------------------------------------------------------------------------------------------


def test_irsim_obstacle_world_shapes_are_placed_as_irsim_places_them():
    r = irsim("obstacle_world.yaml")
    lv = r.level
    circle, rect = lv["obstacles"]  # the linestring is unobstructed: robots pass through it in IR-SIM
    assert circle == {"id": "o1", "x": 5.0, "y": 5.0, "radius": 1.0}
    # the 1.5 x 1.2 rectangle turned by theta = 1 rad about its state (6, 5)
    c, s = math.cos(1.0), math.sin(1.0)
    want = [(6 + dx * c - dy * s, 5 + dx * s + dy * c) for dx, dy in
            ((-0.75, -0.6), (0.75, -0.6), (0.75, 0.6), (-0.75, 0.6))]
    assert rect["shape"] == "polygon"
    assert np.allclose(rect["points"], want, atol=1e-9)
    assert warned(r, "obstacle[2].unobstructed") == ["obstacle[2].unobstructed: nothing collides with it in "
                                                     "IR-SIM, and pfarena has no such obstacle: left out (1 object)"]
    solid = read_irsim((IRSIM / "obstacle_world.yaml").read_bytes().replace(b"unobstructed: True", b""))
    assert solid.level["obstacles"][2] == {"id": "w1", "shape": "segment", "points": [[5.0, 5.0], [4.0, 0.0],
                                                                                     [1.0, 6.0]], "thickness": 0.1}
    assert lv["robots"] == [{"id": "r1", "x": 1.0, "y": 1.0, "radius": 0.2, "battery": 100.0, "goal": "g1", "home": "h1"}]
    assert lv["homes"] == [{"id": "h1", "x": 1.0, "y": 1.0}] and lv["goals"] == [{"id": "g1", "x": 9.0, "y": 9.0}]
    # vel_max defaults to IR-SIM's 1 unit/s; step_time 0.1 s
    assert lv["controller"] == {"max_step": 0.1} and lv["run"] == {"dt": 0.1, "frame_every": 1}
    assert lv["battery"] == {"drain_per_unit": 0.0, "drain_per_second": 0.0}  # IR-SIM robots have no battery
    assert warned(r, "robot[0].kinematics") == ["robot[0].kinematics: 'diff' becomes holonomic (pfarena robots "
                                                "are omnidirectional discs)"]
    for key in ("robot[0].behavior", "world.collision_mode"):
        assert len(warned(r, key)) == 1, key


def test_irsim_circle_distribution_goals_opposite_and_every_key_accounted_for():
    r = irsim("collision_avoidance.yaml")
    lv = r.level
    assert len(lv["robots"]) == len(lv["homes"]) == len(lv["goals"]) == 10
    for k, (rob, home, goal) in enumerate(zip(lv["robots"], lv["homes"], lv["goals"])):
        th = 2 * math.pi * k / 10
        assert (rob["x"], rob["y"]) == pytest.approx((5 + 4 * math.cos(th), 5 + 4 * math.sin(th)), abs=1e-9)
        assert (home["x"], home["y"]) == (rob["x"], rob["y"])
        assert (goal["x"], goal["y"]) == pytest.approx((5 - 4 * math.cos(th), 5 - 4 * math.sin(th)), abs=1e-9)
        assert rob["goal"] == goal["id"] == f"g{k + 1}" and rob["home"] == home["id"] == f"h{k + 1}"
    # diff drive: vel_max[0] = 3 units/s x 0.1 s; goal_threshold -> arrival radius
    assert lv["controller"] == {"max_step": 0.3, "arrival_radius": 0.15}
    # every key of the group is either mapped or named in exactly one warning line
    mapped = {"number", "distribution", "shape", "vel_max", "goal_threshold"}
    group = ("kinematics", "behavior", "vel_min", "color", "arrive_mode", "plot")
    for key in group:
        assert len(warned(r, f"robot[0].{key}")) == 1, key
    assert len(r.warnings) == len(group) + 2  # + world.collision_mode, world.control_mode
    assert not mapped & {w.split(":")[0].split(".")[-1] for w in r.warnings}


def test_irsim_single_robot_mapping_and_unknown_keys():
    r = irsim("robot_world.yaml")
    assert [w.split(":")[0] for w in r.warnings] == ["robot.kinematics", "robot.color", "robot.plot"]
    doc = b"world: {width: 8, height: 6}\nrobot:\n  kinematics: {name: omni}\n  state: [1, 1]\n  goal: [7, 5]\n" \
          b"  sensor: [{name: lidar2d}]\nplanner: {name: astar}\n"
    r = read_irsim(doc)
    assert "robot.sensor: not an IR-SIM key (did you mean 'sensors'?), ignored" in r.warnings
    assert "planner: not an IR-SIM key, ignored" in r.warnings
    assert r.level["world"] == {"width": 8.0, "height": 6.0}
    assert not warned(r, "robot.kinematics")  # omni is pfarena's own kinematics


def test_irsim_offset_moves_the_origin():
    doc = (b"world: {width: 10, height: 8, offset: [-5, 2]}\n"
           b"robot:\n  - kinematics: {name: omni}\n    state: [-4, 3, 0]\n    goal: [4, 9, 0]\n"
           b"obstacle:\n  - shape: {name: circle, radius: 1}\n    state: [0, 6, 0]\n")
    lv = read_irsim(doc).level
    assert (lv["robots"][0]["x"], lv["robots"][0]["y"]) == (1.0, 1.0)
    assert (lv["goals"][0]["x"], lv["goals"][0]["y"]) == (9.0, 7.0)
    assert (lv["obstacles"][0]["x"], lv["obstacles"][0]["y"]) == (5.0, 4.0)


def test_irsim_multi_objects_world_outside_obstacles_and_seeded_random_robots():
    r = irsim("multi_objects_world.yaml")
    lv = r.level
    assert lv["obstacles"] == [{"id": "o1", "x": 4.0, "y": 8.0, "radius": 0.4}]
    left_out = [w for w in r.warnings if w.endswith("lies outside the 10 x 10 world, left out")]
    assert len(left_out) == 9
    assert warned(r, "obstacle[0].state") == ["obstacle[0].state: 11 values for 10 objects: the last one is "
                                              "ignored (as in IR-SIM)"]
    assert len(lv["robots"]) == 6
    random = lv["robots"][2:]
    for rob in random:  # IR-SIM's default range: the world inset by 0.5
        assert 0.5 <= rob["x"] <= 9.5 and 0.5 <= rob["y"] <= 9.5
    pts = np.array([[rob["x"], rob["y"]] for rob in random])
    d = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
    assert d[np.triu_indices(4, 1)].min() >= 1.0  # min_distance
    again = irsim("multi_objects_world.yaml").level
    other = irsim("multi_objects_world.yaml", seed=1).level
    assert again == lv
    assert other["robots"][:2] == lv["robots"][:2] and other["robots"][2:] != lv["robots"][2:]


def test_irsim_random_obstacles_are_seeded_and_clear_of_the_robot():
    r = irsim("random_obstacle.yaml")
    lv = r.level
    assert [o.get("shape", "circle") for o in lv["obstacles"]] == ["polygon"] * 10 + ["circle"] * 10
    import shapely.geometry as sg

    robot = lv["robots"][0]
    # the 4.6 x 1.6 car (wheelbase 3, rear axle at the state): a disc over it, at its centre 1.5 ahead
    assert robot["radius"] == pytest.approx(math.hypot(2.3, 0.8), abs=1e-9)
    assert (robot["x"], robot["y"]) == pytest.approx((6.5, 5.0), abs=1e-9)
    assert (lv["homes"][0]["x"], lv["homes"][0]["y"]) == (robot["x"], robot["y"])
    assert len(warned(r, "robot[0].shape")) == 1 and len(warned(r, "robot[0].sensors")) == 1
    for o in lv["obstacles"]:
        if o.get("shape") == "polygon":
            poly = sg.Polygon(o["points"])
            assert poly.is_valid and poly.area > 0 and 4 <= len(o["points"]) <= 5
            assert poly.distance(sg.Point(robot["x"], robot["y"])) >= robot["radius"]
        else:
            assert 10 <= o["x"] <= 40 and 10 <= o["y"] <= 40 and o["radius"] == 0.4
    assert irsim("random_obstacle.yaml").level == lv
    assert irsim("random_obstacle.yaml", seed=7).level["obstacles"] != lv["obstacles"]


@pytest.mark.parametrize("seed", [0, 2])
def test_imported_random_obstacle_world_passes_check(capsys, tmp_path, seed):
    """The random obstacles keep the robot's home, goal and the straight line between them clear
    by its radius + CLEARANCE_MARGIN: the imported level passes `pfarena check` (no contact, a
    trip). Before, seeds 0 and 2 (of 0-9: also 5, 8 and 9) left the 2.4-radius car stalled in a
    cluster across its way."""
    from pfarena.formats.irsim import CLEARANCE_MARGIN

    out = tmp_path / "ro.json"
    code, _, err = run(capsys, "import", IRSIM / "random_obstacle.yaml", "-o", out, "--seed", seed)
    assert code == 0, err
    import shapely.geometry as sg

    d = json.loads(out.read_text())
    rob, goal = d["robots"][0], d["goals"][0]
    route = sg.LineString([(rob["x"], rob["y"]), (goal["x"], goal["y"])])
    for o in d["obstacles"][10:]:  # the random circles
        assert route.distance(sg.Point(o["x"], o["y"])) >= o["radius"] + rob["radius"] + CLEARANCE_MARGIN - 1e-9
    code, text, err = run(capsys, "check", out, "--steps", 600, "--no-progress")
    assert code == 0, text + err
    assert "PASS: 3 of 3 rules hold" in text


def test_random_obstacles_keep_a_passage_between_them_where_the_range_has_room():
    """A sparse random group: every two obstacles at least the robot's diameter + margin apart."""
    from pfarena.formats.irsim import CLEARANCE_MARGIN

    doc = ("world: {width: 40, height: 40}\n"
           "robot: {shape: {name: circle, radius: 0.5}, state: [2, 2, 0], goal: [38, 38, 0]}\n"
           "obstacle:\n  - number: 8\n    distribution: {name: random}\n    shape: {name: circle, radius: 1}\n")
    r = read_irsim(doc.encode(), name="sparse", seed=3)
    pts = np.array([[o["x"], o["y"]] for o in r.level["obstacles"]])
    d = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))[np.triu_indices(len(pts), 1)]
    assert d.min() - 2.0 >= 2 * 0.5 + CLEARANCE_MARGIN
    assert not [w for w in r.warnings if "crowded" in w]


def test_random_polygon_is_simple_and_within_twice_the_average_radius():
    import shapely.geometry as sg

    rng = np.random.default_rng(3)
    for _ in range(200):
        pts = random_polygon(rng, [0, 0, 10, 10], [0.5, 2], [0, 1], [0, 1], [3, 9])
        poly = sg.Polygon(pts)
        assert poly.is_valid and 3 <= len(pts) <= 8
        c = poly.centroid
        assert max(math.hypot(x - c.x, y - c.y) for x, y in pts) < 2 * 2 * 2


def test_irsim_parts_outside_the_world_are_cut_off_with_a_warning():
    doc = (b"world: {width: 10, height: 10}\nrobot: {kinematics: {name: omni}, state: [1, 1], goal: [2, 2]}\n"
           b"obstacle:\n  - shape: {name: rectangle, length: 4, width: 2}\n    state: [9, 5, 0]\n"
           b"  - shape: {name: linestring, vertices: [[-2, 8], [12, 8]]}\n    state: [0, 0, 0]\n"
           b"  - shape: {name: circle, radius: 1}\n    state: [10.5, 2, 0]\n")
    r = read_irsim(doc, validate=False)
    rect, line, cap = r.level["obstacles"]
    assert sorted(map(tuple, rect["points"])) == [(7.0, 4.0), (7.0, 6.0), (10.0, 4.0), (10.0, 6.0)]
    assert line["points"] == [[0.0, 8.0], [10.0, 8.0]]
    assert cap["shape"] == "polygon" and max(p[0] for p in cap["points"]) == 10.0
    assert len(r.warnings) == 3 and all("obstacle[" in w for w in r.warnings)


# ------------------------------------------------------------------------------------------------
# Tiled
# ------------------------------------------------------------------------------------------------


def test_tiled_circles_map_y_down_top_left_rotation_class_and_type():
    r = tiled("circles.tmj")
    lv = r.level
    assert lv["world"] == {"width": 20.0, "height": 15.0}  # 20 x 15 tiles, one unit per tile
    assert lv["name"] == "warehouse-circles" and lv["field"] == {"beta": 1.5} and lv["controller"] == {"mode": "switch"}
    pillar, turned, post = lv["obstacles"]
    assert pillar == {"id": "pillar", "x": 10.0, "y": 9.0, "radius": 1.0}  # top-left (144, 80) px, 32 px wide
    assert turned == {"id": "turned", "x": 3.0, "y": 4.0, "radius": 1.0}  # turned 90 deg clockwise about its corner
    assert post == {"id": "post", "x": 15.0, "y": 3.0, "radius": 0.5}
    scout, carrier = lv["robots"]
    assert scout == {"id": "scout", "x": 2.0, "y": 2.5, "radius": 0.25, "battery": 80.0, "goal": "dock", "home": "base"}
    assert carrier["radius"] == 0.3 and (carrier["x"], carrier["y"]) == (2.0, 9.0)  # "class": "robot" (Tiled 1.9)
    assert [p["id"] for p in lv["goals"]] == ["dock", "shelf"]
    assert lv["chargers"] == [{"id": "plug", "x": 9.0, "y": 2.0}]  # a rectangle's centre
    assert [w.split(":")[0] for w in r.warnings] == ["properties[3]", "layers[0]", "layers[1].layers[2].objects[4]",
                                                     "layers[1].layers[1].objects[1]"]
    assert read_tiled((TILED / "circles.tmj").read_bytes(), units_per_pixel=0.5).level["world"] == \
        {"width": 160.0, "height": 120.0}


def test_tiled_walls_map_polygons_segments_and_clipping():
    r = tiled("walls.tmj")
    obs = {o["id"]: o for o in r.level["obstacles"]}
    assert obs["corner"]["points"] == [[3.0, 13.0], [6.0, 13.0], [6.0, 12.0], [4.0, 12.0], [4.0, 10.0], [3.0, 10.0]]
    assert obs["fence"] == {"id": "fence", "shape": "segment", "points": [[14.0, 15.0], [14.0, 9.0], [17.0, 9.0]],
                            "thickness": 0.2}
    assert obs["kerb"]["thickness"] == 0.1
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    want = [(10 + (dx * c - dy * s) / 32, 11 - (dx * s + dy * c) / 32) for dx, dy in ((0, 0), (64, 0), (64, 32), (0, 32))]
    assert np.allclose(obs["crate"]["points"], want, atol=1e-9)
    assert len(obs["pond"]["points"]) == 32 and len(warned(r, "layers[0].objects[4]")) == 1
    assert max(p[0] for p in obs["ledge"]["points"]) == 24.0 and len(warned(r, "layers[0].objects[5]")) == 1
    assert r.level["description"].startswith("Walls")


# ------------------------------------------------------------------------------------------------
# round trips
# ------------------------------------------------------------------------------------------------


def test_tiled_round_trip_gives_the_same_level(paper_level):
    for ppu in (32, 10):
        doc = to_tiled(paper_level, pixels_per_unit=ppu)
        back = read_tiled(json.dumps(doc).encode())
        assert not back.warnings
        assert parse_level(back.level) == paper_level
    with_schema = dataclasses.replace(paper_level, schema="../pfarena/data/level.schema.json")
    assert parse_level(read_tiled(json.dumps(to_tiled(with_schema)).encode()).level) == with_schema
    imported = parse_level(irsim("collision_avoidance.yaml").level)
    assert parse_level(read_tiled(json.dumps(to_tiled(imported)).encode()).level) == imported


def test_tiled_round_trip_of_polygons_and_segments(paper_level):
    shapes = [
        {"id": "p1", "shape": "polygon", "points": [[6.0, 6.0], [9.5, 6.0], [9.5, 7.25], [7.0, 7.25], [7.0, 10.1]]},
        {"id": "w1", "shape": "segment", "points": [[10.0, 1.0], [10.0, 4.5], [12.3, 4.5]], "thickness": 0.25},
    ]
    level = parse_level({**paper_level.to_dict(), "obstacles": shapes})
    back = read_tiled(json.dumps(to_tiled(level, pixels_per_unit=7)).encode())
    assert back.level["obstacles"] == shapes and not back.warnings
    assert parse_level(back.level) == level


def test_tiled_round_trip_with_shapes_through_the_loader(tmp_path, capsys):
    lv = parse_level(tiled("walls.tmj").level)
    assert parse_level(read_tiled(json.dumps(to_tiled(lv)).encode()).level) == lv


def test_irsim_export_imports_back_to_the_same_robots_goals_and_obstacles(paper_level, tmp_path, capsys):
    shapes = [{"id": "p1", "shape": "polygon", "points": [[6.0, 6.0], [9.5, 6.0], [9.5, 7.25], [7.0, 7.25]]},
              {"id": "w1", "shape": "segment", "points": [[10.0, 1.0], [10.0, 4.5], [12.3, 4.5]], "thickness": 0.3}]
    src = tmp_path / "lv.json"
    src.write_text(json.dumps({**paper_level.to_dict(), "obstacles": paper_level.to_dict()["obstacles"] + shapes}))
    code, out, err = run(capsys, "export", src, "--to", "irsim")
    assert code == 0 and "5 robots, 7 obstacles" in out
    assert "homes: IR-SIM robots have a start and a goal, not a home" in err and "chargers:" in err
    code, _, err = run(capsys, "import", tmp_path / "lv.yaml", "-o", tmp_path / "back.json", "--thickness", "0.3")
    assert code == 0 and err.count("behavior: no equivalent") == 5
    a, b = load_level(src), load_level(tmp_path / "back.json")
    assert b.obstacles == a.obstacles
    assert [(r.x, r.y, r.radius) for r in b.robots] == [(r.x, r.y, r.radius) for r in a.robots]
    assert {(g.x, g.y) for g in b.goals} == {(g.x, g.y) for g in a.goals}
    assert (b.controller.max_step, b.controller.arrival_radius, b.run.dt, b.run.frame_every) == \
        (a.controller.max_step, a.controller.arrival_radius, a.run.dt, a.run.frame_every)


IRSIM_PROBE = """
import json, sys, warnings
warnings.filterwarnings("ignore")
import matplotlib
matplotlib.use("Agg")
import numpy as np
import irsim
out = []
for path in sys.argv[1:]:
    env = irsim.make(path, display=False)
    for _ in range(3):
        env.step()
    robots = [{"start": np.asarray(r._init_state).ravel()[:2].tolist(), "goal": np.asarray(r.goal).ravel()[:2].tolist()}
              for r in env.robot_list]
    obstacles = [np.asarray(o.geometry.exterior.coords if o.geometry.geom_type == "Polygon" else o.geometry.coords).tolist()
                 for o in env.obstacle_list]
    out.append({"robots": robots, "obstacles": obstacles})
print("PROBE " + json.dumps(out))
"""


def irsim_itself(*paths) -> list[dict]:
    """Load worlds in IR-SIM (in a subprocess: it sets up its own logging and plotting), step them,
    and return where it put each robot's start and goal and each obstacle's outline."""
    import sys

    proc = subprocess.run([sys.executable, "-c", IRSIM_PROBE, *map(str, paths)], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    line = next(x for x in proc.stdout.splitlines() if x.startswith("PROBE "))
    return json.loads(line[len("PROBE "):])


def same_obstacle(ours: dict, outline: list) -> bool:
    pts = np.array(outline)
    if "shape" not in ours:  # IR-SIM draws a circle as a buffered point
        centre = pts[:-1].mean(axis=0)
        return np.allclose(centre, [ours["x"], ours["y"]], atol=1e-6) and \
            np.allclose(np.hypot(*(pts - centre).T), ours["radius"], atol=1e-6)
    ring = pts[:-1] if ours["shape"] == "polygon" else pts
    return ring.shape == np.shape(ours["points"]) and np.allclose(ring, ours["points"], atol=1e-8)


@pytest.mark.skipif(importlib.util.find_spec("irsim") is None, reason="IR-SIM is not installed (pip install ir-sim)")
def test_irsim_itself_places_the_sample_worlds_where_the_import_does(tmp_path, paper_level, capsys):
    """IR-SIM loads every sample world, and its robots, goals and fixed obstacles sit where the
    import puts them (random placements differ: the generators are not the same)."""
    quirk = tmp_path / "quirk.yaml"  # a polygon with no state: IR-SIM's default state moves it by (1, 1)
    quirk.write_text("world: {width: 10, height: 10, offset: [2, -1]}\n"
                     "robot: [{kinematics: {name: omni}, state: [3, 0, 0], goal: [11, 8, 0]}]\n"
                     "obstacle:\n  - shape: {name: polygon, vertices: [[4.5, 4.5], [5.5, 4.5], [5.5, 5.5], [4.5, 5.5]]}\n"
                     "  - {shape: {name: rectangle, length: 1.5, width: 1.2}, state: [8, 4, 1]}\n"
                     "  - {number: 3, distribution: {name: circle, center: [7, 4], radius: 3}, shape: {name: circle, radius: 0.3}}\n")
    samples = sorted(IRSIM.glob("*.yaml"))
    theirs = irsim_itself(*samples, quirk)
    assert len(theirs) == len(samples) + 1
    for path, world in zip(samples + [quirk], theirs):
        ours = read_irsim(path.read_bytes())
        lv = ours.level
        off = (2, -1) if path == quirk else (0, 0)
        fixed = path.name not in ("multi_objects_world.yaml", "random_obstacle.yaml")
        robots = world["robots"] if fixed else world["robots"][:2]
        # the car's disc sits at its rectangle's centre, 1.5 ahead of IR-SIM's state (its rear axle)
        ahead = (1.5, 0) if path.name == "random_obstacle.yaml" else (0, 0)
        for home, goal, them in zip(lv["homes"], lv["goals"], robots):
            assert np.allclose([home["x"] + off[0] - ahead[0], home["y"] + off[1]], them["start"], atol=1e-8), path.name
            assert np.allclose([goal["x"] + off[0], goal["y"] + off[1]], them["goal"], atol=1e-8), path.name
        if path.name == "random_obstacle.yaml":
            continue
        outlines = [[[x - off[0], y - off[1]] for x, y in o] for o in world["obstacles"]]
        for o in lv["obstacles"]:
            assert any(same_obstacle(o, outline) for outline in outlines), (path.name, o["id"])
    # and a world pfarena exports runs in IR-SIM with the same obstacles and goals
    shapes = [{"id": "p1", "shape": "polygon", "points": [[6.0, 6.0], [9.5, 6.0], [9.5, 7.25], [7.0, 7.25]]},
              {"id": "w1", "shape": "segment", "points": [[10.0, 1.0], [10.0, 4.5], [12.3, 4.5]], "thickness": 0.3}]
    src = tmp_path / "lv.json"
    src.write_text(json.dumps({**paper_level.to_dict(), "obstacles": paper_level.to_dict()["obstacles"] + shapes}))
    assert run(capsys, "export", src, "--to", "irsim")[0] == 0
    (world,) = irsim_itself(tmp_path / "lv.yaml")
    lv = load_level(src)
    assert len(world["robots"]) == 5 and len(world["obstacles"]) == 7
    for o, outline in zip(lv.obstacles, world["obstacles"]):
        assert same_obstacle(o.to_json(), outline), o.id
    assert all(np.allclose(r["start"], [rb.x, rb.y]) for r, rb in zip(world["robots"], lv.robots))


def test_exported_map_is_read_by_pytiled_parser(tmp_path, capsys):
    pytiled_parser = pytest.importorskip("pytiled_parser")
    out = tmp_path / "paper.tmj"
    code, stdout, _ = run(capsys, "export", PAPER, "--to", "tiled", "-o", out)
    assert code == 0 and "13 objects in 5 layers" in stdout
    m = pytiled_parser.parse_map(out)
    layers = {layer.name: layer for layer in m.layers}
    assert [o.name for o in layers["robots"].tiled_objects] == ["r1", "r2", "r3", "r4", "r5"]
    assert all(type(o).__name__ == "Ellipse" for o in layers["obstacles"].tiled_objects)
    assert all(type(o).__name__ == "Point" for o in layers["goals"].tiled_objects)
    assert m.properties["field.beta"] == 1.5


@pytest.mark.skipif(shutil.which("tiled") is None, reason="Tiled is not installed (apt-get install tiled)")
def test_tiled_itself_opens_and_resaves_the_exported_map(tmp_path, capsys):
    """Tiled reads the map and writes it again; the re-saved map imports as the same level."""
    out = tmp_path / "paper.tmj"
    assert run(capsys, "export", PAPER, "--to", "tiled", "-o", out)[0] == 0
    resaved = tmp_path / "resaved.tmj"
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen"}
    subprocess.run(["tiled", "--export-map", "json", str(out), str(resaved)], check=True, env=env,
                   capture_output=True, timeout=60)
    code, _, err = run(capsys, "import", resaved, "-o", tmp_path / "back.json")
    assert code == 0 and err == ""
    assert load_level(tmp_path / "back.json") == load_level(PAPER)


# ------------------------------------------------------------------------------------------------
# the command line
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bad_sources_fail_with_one_line_naming_the_path(name, tmp_path, capsys):
    out = tmp_path / "out.json"
    code, stdout, err = run(capsys, "import", BAD / name, "-o", out)
    assert code == 2 and stdout == "" and err.count("\n") == 1
    assert err.startswith(f"pfarena: error: {BAD / name}: ") and EXPECTED[name] in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_expected_lists_every_bad_source():
    assert sorted(EXPECTED) == sorted(p.name for p in BAD.glob("bad_*"))


def test_import_cli_writes_validated_level_and_warnings(tmp_path, capsys):
    out = tmp_path / "ca.json"
    code, stdout, err = run(capsys, "import", IRSIM / "collision_avoidance.yaml", "-o", out, "--seed", "3")
    assert code == 0
    assert stdout.startswith(f"{out}: imported from ") and "10 robots, 10 homes, 10 goals" in stdout
    lines = err.splitlines()
    assert len(lines) == 8 and all(line.startswith("pfarena: warning: irsim: ") for line in lines)
    assert "pfarena: warning: irsim: robot[0].plot: no equivalent in pfarena, ignored" in lines
    assert load_level(out).notes["import"].endswith("(seed 3).")
    before = out.read_bytes()
    code, _, err = run(capsys, "import", IRSIM / "robot_world.yaml", "-o", out)
    assert code == 2 and "exists (pass --overwrite" in err and out.read_bytes() == before
    assert run(capsys, "import", IRSIM / "robot_world.yaml", "-o", out, "--overwrite")[0] == 0
    assert len(load_level(out).robots) == 1
    code, _, err = run(capsys, "import", tmp_path / "map.tmx", "-o", tmp_path / "x.json")
    assert code == 2 and "save it from Tiled as a JSON map" in err


def test_imported_level_passes_through_every_command(tmp_path, capsys):
    lvl = tmp_path / "circles.json"
    assert run(capsys, "import", TILED / "circles.tmj", "-o", lvl)[0] == 0
    assert run(capsys, "validate", lvl)[1] == f"{lvl}: ok\n"
    steps = ("--steps", "30")
    assert run(capsys, "play", lvl, *steps, "--frames", tmp_path / "frames", "--every", "10")[0] == 0
    assert len(list((tmp_path / "frames").glob("*.png"))) >= 3
    assert run(capsys, "check", lvl, *steps, "--no-progress")[0] in (0, 1)  # 1: no trip in 30 steps
    assert run(capsys, "report", lvl, *steps, "--out", tmp_path / "rep", "--no-compare", "--no-progress")[0] == 0
    assert run(capsys, "level", "render", lvl, "--png", tmp_path / "lv.png")[0] == 0
    assert run(capsys, "level", "set", lvl, "field.beta", "2")[0] == 0
    assert run(capsys, "sweep", lvl, "--set", "field.beta=1,2", "--steps", "20", "--out", tmp_path / "sw",
               "--workers", "1", "--no-plots", "--no-progress")[0] == 0
    assert run(capsys, "export", lvl, "--to", "tiled")[0] == 0 and lvl.with_suffix(".tmj").exists()


@pytest.mark.parametrize("source", sorted(IRSIM.glob("*.yaml")) + sorted(TILED.glob("*.tmj")), ids=lambda p: p.name)
def test_imported_levels_validate_and_play(source, tmp_path, capsys):
    from pfarena.sim import Simulation

    out = tmp_path / "lv.json"
    assert run(capsys, "import", source, "-o", out)[0] == 0
    lv = load_level(out)
    sim = Simulation(lv)
    for snap in sim.run(100):
        pass
    assert np.isfinite(sim.positions).all()


@pytest.mark.parametrize("name", sorted(p.name for p in IRSIM.glob("*.yaml")))
def test_every_irsim_sample_imports(name):
    r = irsim(name)
    assert r.level["robots"] and len(r.level["homes"]) == len(r.level["robots"])
    lv = parse_level(r.level)
    assert [o.id for o in lv.obstacles] == [o["id"] for o in r.level["obstacles"]]


def test_a_bad_parameter_names_its_source():
    doc = {"type": "map", "orientation": "orthogonal", "width": 10, "height": 10, "tilewidth": 8, "tileheight": 8,
           "properties": [{"name": "field.beta", "type": "float", "value": -2}],
           "layers": [{"type": "objectgroup", "name": kind + "s", "objects": [{"id": i, "x": 8 * i, "y": 8, "point": True}]}
                      for i, kind in enumerate(("robot", "home", "goal"), start=1)]}
    with pytest.raises(FormatError, match=r"^properties\[0\]\.value: must be >= 1e-9, got -2"):
        read_tiled(json.dumps(doc).encode())
    yaml = b"world: {step_time: 0.1}\nrobot: {kinematics: {name: omni}, state: [1, 1], goal: [2, 2], vel_max: [0, 0]}\n"
    with pytest.raises(FormatError, match=r"^robot.vel_max: the robot's top speed must be > 0"):
        read_irsim(yaml)


def test_format_errors_from_python():
    with pytest.raises(FormatError, match=r"^world.width: must be a number > 0, got 0$"):
        import_text(b"world: {width: 0}\nrobot: {state: [1, 1]}\n", "irsim")
    with pytest.raises(FormatError, match="unknown format"):
        import_text(b"{}", "gazebo")
    with pytest.raises(FormatError, match="YAML"):
        import_file(BAD / "bad_syntax.yaml")


def test_a_missing_extra_is_named(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "yaml", None)  # as if PyYAML were not installed
    with pytest.raises(FormatError, match=r"importing needs the 'pyyaml' package: pip install 'pfarena\[import\]'"):
        read_irsim(b"world: {}\n")
    monkeypatch.setitem(sys.modules, "shapely", None)
    with pytest.raises(FormatError, match=r"'shapely' package: pip install 'pfarena\[import\]'"):
        read_tiled(b"{}")
