"""`pfarena figures`: every figure is written at its size, and the moments of figs. 3-6 are real.

One short run of levels/paper.json (shared by the module) is drawn at a low dpi; the chosen steps
are checked against an independent run's snapshots and against `pfarena play --trace`.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math

import numpy as np
import pytest
from PIL import Image

from pfarena.cli import main
from pfarena.render import figures as FG

STEPS = 1000
DPI = 50


@pytest.fixture(scope="module")
def figs(tmp_path_factory):
    from conftest import LEVELS

    out = tmp_path_factory.mktemp("figs") / "out"
    level_path = str(LEVELS / "paper.json")
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        assert main(["figures", level_path, "--out", str(out), "--steps", str(STEPS), "--dpi", str(DPI)]) == 0
    manifest = json.loads((out / "figures.json").read_text())
    (out.parent / "stdout.txt").write_text(stdout.getvalue())
    return out, manifest, level_path


def test_summary_line_counts_every_png_written(figs):
    out, manifest, _ = figs
    pngs = sorted(p.name for p in out.iterdir() if p.suffix == ".png")
    assert len(pngs) == len(FG.FIGURES) + 1 == 12
    line = (out.parent / "stdout.txt").read_text().strip()
    assert len(line.splitlines()) == 1
    assert line.startswith(f"paper: 12 PNGs (11 figures and field_view.png) to {out} (fig3@0, "), line


def test_summary_line_without_the_comparison_run(tmp_path, capsys):
    from conftest import LEVELS

    out = tmp_path / "o"
    assert main(["figures", str(LEVELS / "paper.json"), "--out", str(out), "--steps", "20", "--dpi", "20",
                 "--no-compare"]) == 0
    pngs = [p for p in out.iterdir() if p.suffix == ".png"]
    assert len(pngs) == 11 and not (out / "fig8_sum_vs_switch.png").exists()
    assert "11 PNGs (10 figures and field_view.png)" in capsys.readouterr().out


@pytest.fixture(scope="module")
def trace(figs, tmp_path_factory):
    """`pfarena play --trace` of the same run: {(step, robot): row}."""
    _, _, level_path = figs
    path = tmp_path_factory.mktemp("trace") / "trace.csv"
    assert main(["play", level_path, "--steps", str(STEPS), "--trace", str(path)]) == 0
    with open(path, newline="") as fh:
        return {(int(r["step"]), r["robot"]): r for r in csv.DictReader(fh)}


def test_every_figure_is_a_valid_png_of_the_expected_size(figs):
    out, manifest, _ = figs
    assert list(manifest["figures"]) == list(FG.FIGURES)
    for stem in FG.FIGURES:
        path = out / f"{stem}.png"
        with Image.open(path) as im:
            im.verify()
        with Image.open(path) as im:
            assert im.format == "PNG"
            assert im.size == FG.pixel_size(stem, DPI), stem
            # not a blank canvas: a drawn figure has many distinct colours
            assert len(im.convert("RGB").getcolors(1 << 16) or range(1 << 16)) > 20, stem
        entry = manifest["figures"][stem]
        assert (entry["width"], entry["height"]) == FG.pixel_size(stem, DPI)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"{s}.png" for s in FG.FIGURES] + ["figures.json", "field_view.png"])


def test_figures_come_from_the_run_that_the_manifest_describes(figs, paper_level):
    from pfarena.sim import Simulation

    _, manifest, _ = figs
    sim = Simulation(paper_level)
    for _ in sim.run(STEPS):
        pass
    assert manifest["steps"] == STEPS
    assert manifest["metrics"] == sim.metrics()


def _events_by_step(level, steps):
    from pfarena.sim import Simulation

    sim = Simulation(level)
    out = {}
    for snap in sim.run(steps):
        out[snap.step] = snap.events
    return out


def test_chosen_events_happen_at_the_chosen_steps(figs, paper_level):
    _, manifest, _ = figs
    events = _events_by_step(paper_level, STEPS)
    f = manifest["figures"]
    assert f["fig3_initial"]["step"] == 0 and f["fig3_initial"]["event"] is None
    expected_kind = {"fig4_at_goal": "goal", "fig5_back_home": "home", "fig6_charging": "charge"}
    for stem, kind in expected_kind.items():
        ev = f[stem]["event"]
        assert ev is not None, f"{stem}: the paper run should have a {kind} event within {STEPS} steps"
        assert ev["kind"] == kind and ev["step"] == f[stem]["step"]
        assert any(e.kind == kind and e.robot == ev["robot"] for e in events[ev["step"]]), stem
    # fig. 4: the latest of the robots' first goal arrivals (every robot has been to the goal by then)
    first_goal = {}
    for s in sorted(events):
        for e in events[s]:
            if e.kind == "goal":
                first_goal.setdefault(e.robot, s)
    assert len(first_goal) == len(paper_level.robots)
    assert f["fig4_at_goal"]["step"] == max(first_goal.values())
    # fig. 6: the charge with the most other robots heading for a charger, the earliest among equals
    from pfarena.sim import Simulation

    sim = Simulation(paper_level)
    diverting = {}
    for snap in sim.run(STEPS):
        for e in snap.events:
            if e.kind == "charge":
                names = [m for rid, m in zip(sim.robot_ids, sim.mode_names()) if rid != e.robot]
                diverting[(snap.step, e.robot)] = names.count("to_charger")
    assert diverting
    best = max(diverting.values())
    want = min(s for (s, _), k in diverting.items() if k == best)
    assert f["fig6_charging"]["step"] == want and f["fig6_charging"]["diverting"] == best
    assert f["fig5_back_home"]["step"] > f["fig4_at_goal"]["step"]


def test_chosen_events_agree_with_the_trace(figs, trace, paper_level):
    """Independent evidence from the CSV trace: positions, targets and batteries at those steps."""
    _, manifest, _ = figs
    f = manifest["figures"]
    r_arr = paper_level.controller.arrival_radius
    places = {p.id: (p.x, p.y) for p in (*paper_level.homes, *paper_level.goals, *paper_level.chargers)}

    def dist(row, place):
        px, py = places[place]
        return math.hypot(float(row["x"]) - px, float(row["y"]) - py)

    for stem, before, after in (("fig4_at_goal", "goal", "home"), ("fig5_back_home", "home", "goal")):
        ev = f[stem]["event"]
        s, rid = ev["step"], ev["robot"]
        assert dist(trace[(s, rid)], ev["other"]) <= r_arr + 1e-9
        assert trace[(s - 1, rid)]["target"] == before and trace[(s, rid)]["target"] == after
    # by fig. 4's step every robot has left the goal behind at least once (its target switched)
    s4 = f["fig4_at_goal"]["step"]
    for r in paper_level.robots:
        assert any(trace[(k, r.id)]["target"] == "home" for k in range(1, s4 + 1)), r.id
    ev = f["fig6_charging"]["event"]
    s, rid = ev["step"], ev["robot"]
    assert dist(trace[(s, rid)], ev["other"]) <= r_arr + 1e-9
    # the event's value is the battery the robot arrived with (before charging), and the reason says so
    assert ev["value"] < paper_level.switch_threshold < float(trace[(s, rid)]["battery"])
    assert f"with {ev['value']:.0f} % and charges" in f["fig6_charging"]["reason"]
    assert "after" not in f["fig6_charging"]["reason"]
    assert float(trace[(s - 1, rid)]["battery"]) < paper_level.switch_threshold
    assert float(trace[(s, rid)]["battery"]) > float(trace[(s - 1, rid)]["battery"])
    others = [trace[(s, r.id)]["mode"] for r in paper_level.robots if r.id != rid]
    assert others.count("to_charger") == f["fig6_charging"]["diverting"]


def test_sum_mode_comparison_shows_the_literal_sum_stalling(figs):
    _, manifest, _ = figs
    e = manifest["figures"]["fig8_sum_vs_switch"]
    assert e["sum_totals"]["stalled_steps"] > 10 * max(1, e["switch_totals"]["stalled_steps"])
    assert e["sum_totals"]["stalled_steps"] > 0.1 * 5 * STEPS
    assert e["sum_totals"]["trips"] < e["switch_totals"]["trips"]
    # the paper scene really traps: fig. 8's title says so, with the share of stalled robot-steps
    assert e["sum_traps"] is True
    share = 100 * e["sum_totals"]["stalled_steps"] / (5 * STEPS)
    assert e["title"] == (f"Fig. 8  the same scene, {STEPS} steps: the literal sum traps robots between goal "
                          f"and charger ({share:.0f} % of robot-steps stalled)")


@pytest.mark.parametrize("no_charger", [True, False], ids=["no-charger", "charger-no-stall"])
def test_fig8_title_claims_no_trap_the_runs_do_not_show(make_level, no_charger):
    """One robot, 200 steps: without a charger the sum run is the switch run (identical panels); with
    a charger the sum run differs but never stalls. Neither may be titled a trap."""
    from pfarena.level import PAPER_LITERAL
    from pfarena.report import record_run, sum_variant

    level = make_level(chargers=[]) if no_charger else make_level()
    # the sum variant is the paper's literal controller; compare it with the literal switch run
    sw = record_run(level.with_overrides(PAPER_LITERAL), 200)
    sm = record_run(sum_variant(level), 200)
    assert sm.mode == "sum" and sw.mode == "switch"
    if no_charger:
        np.testing.assert_array_equal(sw.positions, sm.positions)
    assert sm.metrics["totals"]["stalled_steps"] == 0
    assert not FG.sum_traps(sw, sm)
    neutral = "Fig. 8  sum (eq. 9) vs switch (eqs. 15/16) on the same scene, 200 steps"
    assert FG.sum_vs_switch_title(sw, sm) == neutral
    fig = FG.fig_sum_vs_switch(sw, sm, dpi=30)
    assert fig._suptitle.get_text() == neutral


def test_fig8_trap_needs_a_charger_and_both_stall_thresholds(make_level):
    """The trap claim's three conditions, on recordings whose stalled-step totals are set by hand."""
    import copy

    from pfarena.report import record_run, sum_variant

    level = make_level()
    sw = record_run(level, 100)
    sm = record_run(sum_variant(level), 100)

    def with_stalls(rec, n, lv=None):
        r = copy.copy(rec)
        r.metrics = {**rec.metrics, "totals": {**rec.metrics["totals"], "stalled_steps": n}}
        if lv is not None:
            r.level = lv
        return r

    # 1 robot x 100 steps: the sum run must stall > 10 of them, and > 10x the switch run
    assert FG.sum_traps(with_stalls(sw, 0), with_stalls(sm, 11))
    assert not FG.sum_traps(with_stalls(sw, 0), with_stalls(sm, 10))
    assert not FG.sum_traps(with_stalls(sw, 5), with_stalls(sm, 50))
    assert FG.sum_traps(with_stalls(sw, 5), with_stalls(sm, 51))
    assert not FG.sum_traps(with_stalls(sw, 0), with_stalls(sm, 90, make_level(chargers=[])))
    assert "traps robots" in FG.sum_vs_switch_title(with_stalls(sw, 0), with_stalls(sm, 11))


def test_gallery_fig8_title_matches_its_runs():
    from conftest import REPO

    e = json.loads((REPO / "docs" / "gallery" / "figures.json").read_text())["figures"]["fig8_sum_vs_switch"]
    assert e["sum_traps"] is True and "traps robots between goal and charger" in e["title"]


def test_stall_band_reproduces_the_pure_field_table():
    # docs/paper-notes.md (3): goal (15,15), charger (3,17), start (5,3), alpha 0.05, 2000 steps of <= 0.5
    d_goal = [0.15, 3.84, 5.75, 6.39, 8.21, 12.46]
    d_charger = [12.0, 8.32, 6.42, 5.78, 3.96, 0.29]
    dg, dc = FG.stall_band(FG.BAND_TABLE_RATIOS, alpha=0.05, eps=0.0)
    np.testing.assert_allclose(dg, d_goal, atol=0.015)
    np.testing.assert_allclose(dc, d_charger, atol=0.015)


def test_moments_without_events_say_so(make_level):
    from pfarena.report import record_run

    level = make_level(chargers=[])
    rec = record_run(level, steps=5)
    m = FG.choose_moments(rec)
    for stem in ("fig4_at_goal", "fig5_back_home", "fig6_charging"):
        assert m[stem]["event"] is None and m[stem]["step"] == 5
    assert "no robot charged" in m["fig6_charging"]["reason"]


def test_refuses_a_non_empty_out_dir_and_a_bad_dpi(tmp_path, capsys):
    from conftest import LEVELS

    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert main(["figures", str(LEVELS / "paper.json"), "--out", str(out), "--steps", "5"]) == 2
    assert (out / "keep.txt").read_text() == "x" and len(list(out.iterdir())) == 1
    assert main(["figures", str(LEVELS / "paper.json"), "--out", str(tmp_path / "p"), "--dpi", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("pfarena: error: ") for line in err)
    assert not (tmp_path / "p").exists()


def test_field_view_frame_shows_a_robot_heading_for_the_charger(figs, trace, paper_level):
    out, manifest, _ = figs
    fv = manifest["field_view"]
    with Image.open(out / fv["file"]) as im:
        im.verify()
    with Image.open(out / fv["file"]) as im:
        assert im.size == (fv["width"], fv["height"]) == (600, 600 + 18)  # --scale 30 on a 20 x 20 world
    assert fv["mode"] == "to_charger"
    assert trace[(fv["step"], fv["robot"])]["mode"] == "to_charger"
    assert trace[(fv["step"], fv["robot"])]["target"] == paper_level.chargers[0].id


def test_gallery_is_up_to_date(paper_level):
    """docs/gallery and the numbers quoted in docs/figures.md come from this run; when the level or
    the simulator changes, regenerate: pfarena figures levels/paper.json --out docs/gallery --overwrite
    (and update the numbers in docs/figures.md)."""
    from conftest import REPO

    from pfarena.report import record_run, sum_variant

    manifest = json.loads((REPO / "docs" / "gallery" / "figures.json").read_text())
    steps = manifest["steps"]
    rec = record_run(paper_level, steps)
    assert manifest["metrics"] == rec.metrics, "docs/gallery is stale"
    assert {k: v["step"] for k, v in FG.choose_moments(rec).items()} == {
        k: manifest["figures"][k]["step"] for k in FG.SNAPSHOT_TITLES}
    summ = record_run(sum_variant(paper_level), steps)
    assert manifest["figures"]["fig8_sum_vs_switch"]["sum_totals"] == summ.metrics["totals"]
    doc = (REPO / "docs" / "figures.md").read_text()
    t, s = rec.metrics["totals"], summ.metrics["totals"]
    for quoted in (f"| goal -> home trips | {t['trips']} | {s['trips']} |", f"| charges | {t['charges']} | {s['charges']} |",
                   f"{t['min_battery']:.1f} %", f"{s['stalled_steps']}"):
        assert quoted in doc, quoted
