"""The level loader: every level in levels/ loads; every bad level in tests/levels/ fails with
its expected one-line message; the JSON reader is strict; limits come before expensive work;
nothing that passes validation can crash the physics engine; `pfarena validate`; the docs."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import textwrap

import pytest
from conftest import BAD, BAD_LEVELS, EXPECTED, GOOD_LEVELS, REPO  # noqa: E402  (shared with test_schema/test_level)

import pfarena.level as L
from pfarena.cli import main
from pfarena.level import LevelError, load_level, parse_json_text, parse_level


def _base() -> dict:
    return json.loads((BAD.parent.parent / "levels" / "paper.json").read_text(encoding="utf-8"))


def _err(data) -> LevelError:
    with pytest.raises(LevelError) as info:
        parse_level(data)
    return info.value


def _one_line_with_path(e: LevelError) -> None:
    text = str(e)
    assert "\n" not in text and "\r" not in text
    assert text.startswith(f"{e.path or '$'}: ")


# -- the corpora ---------------------------------------------------------------------------


@pytest.mark.parametrize("path", GOOD_LEVELS, ids=lambda p: str(p.relative_to(REPO)))
def test_every_level_loads_and_round_trips(path):
    level = load_level(path)
    again = parse_level(json.loads(L.dumps_level(level)))
    assert again == level


def test_every_bad_level_has_an_expected_error():
    assert BAD_LEVELS, "no bad levels found"
    assert set(EXPECTED) == {p.name for p in BAD_LEVELS}


@pytest.mark.parametrize("path", BAD_LEVELS, ids=lambda p: p.name)
def test_bad_level_fails_with_its_message(path):
    with pytest.raises(LevelError) as info:
        load_level(path)
    assert str(info.value) == EXPECTED[path.name]["error"]
    _one_line_with_path(info.value)


@pytest.mark.parametrize("path", BAD_LEVELS, ids=lambda p: p.name)
def test_collect_mode_starts_with_the_strict_error(path):
    found = L.validate_file(path)
    assert [str(e) for e in found] == [EXPECTED[path.name]["error"]]  # one problem each, no follow-on noise


def test_collect_mode_lists_every_problem_in_order():
    # several independent problems: each entity or parameter is reported, the rest still checked
    found = [str(e) for e in L.validate_file(BAD / "multi_problem.json")]
    assert found == [
        "nmae: unknown key (did you mean 'name'?)",
        "obstacles[0].radius: must be >= 0.001, got -1",
        "robots[1].battery: must be <= 100, got 150",
        "goals[1].id: duplicate id 'r1' (already used at robots[0].id)",
        "robots[2].goal: no goal has id 'gaol' (did you mean 'goal'?)",
        "physics.frction: unknown key (did you mean 'friction'?)",
        "physics.robot_mass: must be >= 1e-6, got -1",
        "run.dt: must be >= 1e-6, got 0",
        # geometry of what did parse, named by the entities' places in the file
        "robots[0]: robot 'r1' overlaps obstacle 'o2' (obstacles[1]) at its start",
        "robots[4]: robot 'r5' overlaps robot 'r4' (robots[3]) at its start",
        "homes[0]: home 'h' lies inside obstacle 'o2' (obstacles[1])",
    ]
    assert [str(e) for e in L.validate_file(BAD / "multi_problem.json", limit=3)] == found[:3]
    with pytest.raises(LevelError) as info:
        load_level(BAD / "multi_problem.json")
    assert str(info.value) == found[0]


_JUNK = [None, True, -1, 0, 1e308, -1e-9, 2.5, "", "x", "r1", [], [1], {}, {"id": "z"}, "a" * 100]


def _mutations(n: int):
    import random

    rng = random.Random(1234)
    for _ in range(n):
        data = _base()
        for _ in range(rng.randint(1, 4)):
            # walk to a random container and replace, delete or add a key / element
            node, path = data, []
            while isinstance(node, (dict, list)) and node and rng.random() < 0.75:
                key = rng.choice(list(node)) if isinstance(node, dict) else rng.randrange(len(node))
                if not isinstance(node[key], (dict, list)):
                    break
                node, path = node[key], path + [key]
            if isinstance(node, dict) and node:
                key = rng.choice(list(node))
                op = rng.random()
                if op < 0.4:
                    node[key] = rng.choice(_JUNK)
                elif op < 0.7:
                    del node[key]
                else:
                    node[key + "_"] = rng.choice(_JUNK)
            elif isinstance(node, list) and node:
                i = rng.randrange(len(node))
                node[i] = copy.deepcopy(rng.choice(_JUNK + [node[0]]))
        yield data


def test_collect_mode_agrees_with_strict_mode_on_random_damage():
    kinds = set()
    for data in _mutations(400):
        found = L.validate_level(copy.deepcopy(data))
        try:
            parse_level(copy.deepcopy(data))
        except LevelError as e:
            assert found and str(found[0]) == str(e)
            for f in found:
                _one_line_with_path(f)
            kinds.add(len(found) > 1)
        else:
            assert found == []
    assert kinds == {True, False}  # both single- and multi-problem cases were exercised


def test_collect_mode_on_valid_levels_is_empty():
    for path in GOOD_LEVELS:
        assert L.validate_file(path) == []


# -- strict JSON ---------------------------------------------------------------------------


def test_duplicate_key_names_path_line_and_column():
    text = '{\n  "robots": [\n    {"id": "a", "x": 1,\n     "x": 2}\n  ]\n}'
    with pytest.raises(LevelError) as info:
        parse_json_text(text)
    e = info.value
    assert e.path == "robots[0].x"
    assert (e.line, e.column) == (4, 6)
    assert "duplicate key 'x'" in str(e)


def test_duplicate_key_spelled_with_an_escape_is_found():
    with pytest.raises(LevelError) as info:
        parse_json_text('{"world": {"w\\u0069dth": 1, "width": 2}}')
    assert info.value.path == "world.width" and (info.value.line, info.value.column) == (1, 29)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e999", "-1e400", "1" * 400, "1" * 5000])
def test_non_finite_and_overflowing_literals_are_refused(literal):
    with pytest.raises(LevelError) as info:
        parse_json_text('{"a": {"b": [0, %s]}}' % literal)
    assert info.value.path == "a.b[1]"
    assert (info.value.line, info.value.column) == (1, 17)


def test_malformed_json_names_where():
    with pytest.raises(LevelError) as info:
        parse_json_text('{"world": {"width": 20 "height": 20}}')
    e = info.value
    assert e.path == "world.width" and (e.line, e.column) == (1, 24)
    assert "malformed JSON" in str(e)


def test_not_utf8_names_line_and_column():
    with pytest.raises(LevelError) as info:
        parse_json_text(b'{\n "name": "caf\xe9"}')
    assert (info.value.line, info.value.column) == (2, 14)
    assert "not UTF-8" in str(info.value)


def test_a_utf8_bom_is_accepted():
    text = (REPO / "levels" / "paper.json").read_bytes()
    assert parse_level(parse_json_text(b"\xef\xbb\xbf" + text)) == load_level(REPO / "levels" / "paper.json")


@pytest.mark.parametrize("opener", ["[", '{"a":'])
def test_deep_nesting_is_an_error_not_a_recursion_error(opener):
    text = opener * 200_000
    with pytest.raises(LevelError) as info:
        parse_json_text(text)
    assert f"nesting deeper than {L.MAX_NESTING}" in str(info.value)
    assert info.value.line == 1


@pytest.mark.parametrize("inner", ["[1]", '{"k": 1}'])
def test_nesting_limit_is_exact(inner):
    def nest(depth):  # a level whose notes hold a value nested `depth` levels from the root
        return '{"notes": {"n": ' + "[" * (depth - 3) + inner + "]" * (depth - 3) + "}}"

    data = parse_json_text(nest(L.MAX_NESTING))
    assert L._depth(data, 99) == L.MAX_NESTING
    assert "nesting" not in str(_err(data))  # python data at the limit passes the same check
    with pytest.raises(LevelError, match="nesting deeper than"):
        parse_json_text(nest(L.MAX_NESTING + 1))
    deeper = {"notes": {"n": [data["notes"]["n"]]}}
    assert "nesting deeper than" in str(_err(deeper))


def test_unbalanced_shallow_brackets_are_malformed_not_deep():
    with pytest.raises(LevelError, match="malformed JSON"):
        parse_json_text("[{" * 10 + "]" * 40)


def test_deeply_nested_python_data_is_an_error():
    deep: list = []
    for _ in range(100_000):
        deep = [deep]
    data = _base()
    data["notes"] = {"x": deep}
    assert "nesting deeper" in str(_err(data))


def test_brackets_inside_strings_do_not_count_as_nesting():
    data = _base()
    data["description"] = "[" * 1000 + "{" * 1000
    level = parse_level(parse_json_text(json.dumps(data)))
    assert level.description.startswith("[[[")


# -- values --------------------------------------------------------------------------------


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf"), 10**400, True, None, "1", [1]])
def test_python_values_are_checked_like_json(value):
    data = _base()
    data["robots"][0]["radius"] = value
    e = _err(data)
    assert e.path == "robots[0].radius"
    _one_line_with_path(e)


@pytest.mark.parametrize("override", [{"physics.robot_mass": -1.0}, {"physics.robot_mass": float("nan")},
                                      {"run.dt": 0}, {"physics.solver_iterations": 0}, {"physics.friction": -1},
                                      {"physics.elasticity": float("inf")}, {"controller.max_step": True}])
def test_overrides_are_validated(paper_level, override):
    with pytest.raises(LevelError) as info:
        paper_level.with_overrides(override)
    assert info.value.path == next(iter(override))


def test_unknown_override_suggests(paper_level):
    with pytest.raises(LevelError, match=r"did you mean 'field.beta'"):
        paper_level.with_overrides({"field.betta": 1.0})


def test_schema_key_is_accepted_and_kept_on_save(tmp_path):
    data = _base()
    data["$schema"] = "../pfarena/data/level.schema.json"
    level = parse_level(data)
    assert level.schema == "../pfarena/data/level.schema.json"
    L.save_level(level, tmp_path / "a.json")
    saved = json.loads((tmp_path / "a.json").read_text(encoding="utf-8"))
    assert next(iter(saved)) == "$schema" and saved["$schema"] == data["$schema"]
    assert load_level(tmp_path / "a.json") == level
    assert "$schema" not in parse_level(_base()).to_dict()


def test_messages_stay_on_one_line_for_hostile_keys_and_ids():
    data = _base()
    data["robots"][0]["line\nbreak"] = 1
    e = _err(data)
    _one_line_with_path(e)
    assert e.path == 'robots[0]["line\\nbreak"]'
    data = _base()
    data["robots"][0]["goal"] = "a\nb" * 1000
    e = _err(data)
    _one_line_with_path(e)
    assert len(str(e)) < 300


def test_both_ids_named_for_overlapping_robots():
    data = _base()
    data["robots"][3]["x"], data["robots"][3]["y"] = data["robots"][1]["x"] + 0.1, data["robots"][1]["y"]
    e = _err(data)
    assert e.path == "robots[3]" and "'r4'" in str(e) and "'r2'" in str(e)


def test_touching_is_not_overlapping():
    data = _base()
    r = data["robots"][0]
    o = data["obstacles"][0]
    r["x"], r["y"] = o["x"] - o["radius"] - r["radius"], o["y"]
    parse_level(data)


# -- limits before expensive work ------------------------------------------------------------


def test_entity_count_is_checked_before_geometry(monkeypatch):
    def boom(level):
        raise AssertionError("geometry ran")

    monkeypatch.setattr(L.validation, "_check_geometry", boom)
    data = _base()
    data["obstacles"] = [{"id": f"o{i}", "x": 1.0, "y": 1.0, "radius": 0.5} for i in range(L.MAX_ENTITIES + 1)]
    e = _err(data)
    assert e.path == "obstacles" and "over the limit" in str(e)


def test_file_size_is_checked_before_reading(tmp_path, monkeypatch):
    path = tmp_path / "big.json"
    path.write_text(" " * 100 + "{}", encoding="utf-8")
    monkeypatch.setattr(L.reading, "MAX_FILE_BYTES", 64)
    real_open = open

    def no_open(*a, **k):
        if a and os.fspath(a[0]) == os.fspath(path):
            raise AssertionError("file was opened")
        return real_open(*a, **k)

    monkeypatch.setattr("builtins.open", no_open)
    with pytest.raises(LevelError, match=r"^\$: file is 102 bytes, over the 64-byte limit$"):
        load_level(path)


class _CountingMath:
    """Stands in for the math module inside pfarena.level, counting hypot calls."""

    def __init__(self):
        import math

        self._math = math
        self.calls = 0

    def hypot(self, *a):
        self.calls += 1
        return self._math.hypot(*a)

    def __getattr__(self, name):
        return getattr(self._math, name)


def _grid_level(n_side: int, big_obstacle: bool) -> dict:
    # robots packed 0.85 apart (radius 0.4: neighbours nearly touch), a column of obstacles beside them
    robots = [{"id": f"r{i}_{j}", "x": 1.0 + 0.85 * i, "y": 1.0 + 0.85 * j, "radius": 0.4, "battery": 100}
              for i in range(n_side) for j in range(n_side)]
    size = 0.85 * n_side + 4
    obstacles = [{"id": f"o{k}", "x": size - 2.0, "y": 1.0 + 0.85 * k, "radius": 0.5} for k in range(n_side)]
    if big_obstacle:  # one huge obstacle far away must not make everything compare with everything
        size *= 4
        obstacles.append({"id": "huge", "x": size * 0.75, "y": size * 0.75, "radius": size * 0.2})
    return {"format": "pfarena-level", "version": 1, "world": {"width": size, "height": size},
            "obstacles": obstacles, "robots": robots,
            "homes": [{"id": "h", "x": size - 1.0, "y": size - 1.0}],
            "goals": [{"id": "g", "x": size - 2.0, "y": size - 1.0}],
            "chargers": [{"id": "c", "x": size - 3.0, "y": size - 1.0}]}


@pytest.mark.parametrize("big_obstacle", [False, True])
def test_overlap_check_is_linear(monkeypatch, big_obstacle):
    counter = _CountingMath()
    monkeypatch.setattr(L.validation, "math", counter)
    n = 60 * 60
    parse_level(_grid_level(60, big_obstacle))
    assert counter.calls < 20 * n, counter.calls  # all pairs would be ~n^2/2 = 6.5 million


def test_substep_limit_matches_the_physics(make_level):
    from pfarena.physics import safe_substeps

    # at the limit: max_step / (SUBSTEP_TRAVEL * r) == MAX_SUBSTEPS exactly
    r = 0.1
    robots = [{"id": "r1", "x": 5.0, "y": 10.0, "radius": r, "battery": 100}]
    at = L.MAX_SUBSTEPS * L.SUBSTEP_TRAVEL * r
    level = make_level({"controller.max_step": at}, robots=robots)
    assert safe_substeps(level) == L.MAX_SUBSTEPS
    with pytest.raises(LevelError) as info:
        make_level({"controller.max_step": at * 1.01}, robots=robots)
    assert info.value.path == "controller.max_step" and "robots[0].radius" in str(info.value)


def test_stall_history_limit(make_level):
    def robots(n):
        return [{"id": f"r{i}", "x": 0.5 + (i % 11) * 1.7, "y": 0.5 + (i // 11) * 1.7, "radius": 0.2,
                 "battery": 100} for i in range(n)]

    places = dict(chargers=[], homes=[{"id": "home", "x": 19.5, "y": 19.5}],
                  goals=[{"id": "goal", "x": 19.5, "y": 18.5}])
    window = L.MAX_STALL_HISTORY // 100
    assert len(make_level({"controller.stall_window": window}, robots=robots(100), **places).robots) == 100
    with pytest.raises(LevelError) as info:
        make_level({"controller.stall_window": window}, robots=robots(101), **places)
    assert info.value.path == "controller.stall_window" and "101 robots" in str(info.value)


# -- nothing that passes validation crashes the engine -----------------------------------------

_RUN = textwrap.dedent("""
    import sys
    from pfarena.level import load_level
    from pfarena.sim import Simulation
    sim = Simulation(load_level(sys.argv[1]))
    for _ in range(3):
        sim.step()
    print("ran")
""")


def _extreme(which: str) -> dict:
    data = _base()
    for p in L.PARAMS:
        if p.kind == "choice":
            v = p.choices[0] if which == "min" else p.choices[-1]
        else:
            v = p.minimum if which == "min" else p.maximum
            if p.section == "run" and p.key in ("steps", "frame_every"):
                v = 3
        data.setdefault(p.section, {})[p.key] = v
    data["controller"]["max_step"] = min(data["controller"]["max_step"], 100.0)
    data["physics"]["substeps"] = min(data["physics"]["substeps"], 50)
    data["controller"]["stall_window"] = min(data["controller"]["stall_window"], 1000)
    # the switch threshold beta/alpha must stay below 100 % (a cross-field rule)
    data["field"]["beta"] = min(data["field"]["beta"], 50.0 * data["field"]["alpha"])
    return data


@pytest.mark.parametrize("which", ["min", "max"])
def test_extreme_valid_parameters_run_under_python_O(tmp_path, which):
    path = tmp_path / f"{which}.json"
    path.write_text(json.dumps(_extreme(which)), encoding="utf-8")
    load_level(path)  # it is valid
    r = subprocess.run([sys.executable, "-O", "-c", _RUN, str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "ran"


def test_negative_mass_is_exit_2_under_python_O_where_pymunk_would_abort(tmp_path):
    # The same value handed to pymunk directly kills the process (a C assertion, exit 134 / SIGABRT).
    crash = subprocess.run([sys.executable, "-O", "-c", "import pymunk; pymunk.Body(-1.0, 1.0)"],
                           capture_output=True, text=True, timeout=60)
    assert crash.returncode in (134, -6)
    data = _base()
    data["physics"]["robot_mass"] = -1.0
    path = tmp_path / "neg_mass.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    for cmd in (["check", str(path), "--steps", "2"], ["play", str(path), "--steps", "2"], ["validate", str(path)]):
        r = subprocess.run([sys.executable, "-O", "-m", "pfarena", *cmd], capture_output=True, text=True,
                           timeout=60, cwd=tmp_path)
        assert r.returncode == 2, (cmd, r.returncode, r.stderr)
        out = (r.stderr if cmd[0] != "validate" else r.stdout).strip().splitlines()
        assert len(out) == 1 and "physics.robot_mass: must be >= 1e-6, got -1.0" in out[0], out
        assert "Traceback" not in r.stderr


# -- pfarena validate ----------------------------------------------------------------------


def test_validate_ok(capsys):
    assert main(["validate", str(REPO / "levels" / "paper.json")]) == 0
    assert capsys.readouterr().out == f"{REPO / 'levels' / 'paper.json'}: ok\n"


def test_validate_reports_one_line_per_problem(capsys, tmp_path):
    files = [REPO / "levels" / "paper.json", BAD / "bad_zero_dt.json", BAD / "bad_duplicate_key.json",
             tmp_path / "missing.json", tmp_path]
    assert main(["validate", *map(str, files)]) == 2
    lines = capsys.readouterr().out.splitlines()
    assert lines == [
        f"{files[0]}: ok",
        f"{files[1]}: {EXPECTED['bad_zero_dt.json']['error']}",
        f"{files[2]}: {EXPECTED['bad_duplicate_key.json']['error']}",
        f"{files[3]}: $: no such file",
        f"{files[4]}: $: is a directory, not a level file",
    ]


def test_validate_quiet_and_all_bad(capsys):
    assert main(["validate", "-q", "--max-problems", "1", *map(str, BAD_LEVELS)]) == 2
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(BAD_LEVELS)
    for path, line in zip(BAD_LEVELS, lines):
        assert line == f"{path}: {EXPECTED[path.name]['error']}"
    assert main(["validate", "-q", str(REPO / "levels" / "paper.json")]) == 0
    assert capsys.readouterr().out == ""


def test_validate_lists_several_problems_per_file(capsys):
    path = str(BAD / "multi_problem.json")
    assert main(["validate", path]) == 2
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 11 and all(line.startswith(f"{path}: ") for line in lines)
    assert main(["validate", "--max-problems", "1", path]) == 2
    assert capsys.readouterr().out.splitlines() == lines[:1]


def test_validate_needs_a_file(capsys):
    assert main(["validate"]) == 2
    assert capsys.readouterr().err.startswith("pfarena: error: ")


def test_validate_prints_the_schema(capsys):
    assert main(["validate", "--print-schema"]) == 0
    assert json.loads(capsys.readouterr().out) == L.json_schema()


# -- docs ----------------------------------------------------------------------------------


def test_docs_contain_the_generated_parameter_tables():
    doc = (REPO / "docs" / "level-format.md").read_text(encoding="utf-8")
    assert L.render_doc(doc) == doc, "docs/level-format.md is stale: run `python -m pfarena.level`"
    for sec in L.SECTIONS:
        assert L.params_table(sec) in doc


def test_docs_mention_every_key():
    doc = (REPO / "docs" / "level-format.md").read_text(encoding="utf-8")
    for key in (*L.TOP_REQUIRED, *L.TOP_OPTIONAL):
        assert f"| `{key}` |" in doc, key
    for req, opt in L.ENTITY_FIELDS.values():
        for key in (*req, *opt):
            assert f"`{key}`" in doc, key
    assert '"json.schemas"' in doc and "level.schema.json" in doc


def test_docs_example_level_is_valid_and_its_errors_are_real():
    doc = (REPO / "docs" / "level-format.md").read_text(encoding="utf-8")
    example = doc.split("```json\n", 1)[1].split("```", 1)[0]
    level = parse_level(parse_json_text(example))
    assert level.schema == "../pfarena/data/level.schema.json" and len(level.robots) == 1
    # every corpus message quoted in the docs is what the loader says today
    quoted = [line for line in doc.splitlines() if line.startswith(("robots[", "obstacles[", "goals[", "chargers[", "homes[", "physics.", "$: "))]
    errors = {v["error"] for v in EXPECTED.values()} | {str(e) for e in L.validate_file(BAD / "multi_problem.json")}
    assert len(quoted) >= 8 and all(q in errors for q in quoted), [q for q in quoted if q not in errors]


def test_params_table_lists_every_parameter():
    table = L.params_table()
    for p in L.PARAMS:
        assert f"`{p.section}.{p.key}`" in table


def test_copy_is_independent_of_base():
    a = _base()
    b = copy.deepcopy(a)
    b["robots"][0]["x"] = 3.0
    assert parse_level(a) != parse_level(b)
