"""Contact episodes in the outputs: ``play --contacts`` CSV, ``--metrics`` per kind, the report's
timeline, rings in frames and the contact map of ``pfarena figures``."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pfarena.cli import main
from pfarena.cli.play import CONTACT_COLUMNS
from pfarena.level import load_level
from pfarena.render import style
from pfarena.sim import Simulation

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "levels" / "paper.json"
STEPS = 120


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def reference(crowd):
    sim = Simulation(load_level(crowd))
    for _ in sim.run(STEPS):
        pass
    return sim


@pytest.fixture(scope="module")
def played(crowd, tmp_path_factory):
    out = tmp_path_factory.mktemp("play")
    assert main(["play", str(crowd), "--steps", str(STEPS), "--contacts", str(out / "c.csv"), "--metrics",
                 str(out / "m.json"), "--frames", str(out / "frames"), "--every", "1", "--scale", "20"]) == 0
    return out


def test_contacts_csv_has_one_row_per_episode(played, reference):
    with open(played / "c.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CONTACT_COLUMNS == ("kind", "a", "b", "begin_step", "end_step", "duration_s", "x", "y",
                                                 "impact_speed", "peak_penetration", "impulse")
    eps = reference.contacts.episodes()
    assert len(rows) - 1 == len(eps) > 20
    ids = reference.robot_ids
    for row, e in zip(rows[1:], eps):
        rec = dict(zip(rows[0], row))
        assert rec["kind"] == e.kind and rec["a"] == ids[e.a]
        assert rec["b"] == (ids[e.b] if e.kind == "robot-robot" else "post")
        assert int(rec["begin_step"]) == e.begin_step
        assert rec["end_step"] == ("" if e.end_step is None else str(e.end_step))
        for col, val in (("duration_s", e.duration), ("x", e.x), ("y", e.y), ("impact_speed", e.impact_speed),
                         ("peak_penetration", e.peak_penetration), ("impulse", e.impulse)):
            assert float(rec[col]) == val, col  # written exactly (repr)
    assert any(r[4] == "" for r in rows[1:])  # some still touching at the end: end_step empty


def test_metrics_file_has_episode_stats_per_kind(played, reference):
    m = json.loads((played / "m.json").read_text())
    st = m["contact_episodes"]
    assert set(st) == {"robot_robot", "robot_obstacle", "robot_wall"}
    for key in st:
        assert set(st[key]) == {"episodes", "contact_time", "worst_penetration", "max_impulse", "max_impact_speed"}
    assert st == reference.metrics()["contact_episodes"]
    assert st["robot_robot"]["episodes"] > 0 and st["robot_obstacle"]["episodes"] > 0
    assert st["robot_wall"] == {"episodes": 0, "contact_time": 0.0, "worst_penetration": 0.0, "max_impulse": 0.0,
                                "max_impact_speed": 0.0}
    assert m["totals"]["contacts"] == sum(s["episodes"] for s in st.values())


def test_frames_ring_each_contact_where_it_happens(played, reference):
    """A frame of a step in which contacts began has contact-ring pixels next to each new contact
    point, and a frame of a step without any touching pair has none."""
    from pfarena.render.frames import FrameRenderer

    fr = FrameRenderer(reference.level, scale=20)
    book = reference.contacts
    begin = book.column("begin_step")
    step = int(np.bincount(begin).argmax())  # the step where most contacts began
    img = np.asarray(Image.open(played / "frames" / f"frame_{step:05d}.png").convert("RGB"))
    ring = np.all(img == np.array(style.CONTACT_RING, dtype=np.uint8), axis=-1)
    assert ring.any()
    pts = fr.to_px(np.column_stack([book.column("x"), book.column("y")])[begin == step])
    for px, py in pts:  # a ring passes within a robot radius or two of where each contact began
        r = 3 * 0.2 * 20 + 3
        win = ring[max(0, int(py - r)):int(py + r) + 1, max(0, int(px - r)):int(px + r) + 1]
        assert win.any(), (px, py)
    # the initial frame (nothing touches yet) has no ring pixel
    first = np.asarray(Image.open(played / "frames" / "frame_00000.png").convert("RGB"))
    assert not np.all(first == np.array(style.CONTACT_RING, dtype=np.uint8), axis=-1).any()


def test_figures_draw_a_contact_map(crowd, tmp_path, capsys):
    out = tmp_path / "f"
    rc, stdout, _ = run(capsys, "figures", crowd, "--out", out, "--steps", 80, "--no-compare", "--dpi", 60)
    assert rc == 0
    manifest = json.loads((out / "figures.json").read_text())
    entry = manifest["figures"]["contact_map"]
    assert entry["episodes"] == manifest["metrics"]["totals"]["contacts"] > 0
    img = np.asarray(Image.open(out / "contact_map.png").convert("RGB")).astype(int)
    assert (img.shape[1], img.shape[0]) == (entry["width"], entry["height"])
    for kind in ("robot-robot", "robot-obstacle"):  # both kinds happened, both colours are drawn
        colour = np.array(style.CONTACT_COLORS[kind])
        assert (np.abs(img - colour).sum(axis=-1) < 40).sum() > 20, kind
    colour = np.array(style.CONTACT_COLORS["robot-wall"])
    assert (np.abs(img - colour).sum(axis=-1) < 40).sum() == 0  # no wall contacts, no wall markers


def test_contact_map_of_a_contact_free_run_says_so(tmp_path, capsys):
    from pfarena.render import figures as FG
    from pfarena.report import record_run

    rec = record_run(load_level(PAPER), 10)
    assert rec.contacts["x"].size == 0
    fig = FG.fig_contact_map(rec, 40)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert "no contacts in this run" in texts
    assert fig.axes[0].get_title().startswith("Contact map: 0 episodes in 10 steps")


def test_report_timeline_lists_episodes_with_both_robots(crowd, tmp_path, capsys, reference):
    out = tmp_path / "r"
    rc, _, _ = run(capsys, "report", crowd, "--out", out, "--steps", STEPS, "--no-compare", "--dpi", 40)
    assert rc == 0
    md = (out / "report.md").read_text()
    rows = [ln for ln in md.splitlines() if ln.startswith("| ") and "| contact |" in ln]
    eps = reference.contacts.episodes()
    assert len(rows) == len(eps)
    ids = reference.robot_ids
    rr = next(e for e in eps if e.kind == "robot-robot")
    assert any(f"| {rr.begin_step} |" in ln and f"{ids[rr.a]}, {ids[rr.b]}" in ln and "robot-robot contact at (" in ln
               for ln in rows)
    ro = next(e for e in eps if e.kind == "robot-obstacle")
    assert any(f"| {ids[ro.a]} | contact | contact with obstacle 'post' at ({ro.x:.2f}, {ro.y:.2f})" in ln
               for ln in rows)
    assert any("still touching at the end" in ln for ln in rows)
    assert "| separate |" not in md  # an episode is one row, not a begin row and an end row
    assert "contact_episodes.robot_robot.contact_time | " in md and "| s |" in md


def test_contacts_output_is_checked_like_the_others(tmp_path, capsys):
    rc, _, err = run(capsys, "play", PAPER, "--steps", 3, "--contacts", tmp_path / "c.txt")
    assert rc == 2 and "--contacts" in err and "must end in .csv" in err
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "c.csv").write_text("keep")
    rc, _, err = run(capsys, "play", PAPER, "--steps", 3, "--contacts", tmp_path / "c.csv")
    assert rc == 2 and "exists" in err and (tmp_path / "c.csv").read_text() == "keep"
    rc, out, _ = run(capsys, "play", PAPER, "--steps", 3, "--contacts", tmp_path / "c.csv", "--overwrite")
    assert rc == 0 and "contacts: " in out and "(0 episodes)" in out
    assert (tmp_path / "c.csv").read_text().splitlines() == [",".join(CONTACT_COLUMNS)]
    rc, _, err = run(capsys, "play", PAPER, "--show", "--contacts", tmp_path / "d.csv")
    assert rc == 2 and "--contacts" in err
