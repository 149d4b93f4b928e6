"""Polygon and segment obstacles: the clearance geometry, loading, real pymunk shapes that are never
tunnelled or entered, the field around them, and the free-space grid."""

from __future__ import annotations

import numpy as np
import pytest
from test_field import fd_grad  # central differences, shared with the field tests

from pfarena import shapes
from pfarena.level import PAPER_LITERAL, LevelError, load_level, parse_level
from pfarena.sim import Simulation

L_SHAPE = {"id": "p1", "shape": "polygon", "points": [[8, 6], [12, 6], [12, 7], [9, 7], [9, 12], [8, 12]]}
WALL = {"id": "w1", "shape": "segment", "points": [[13, 11], [16, 14], [16, 16]], "thickness": 0.2}


def _level(obstacles, **over):
    d = load_level("levels/paper.json").to_dict()
    d["obstacles"] = obstacles
    lv = parse_level(d)
    return lv.with_overrides(over) if over else lv


@pytest.mark.parametrize("item", [L_SHAPE, WALL])
def test_clearance_normal_is_the_gradient_of_the_clearance(item):
    o = _level([item]).obstacles[0]
    rng = np.random.default_rng(2)
    pts = rng.uniform(5, 18, size=(400, 2))
    c, n = shapes.clearance(o, pts, 0.2)
    fd = fd_grad(lambda p: shapes.clearance(o, p, 0.2)[0], pts)
    # away from the medial axis (where the nearest feature switches) the normal is the gradient
    ok = np.hypot(*(fd - n).T) < 1e-3
    assert ok.mean() > 0.97
    np.testing.assert_allclose(np.hypot(*n.T)[c > -0.19], 1.0, atol=1e-9)


def test_polygon_clearance_values_and_inside():
    o = _level([L_SHAPE]).obstacles[0]
    c, n = shapes.clearance(o, [[10.0, 5.0], [8.5, 9.0], [10.0, 8.0], [9.5, 7.5]], 0.2)
    np.testing.assert_allclose(c, [0.8, -0.7, 0.8, 0.3])  # (9.5, 7.5): 0.5 from both inner edges
    np.testing.assert_allclose(n[0], [0.0, -1.0])
    assert shapes.inside_polygon([[8.5, 9.0], [10.0, 8.0]], o.points).tolist() == [True, False]


def test_triangulation_covers_the_polygon_exactly():
    o = _level([L_SHAPE]).obstacles[0]
    tris = shapes.convex_parts(o.points)
    assert len(tris) == len(o.points) - 2
    assert sum(abs(shapes.polygon_area(t)) for t in tris) == pytest.approx(abs(shapes.polygon_area(o.points)))


def test_shaped_obstacles_load_round_trip_and_fail_clearly():
    lv = _level([L_SHAPE, WALL, {"id": "o1", "x": 5.0, "y": 14.0, "radius": 1.0}])
    assert [o.shape for o in lv.obstacles] == ["polygon", "segment", "circle"]
    assert parse_level(lv.to_dict()) == lv
    assert lv.to_dict()["obstacles"][:2] == [L_SHAPE, WALL]
    bad = [({**L_SHAPE, "shape": "polgon"}, "obstacles[0].shape: must be one of circle, polygon, segment"),
           ({**L_SHAPE, "points": [[1, 1], [5, 3], [1, 3], [3, 1]]}, "obstacles[0].points: the polygon's edges cross"),
           ({**L_SHAPE, "points": [[1, 1], [2, 2]]}, "obstacles[0].points: must be an array of at least 3"),
           ({**WALL, "thickness": 0}, "obstacles[0].thickness: must be >="),
           ({**WALL, "points": [[1, 1], [1, 1]]}, "obstacles[0].points[1]: repeats the point before it"),
           ({**WALL, "points": [[1, 1], [25, 1]]}, "obstacles[0].points[1]: point at (25, 1) lies outside")]
    for item, msg in bad:
        with pytest.raises(LevelError) as e:
            _level([item])
        assert str(e.value).startswith(msg), str(e.value)
    # a robot starting inside the L is refused; one beside it (inside its bounding circle) is fine
    d = lv.to_dict()
    d["robots"][0].update(x=8.5, y=9.0)
    with pytest.raises(LevelError, match="overlaps obstacle 'p1'"):
        parse_level(d)
    d["robots"][0].update(x=10.5, y=9.5)
    parse_level(d)


@pytest.mark.parametrize("item,start,velocity", [
    ({"id": "t", "shape": "polygon", "points": [[10, 5], [10.06, 5], [10.06, 15], [10, 15]]}, (2.0, 10.0), (200.0, 0.0)),
    ({"id": "w", "shape": "segment", "points": [[10, 5], [10, 15]], "thickness": 0.04}, (2.0, 10.0), (200.0, 0.0)),
    ({"id": "w", "shape": "segment", "points": [[4, 4], [16, 16]], "thickness": 0.04}, (14.0, 6.0), (-150.0, 150.0)),
])
def test_thin_shapes_are_never_tunnelled_or_entered(make_level, item, start, velocity):
    """A robot driven far faster than max_step/dt with an unlimited actuator (the literal
    controller) at a thin polygon or wall stops at it: never past it, never inside it."""
    from pfarena import physics as P

    lv = make_level({**PAPER_LITERAL, "controller.max_step": 20.0, "physics.max_force": 1e9},
                    robots=[{"id": "r1", "x": start[0], "y": start[1], "radius": 0.1, "battery": 100}],
                    obstacles=[item])
    o = lv.obstacles[0]
    w = P.World(lv)
    side0 = np.sign(shapes.clearance(o, [start], 0.0)[1][0] @ np.asarray(velocity))
    for _ in range(10):
        w.step(np.array([velocity]))
        p = w.positions
        c, n = shapes.clearance(o, p, 0.0)
        assert c[0] > -0.5 * 0.1, (c, p)  # the centre never gets inside, even by half a radius
        assert np.sign(n[0] @ np.asarray(velocity)) == side0  # still on the side it came from
    episodes = {k: e["episodes"] for k, e in w.contacts.stats().items()}
    assert episodes == {"robot_robot": 0, "robot_obstacle": 1, "robot_wall": 0}


def test_robots_pass_shaped_obstacles_without_contact():
    lv = _level([L_SHAPE, WALL, {"id": "o1", "x": 5.0, "y": 14.0, "radius": 1.0}])
    sim = Simulation(lv)
    for _ in range(1500):
        sim.step()
    t = sim.metrics()["totals"]
    assert t["contacts"] == 0
    assert t["trips"] >= 10


def test_the_free_space_grid_blocks_shapes_not_their_bounding_circles():
    from pfarena.navgrid import NavGrid

    lv = _level([L_SHAPE])
    g = NavGrid(lv)
    j, i = g.cell_of(np.array([[8.5, 9.0], [11.0, 10.0], [10.5, 8.5]]))
    # inside the L is blocked; the L's open corner (inside its bounding circle) is free
    assert g.blocked[j, i].tolist() == [True, False, False]


def test_the_field_view_includes_shaped_obstacles():
    lv = _level([L_SHAPE])
    sim = Simulation(lv)
    u_near, u_far = sim.potential(0, [[10.0, 5.6], [3.0, 15.0]])
    assert u_near > u_far + 1.0


def test_the_json_schema_knows_the_shapes():
    import jsonschema

    from pfarena.level import json_schema

    d = _level([L_SHAPE, WALL, {"id": "o1", "x": 5.0, "y": 14.0, "radius": 1.0}]).to_dict()
    jsonschema.validate(d, json_schema())
    d["obstacles"][1] = {k: v for k, v in WALL.items() if k != "thickness"}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(d, json_schema())


def test_three_collinear_corners_leave_no_empty_triangle(make_level):
    """A notch whose corners line up with a third: the triangles cover the polygon, none has zero
    area, and the level loads and runs (its thinnest size is not 0)."""
    pts = [[12, 3], [15, 3], [15, 6], [13.5, 4.5], [12, 6]]
    tris = shapes.convex_parts(pts)
    areas = [abs(shapes.polygon_area(t)) for t in tris]
    assert min(areas) > 0 and sum(areas) == pytest.approx(abs(shapes.polygon_area(pts)))
    lv = make_level(obstacles=[{"id": "notch", "shape": "polygon", "points": pts}])
    assert shapes.thin_size(lv.obstacles[0]) > 0
    sim = Simulation(lv, seed=0)
    for _ in range(5):
        sim.step()
