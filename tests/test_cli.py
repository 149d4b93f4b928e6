"""End-to-end tests of the ``pfarena`` command line (issue 2, sections 7-8).

Most tests call :func:`pfarena.cli.main` in-process with small runs (``--steps`` 40-200,
``--scale 10``: 200 px wide frames); a few run ``python -m pfarena`` and the ``pfarena`` console
script as subprocesses.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from pfarena.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "levels" / "paper.json"
MODES = {"to_goal", "to_home", "to_charger", "charging", "depleted", "stalled", "queued"}
CONSOLE_SCRIPT = Path(sys.executable).with_name("pfarena")


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    """Run ``pfarena ARGV`` in-process; returns (exit code, stdout, stderr)."""
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def paper_data() -> dict:
    return json.loads(PAPER.read_text(encoding="utf-8"))


def write_level(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data, indent=1), encoding="utf-8")
    return path


def assert_one_line_error(err: str, *fragments: str) -> str:
    """stderr is exactly one line ``pfarena: error: ...`` containing every fragment, no traceback."""
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, f"expected one stderr line, got {err!r}"
    line = lines[0]
    assert line.startswith("pfarena: error: "), line
    assert "Traceback" not in err
    for f in fragments:
        assert f in line, (f, line)
    return line


def tree(root: Path) -> dict[str, bytes | None]:
    """Every path under root (relative) -> file bytes, or None for directories."""
    out = {}
    for p in sorted(root.rglob("*")):
        out[str(p.relative_to(root))] = None if p.is_dir() else p.read_bytes()
    return out


def strict_json(text: str):
    def no_constant(name):
        raise AssertionError(f"non-finite JSON literal {name}")

    return json.loads(text, parse_constant=no_constant)


# --------------------------------------------------------------------------------------------
# play: frames
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("steps,every", [(40, 10), (41, 10), (7, 3), (5, 1), (3, 50)])
def test_frame_count_is_ceil_steps_over_every_plus_the_final_state(tmp_path, capsys, steps, every):
    out = tmp_path / "frames"
    rc, stdout, err = run_cli(capsys, "play", PAPER, "--frames", out, "--every", every, "--steps", steps,
                              "--scale", 10)
    assert rc == 0, err
    names = sorted(p.name for p in out.iterdir())
    n = math.ceil(steps / every) + 1  # steps 0, K, 2K, ... below N, and the final state N
    assert names == [f"frame_{k:05d}.png" for k in range(n)]
    assert f"{n} frame{'' if n == 1 else 's'}" in stdout


def test_frames_are_valid_pngs_of_one_size_showing_motion(tmp_path, capsys):
    out = tmp_path / "frames"
    rc, _, err = run_cli(capsys, "play", PAPER, "--frames", out, "--every", 20, "--steps", 100, "--scale", 10)
    assert rc == 0, err
    files = sorted(out.iterdir())
    assert len(files) == 6
    sizes = set()
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        with Image.open(f) as im:
            im.verify()  # checks chunk CRCs; a truncated file fails here
        with Image.open(f) as im:
            assert im.format == "PNG"
            im.load()  # decodes the whole image
            sizes.add(im.size)
    assert len(sizes) == 1
    (w, h), = sizes
    assert w == 20 * 10  # paper.json is 20 units wide; --scale 10 px/unit
    assert h >= 20 * 10
    # the robots move between step 0 and step 80, so the first and last frames differ
    with Image.open(files[0]) as a, Image.open(files[-1]) as b:
        assert a.tobytes() != b.tobytes()


def test_scale_changes_frame_size(tmp_path, capsys):
    widths = {}
    for scale in (5, 12):
        out = tmp_path / f"s{scale}"
        rc, _, err = run_cli(capsys, "play", PAPER, "--frames", out, "--steps", 1, "--scale", scale)
        assert rc == 0, err
        with Image.open(out / "frame_00000.png") as im:
            widths[scale] = im.size
    assert widths[5][0] == 100 and widths[12][0] == 240
    assert widths[12][1] > widths[5][1]


@pytest.mark.parametrize("bad", ["0", "-3", "x"])
def test_bad_every_or_steps_exit_2(tmp_path, capsys, bad):
    for flag in ("--every", "--steps"):
        rc, _, err = run_cli(capsys, "play", PAPER, "--frames", tmp_path / "f", flag, bad)
        assert rc == 2
        assert_one_line_error(err)
    assert list(tmp_path.iterdir()) == []


def test_bad_scale_exit_2_nothing_written(tmp_path, capsys):
    rc, _, err = run_cli(capsys, "play", PAPER, "--frames", tmp_path / "f", "--scale", 0)
    assert rc == 2
    assert_one_line_error(err, "--scale")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------
# play: metrics, trace, GIF
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    """One 120-step run of paper.json with every output."""
    d = tmp_path_factory.mktemp("full")
    argv = ["play", str(PAPER), "--frames", str(d / "frames"), "--every", "10", "--steps", "120",
            "--scale", "10", "--metrics", str(d / "m.json"), "--trace", str(d / "t.csv"),
            "--gif", str(d / "a.gif")]
    rc = main(argv)
    assert rc == 0
    return d


def test_metrics_json_has_the_documented_keys(full_run):
    text = (full_run / "m.json").read_text(encoding="utf-8")
    m = strict_json(text)  # written with allow_nan=False: no NaN/Infinity literals
    assert m["steps"] == 120
    ids = [r["id"] for r in paper_data()["robots"]]
    assert list(m["robots"]) == ids
    for rid, r in m["robots"].items():
        for key in ("goal_arrivals", "home_arrivals", "charges"):
            assert isinstance(r[key], int) and r[key] >= 0, (rid, key)
        assert isinstance(r["depleted"], bool)
        assert r["min_battery"] <= r["final_battery"]
        assert 0 <= r["min_battery"] <= 100 and 0 <= r["final_battery"] <= 100
        assert r["distance"] > 1.0  # every robot moved in 12 s
        assert set(r["contacts"]) >= {"robot", "obstacle", "wall"}
        assert all(isinstance(v, int) and v >= 0 for v in r["contacts"].values())
    assert set(m["contacts"]) >= {"robot_robot", "robot_obstacle", "robot_wall"}
    assert all(isinstance(m["contacts"][k], int) for k in ("robot_robot", "robot_obstacle", "robot_wall"))
    assert m["frames"] == 13


def test_metrics_match_the_trace(full_run):
    """The metrics are of the same run as the trace: final batteries agree."""
    m = strict_json((full_run / "m.json").read_text(encoding="utf-8"))
    with open(full_run / "t.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    last = {r["robot"]: float(r["battery"]) for r in rows if int(r["step"]) == 120}
    for rid, r in m["robots"].items():
        assert last[rid] == pytest.approx(r["final_battery"], abs=1e-5)
        assert min(float(x["battery"]) for x in rows if x["robot"] == rid) == pytest.approx(r["min_battery"], abs=1e-5)


def test_trace_csv_one_row_per_robot_per_step(full_run):
    data = paper_data()
    robot_ids = [r["id"] for r in data["robots"]]
    place_ids = {p["id"] for k in ("homes", "goals", "chargers") for p in data[k]}
    W, H = data["world"]["width"], data["world"]["height"]
    with open(full_run / "t.csv", newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        assert set(reader.fieldnames) >= {"step", "robot", "x", "y", "battery", "target", "mode"}
        rows = list(reader)
    assert len(rows) == 120 * len(robot_ids)
    seen = {}
    for r in rows:
        seen.setdefault(int(r["step"]), []).append(r["robot"])
        assert r["robot"] in robot_ids
        assert r["mode"] in MODES
        assert r["target"] in place_ids or (r["target"] == "" and r["mode"] == "depleted")
        assert 0 <= float(r["x"]) <= W and 0 <= float(r["y"]) <= H
        assert 0 <= float(r["battery"]) <= 100
    assert sorted(seen) == list(range(1, 121))
    assert all(v == robot_ids for v in seen.values())
    # in 12 s the robots head for the goal: the trace says so
    first = [r for r in rows if r["step"] == "1"]
    assert {r["mode"] for r in first} == {"to_goal"}
    assert {r["target"] for r in first} == {data["goals"][0]["id"]}


def test_trace_target_follows_mode_through_a_charge(tmp_path, capsys):
    """A robot low on battery heads for the charger: target is the charger id, mode to_charger."""
    data = paper_data()
    data["robots"][0]["battery"] = 25.0  # below beta/alpha = 30 in paper.json: goes to charge first
    lvl = write_level(tmp_path / "low.json", data)
    rc, _, err = run_cli(capsys, "play", lvl, "--steps", 40, "--trace", tmp_path / "t.csv")
    assert rc == 0, err
    with open(tmp_path / "t.csv", newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r["robot"] == data["robots"][0]["id"]]
    assert rows[0]["mode"] == "to_charger"
    assert rows[0]["target"] == data["chargers"][0]["id"]


def test_gif_is_animated_with_one_image_per_frame(full_run):
    p = full_run / "a.gif"
    assert p.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    with Image.open(p) as im:
        assert im.format == "GIF"
        assert im.is_animated
        assert im.n_frames == len(list((full_run / "frames").iterdir())) == 13
        with Image.open(full_run / "frames" / "frame_00000.png") as png:
            assert im.size == png.size


def test_gif_without_frames_dir(tmp_path, capsys):
    rc, _, err = run_cli(capsys, "play", PAPER, "--steps", 30, "--every", 10, "--scale", 10,
                         "--gif", tmp_path / "a.gif")
    assert rc == 0, err
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == 4


def test_existing_output_file_needs_overwrite(tmp_path, capsys):
    m = tmp_path / "m.json"
    m.write_text("old", encoding="utf-8")
    rc, _, err = run_cli(capsys, "play", PAPER, "--steps", 5, "--metrics", m)
    assert rc == 2
    assert_one_line_error(err, "m.json", "--overwrite")
    assert m.read_text(encoding="utf-8") == "old"
    rc, _, err = run_cli(capsys, "play", PAPER, "--steps", 5, "--metrics", m, "--overwrite")
    assert rc == 0, err
    assert strict_json(m.read_text(encoding="utf-8"))["steps"] == 5


# --------------------------------------------------------------------------------------------
# play: the frames directory
# --------------------------------------------------------------------------------------------

def test_non_empty_dir_is_refused_without_overwrite(tmp_path, capsys):
    out = tmp_path / "frames"
    out.mkdir()
    (out / "keep.txt").write_text("precious", encoding="utf-8")
    before = tree(tmp_path)
    rc, _, err = run_cli(capsys, "play", PAPER, "--frames", out, "--steps", 10, "--scale", 10)
    assert rc == 2
    assert_one_line_error(err, "not empty", "--overwrite")
    assert tree(tmp_path) == before


def test_overwrite_replaces_old_content(tmp_path, capsys):
    out = tmp_path / "frames"
    out.mkdir()
    (out / "keep.txt").write_text("old", encoding="utf-8")
    (out / "frame_00099.png").write_bytes(b"stale")
    rc, _, err = run_cli(capsys, "play", PAPER, "--frames", out, "--steps", 20, "--every", 10, "--scale", 10,
                         "--overwrite")
    assert rc == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["frame_00000.png", "frame_00001.png", "frame_00002.png"]
    # no temporary or backup siblings remain
    assert [p.name for p in tmp_path.iterdir()] == ["frames"]


def test_empty_existing_dir_is_used(tmp_path, capsys):
    out = tmp_path / "frames"
    out.mkdir()
    rc, _, err = run_cli(capsys, "play", PAPER, "--frames", out, "--steps", 10, "--scale", 10)
    assert rc == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["frame_00000.png", "frame_00001.png"]


def test_missing_parent_dirs_are_created(tmp_path, capsys):
    out = tmp_path / "a" / "b" / "frames"
    rc, _, err = run_cli(capsys, "play", PAPER, "--frames", out, "--steps", 10, "--scale", 10)
    assert rc == 0, err
    assert (out / "frame_00000.png").is_file()


# --------------------------------------------------------------------------------------------
# bad levels
# --------------------------------------------------------------------------------------------

def _bad_levels(tmp_path: Path) -> list[tuple[Path, str]]:
    d = paper_data()
    d["robots"][2]["radius"] = -1
    neg = write_level(tmp_path / "neg_radius.json", d)
    d = paper_data()
    d["robots"][0]["batery"] = 50
    typo = write_level(tmp_path / "typo.json", d)
    d = paper_data()
    d["field"]["alpha"] = "big"
    wrong_type = write_level(tmp_path / "wrong_type.json", d)
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "pfarena-level",\n  "version": 1,,}', encoding="utf-8")
    return [(neg, "robots[2].radius"), (typo, "robots[0]"), (wrong_type, "field.alpha"), (broken, "line 2")]


def test_bad_level_exit_2_one_line_no_frames(tmp_path, capsys):
    levels = tmp_path / "levels"
    levels.mkdir()
    for path, where in _bad_levels(levels):
        out = tmp_path / "frames"
        rc, stdout, err = run_cli(capsys, "play", path, "--frames", out, "--metrics", tmp_path / "m.json",
                                  "--trace", tmp_path / "t.csv", "--gif", tmp_path / "a.gif", "--steps", 10)
        assert rc == 2, (path, err)
        line = assert_one_line_error(err, where)
        assert line.startswith(f"pfarena: error: {path}: "), line
        if where != "line 2":  # the JSON path comes right after the file name
            assert line.startswith(f"pfarena: error: {path}: {where}"), line
        assert stdout == ""
        assert sorted(p.name for p in tmp_path.iterdir()) == ["levels"], path


def test_missing_level_file_exit_2(tmp_path, capsys):
    rc, _, err = run_cli(capsys, "play", tmp_path / "nope.json", "--frames", tmp_path / "f")
    assert rc == 2
    assert_one_line_error(err, "nope.json")
    assert list(tmp_path.iterdir()) == []


def test_bad_level_in_a_subprocess_has_no_traceback(tmp_path):
    d = paper_data()
    d["robots"][2]["radius"] = -1
    lvl = write_level(tmp_path / "bad.json", d)
    p = subprocess.run([sys.executable, "-m", "pfarena", "play", str(lvl), "--frames", str(tmp_path / "f")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert_one_line_error(p.stderr, "bad.json: robots[2].radius")
    assert not (tmp_path / "f").exists()


# --------------------------------------------------------------------------------------------
# check
# --------------------------------------------------------------------------------------------

def _table_rows(stdout: str, ids: list[str]) -> dict[str, list[str]]:
    rows = {}
    for line in stdout.splitlines():
        cells = line.split()
        if cells and cells[0] in ids:
            rows[cells[0]] = cells
    return rows


def test_check_paper_passes(capsys):
    rc, out, err = run_cli(capsys, "check", PAPER)
    assert rc == 0, out + err
    ids = [r["id"] for r in paper_data()["robots"]]
    rows = _table_rows(out, ids)
    assert list(rows) == ids  # one table row per robot, in level order
    header = next(line.split() for line in out.splitlines() if line.startswith("robot"))
    for rid, cells in rows.items():
        rec = dict(zip(header, cells))
        assert int(rec["trips"]) >= 1 and rec["depleted"] == "no" and rec["contacts"] == "0", rec
    assert "PASS" in out


def test_check_json_output(capsys):
    rc, out, _ = run_cli(capsys, "check", PAPER, "--steps", 50, "--json")
    m = strict_json(out)
    assert m["steps"] == 50
    assert m["ok"] is False and rc == 1  # no robot completes a goal->home trip in 5 s
    assert any("trip" in r for r in m["reasons"])


def test_check_fails_on_depletion(tmp_path, capsys):
    d = paper_data()
    d["battery"]["drain_per_unit"] = 20.0  # flat after ~5 units of travel
    lvl = write_level(tmp_path / "drain.json", d)
    rc, out, err = run_cli(capsys, "check", lvl, "--steps", 200)
    assert rc == 1, out + err
    assert "FAIL" in out and "battery ran flat" in out
    rows = _table_rows(out, [r["id"] for r in d["robots"]])
    assert len(rows) == 5 and any("yes" in cells for cells in rows.values())
    assert err == ""  # a failed check is a verdict, not an error


def test_check_fails_on_contact(tmp_path, capsys):
    """Two robots driven straight at each other, with no robot-robot repulsion, collide."""
    d = {
        "format": "pfarena-level", "version": 1, "name": "head-on",
        "world": {"width": 10, "height": 4},
        "obstacles": [],
        "robots": [{"id": "a", "x": 1.0, "y": 2.0, "radius": 0.3, "battery": 100, "goal": "east", "home": "west"},
                   {"id": "b", "x": 9.0, "y": 2.0, "radius": 0.3, "battery": 100, "goal": "west", "home": "east"}],
        "homes": [{"id": "west", "x": 1.0, "y": 2.0}],
        "goals": [{"id": "east", "x": 9.0, "y": 2.0}],
        "chargers": [{"id": "plug", "x": 5.0, "y": 0.5}],
        "field": {"robot_amplitude_factor": 0.0, "obstacle_form": "centre", "wall_factor": 0.0, "target_zone": 0.0},
        # the paper's literal controller: no brake, no head-on rule, no escape
        "controller": {"safety": "none", "keep_right": 0.0, "escape": "none", "arrival_gain": 1.0},
    }
    # "goal" must name a goal and "home" a home: give b the west home as a goal via a second goal entry
    d["goals"].append({"id": "west_goal", "x": 1.0, "y": 2.0})
    d["homes"].append({"id": "east_home", "x": 9.0, "y": 2.0})
    d["robots"][1].update(goal="west_goal", home="east_home")
    lvl = write_level(tmp_path / "headon.json", d)
    rc, out, err = run_cli(capsys, "check", lvl, "--steps", 60)
    assert rc == 1, out + err
    assert "FAIL" in out
    assert "a: contacts robot=" in out and "b: contacts robot=" in out
    rr = next(line for line in out.splitlines() if line.startswith("contact episodes:"))
    assert "robot-robot 0" not in rr
    assert "  FAIL  contacts=0  measured: " in out


def test_check_bad_level_exit_2(tmp_path, capsys):
    d = paper_data()
    d["robots"][1]["x"] = d["obstacles"][0]["x"]
    d["robots"][1]["y"] = d["obstacles"][0]["y"]
    lvl = write_level(tmp_path / "inside.json", d)
    rc, out, err = run_cli(capsys, "check", lvl)
    assert rc == 2
    assert_one_line_error(err, "inside.json: robots[1]")
    assert out == ""


# --------------------------------------------------------------------------------------------
# the program itself
# --------------------------------------------------------------------------------------------

def test_python_m_help_lists_subcommands():
    p = subprocess.run([sys.executable, "-m", "pfarena", "--help"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    assert "usage: pfarena" in p.stdout
    for cmd in ("play", "check"):
        assert cmd in p.stdout


@pytest.mark.skipif(not CONSOLE_SCRIPT.exists(), reason="console script not installed next to this python")
def test_console_script_version_and_play(tmp_path):
    from pfarena import __version__

    p = subprocess.run([str(CONSOLE_SCRIPT), "--version"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    assert p.stdout.strip() == f"pfarena {__version__}"
    p = subprocess.run([str(CONSOLE_SCRIPT), "play", str(PAPER), "--frames", str(tmp_path / "f"), "--steps", "20",
                        "--every", "10", "--scale", "10"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert sorted(x.name for x in (tmp_path / "f").iterdir()) == ["frame_00000.png", "frame_00001.png",
                                                                  "frame_00002.png"]


@pytest.mark.parametrize("argv,fragment", [
    (["bogus"], "bogus"),
    (["play", str(PAPER), "--bogus"], "--bogus"),
    (["check"], "level"),
    ([], "COMMAND"),
])
def test_usage_errors_exit_2_one_line(capsys, argv, fragment):
    rc, out, err = run_cli(capsys, *argv)
    assert rc == 2
    assert_one_line_error(err, fragment)


def test_usage_error_in_subprocess():
    p = subprocess.run([sys.executable, "-m", "pfarena", "frobnicate"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert_one_line_error(p.stderr, "frobnicate")
    assert p.stdout == ""


def test_main_defaults_to_sys_argv(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["pfarena", "check", str(PAPER), "--steps", "5", "--json"])
    rc = main()
    out = capsys.readouterr().out
    assert strict_json(out)["steps"] == 5 and rc == 1


def test_level_name_with_control_characters_never_reaches_the_terminal(tmp_path, capsys):
    """The loader refuses it; the error line itself carries the character escaped."""
    d = paper_data()
    d["name"] = "evil\x1b[2J\nPASS: fake"
    lvl = write_level(tmp_path / "evil.json", d)
    rc, out, err = run_cli(capsys, "check", lvl, "--steps", 5)
    assert rc == 2 and out == ""
    assert "\x1b" not in err
    assert_one_line_error(err, "evil.json: name")


def test_shown_escapes_control_characters():
    from pfarena.cli.check import shown

    assert shown("r1") == "r1"
    assert shown("a\x1b[2J\nb\tc") == "a\\x1b[2J\\nb\\tc"
    assert shown("ünïcode→") == "ünïcode→"


def test_same_seed_same_outputs(tmp_path, capsys):
    """Two runs with the same seed write byte-identical frames, trace and metrics."""
    runs = []
    for k in range(2):
        d = tmp_path / f"run{k}"
        rc, _, err = run_cli(capsys, "play", PAPER, "--frames", d / "f", "--every", 20, "--steps", 60, "--scale", 10,
                             "--seed", 7, "--trace", d / "t.csv", "--metrics", d / "m.json")
        assert rc == 0, err
        runs.append({p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()})
    assert runs[0] == runs[1]
    assert strict_json(runs[0]["m.json"].decode())["seed"] == 7
    assert len([n for n in runs[0] if n.startswith("f/")]) == 4
