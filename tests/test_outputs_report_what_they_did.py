"""Outputs that say what they did: the final state is drawn, animation paths are printed, a file's
extension matches its format, ``check`` summarises a large team, and a metric has one name."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pfarena.cli import main

PAPER = Path(__file__).resolve().parent.parent / "levels" / "paper.json"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_the_final_state_is_the_last_frame(tmp_path, capsys):
    from pfarena.level import load_level
    from pfarena.render.frames import FrameRenderer
    from pfarena.sim import Simulation

    code, out, err = run(capsys, "play", PAPER, "--steps", 10, "--every", 10, "--scale", 10, "--frames",
                         tmp_path / "f", "--gif", tmp_path / "a.gif")
    assert code == 0, err
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == 2  # steps 0 and 10, not a one-frame "animation"
    level = load_level(PAPER)
    sim, r = Simulation(level), FrameRenderer(level, scale=10)
    r.observe(sim.snapshot())
    for _ in range(10):
        snap = sim.step()
        r.observe(snap)
    assert snap.step == 10
    want = np.asarray(r.render(snap).convert("RGB"))
    got = np.asarray(Image.open(tmp_path / "f" / "frame_00001.png").convert("RGB"))
    assert (want == got).all()


def test_play_prints_every_path_it_wrote(tmp_path, capsys):
    g, a, m = tmp_path / "run.gif", tmp_path / "run.png", tmp_path / "m.json"
    code, out, err = run(capsys, "play", PAPER, "--steps", 25, "--every", 10, "--scale", 10, "--gif", g,
                         "--apng", a, "--metrics", m)
    assert code == 0, err
    lines = out.splitlines()
    assert f"  gif: {g} (4 frames, steps 0, 10, 20, 25, 20 fps)" in lines
    assert f"  apng: {a} (4 frames, steps 0, 10, 20, 25, 20 fps)" in lines
    assert f"  metrics: {m}" in lines


@pytest.mark.parametrize("option, name, message", [
    ("--gif", "x.png", "--gif {p}: writes GIF, so the name must end in .gif (for an animated PNG use --apng)"),
    ("--apng", "x.gif", "--apng {p}: writes animated PNG, so the name must end in .png or .apng (for a GIF use --gif)"),
    ("--mp4", "x.gif", "--mp4 {p}: writes MP4, so the name must end in .mp4"),
    ("--metrics", "m.txt", "--metrics {p}: writes JSON, so the name must end in .json"),
    ("--trace", "t.json", "--trace {p}: writes CSV, so the name must end in .csv"),
])
def test_an_extension_that_does_not_match_the_format_is_refused(tmp_path, capsys, option, name, message):
    p = tmp_path / name
    code, out, err = run(capsys, "play", PAPER, "--steps", 3, "--scale", 10, option, p)
    assert code == 2 and err == f"pfarena: error: {message.format(p=p)}\n"
    assert list(tmp_path.iterdir()) == []


def test_upper_case_extensions_are_fine(tmp_path, capsys):
    code, _, err = run(capsys, "play", PAPER, "--steps", 3, "--scale", 10, "--gif", tmp_path / "A.GIF")
    assert code == 0, err and (tmp_path / "A.GIF").is_file()


def test_level_render_needs_a_png_name(tmp_path, capsys):
    code, _, err = run(capsys, "level", "render", PAPER, "--png", tmp_path / "x.jpg")
    assert code == 2 and "--png" in err and "must end in .png" in err
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def big_level(tmp_path_factory):
    f = tmp_path_factory.mktemp("big") / "big.json"
    assert main(["level", "random", str(f), "--robots", "40", "--obstacles", "4", "--seed", "1"]) == 0
    return f


def test_check_summarises_a_large_team(big_level, capsys):
    code, out, _ = run(capsys, "check", big_level, "--steps", 20)
    assert code == 1  # 20 steps: nobody completed a trip
    lines = out.splitlines()
    assert len(lines) < 20, out  # not 40 rows and 40 FAIL lines
    assert lines[1].startswith("robots: 40; trips 0")
    assert "FAIL: 1 of 3 rules broken (trips>=1); 40 of 40 robots offend" in lines
    reason = next(ln for ln in lines if "no goal->home trip completed" in ln)
    assert reason.strip().startswith("40 robots: no goal->home trip completed (r") and "+35 more)" in reason
    end = next(k for k, ln in enumerate(lines) if ln.startswith("contact episodes:"))
    table = lines[lines.index("worst 5 robots:") + 1:end]
    assert sum(1 for ln in table if ln.startswith("r")) == 5 + 1  # the header "robot" and five rows


def test_check_summary_flag_both_ways(big_level, capsys):
    _, out, _ = run(capsys, "check", big_level, "--steps", 5, "--no-summary")
    assert sum(1 for ln in out.splitlines() if ln.startswith("  r") and "no goal->home trip" in ln) == 40
    _, out, _ = run(capsys, "check", PAPER, "--steps", 5, "--summary")
    assert "robots: 5;" in out and "5 of 5 robots offend" in out


def test_distance_has_one_name_in_metrics_and_runs_csv(tmp_path, capsys):
    from pfarena.sweep import METRICS

    m = tmp_path / "m.json"
    assert run(capsys, "play", PAPER, "--steps", 5, "--metrics", m)[0] == 0
    totals = json.loads(m.read_text())["totals"]
    assert "distance" in METRICS and "path_length" not in METRICS
    shared = [k for k in METRICS if k in totals]
    assert "distance" in shared and len(shared) >= 8
    out = tmp_path / "sw"
    code, _, err = run(capsys, "sweep", PAPER, "--steps", 5, "--out", out, "--workers", 1, "--no-plots")
    assert code == 0, err
    header = (out / "runs.csv").read_text().splitlines()[0].split(",")
    assert "distance" in header and "path_length" not in header


def test_an_older_journal_with_path_length_still_fills_distance(tmp_path):
    from pfarena import sweep as sw
    from pfarena.level import load_level

    tasks = sw.plan([sw.LevelSource(load_level(PAPER), str(PAPER))], [], None, 5)
    old = {"key": tasks[0].key, "status": "ok", "error": "", "trips": 0, "path_length": 12.5}
    rows = sw.table_rows(tasks, {tasks[0].key: old})
    assert rows[0]["distance"] == 12.5


@pytest.mark.parametrize("argv", [["level", "new", "{d}/x.png"], ["level", "random", "{d}/y.txt", "--robots", "2"],
                                  ["edit", "{d}/new.level"]])
def test_a_new_level_file_must_be_named_json(tmp_path, capsys, argv):
    code, out, err = run(capsys, *[a.format(d=tmp_path) for a in argv])
    assert code == 2 and err.endswith("writes a level (JSON), so the name must end in .json\n")
    assert list(tmp_path.iterdir()) == []


def test_frame_schedule_doctest():
    import doctest

    import pfarena.render.frames as frames

    assert doctest.testmod(frames).attempted >= 1 and doctest.testmod(frames).failed == 0
