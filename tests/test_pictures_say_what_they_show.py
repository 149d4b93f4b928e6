"""Frames, figures, plots and the report show what they claim: a legend with a scale bar and a
colour bar on request, trails visible over any heatmap, labels with units and out of the data's
way, sweep plots that state their fixed settings, and report tables that fit the page."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pfarena.cli import main
from pfarena.level import load_level

PAPER = Path(__file__).resolve().parent.parent / "levels" / "paper.json"


@pytest.fixture(scope="module")
def paper():
    return load_level(PAPER)


def _first_snap(level):
    from pfarena.sim import Simulation

    sim = Simulation(level)
    return sim, sim.snapshot()


def test_legend_strip_has_a_true_scale_bar_and_the_heatmaps_colours(paper):
    from pfarena.render.frames import HEAT_LEVELS, FrameRenderer

    plain = FrameRenderer(paper, scale=30)
    r = FrameRenderer(paper, scale=30, legend=True)
    assert r.width == plain.width and r.height == plain.height + r.legend_h and r.world_h == plain.world_h
    sim, snap = _first_snap(paper)
    r.observe(snap)
    plain.observe(snap)
    img = np.asarray(r.render(snap))  # palette indices
    top = r.height - r.legend_h
    assert (img[:top] == np.asarray(plain.render(snap))).all()  # the world is drawn exactly as before
    strip = img[top:]
    # the scale bar: a solid run of ink exactly units * scale pixels (+1) long
    ink = r.c["INK"]
    runs = []
    for row in strip[1:]:  # below the strip's top rule
        k = 0
        for v in row:
            k = k + 1 if v == ink else 0
            runs.append(k)
    assert max(runs) == round(r.scale_bar_units() * r.scale) + 1
    assert r.scale_bar_units() == 5  # 600 px wide world of 20 units: the longest bar within a quarter
    # the colour bar: the heatmap's whole palette range, low to high
    heat = np.unique(strip[strip < HEAT_LEVELS])
    assert heat.min() <= 5 and heat.max() >= HEAT_LEVELS - 5


def test_field_view_legend_names_the_field_and_trails_keep_a_halo(paper):
    from pfarena.render.fieldview import FieldView
    from pfarena.render.frames import FrameRenderer

    r = FrameRenderer(paper, scale=20, legend=True, trail=40)
    bare = FrameRenderer(paper, scale=20, legend=True, trail=1)
    sim = __import__("pfarena.sim", fromlist=["Simulation"]).Simulation(paper)
    snap = sim.snapshot()
    for x in (r, bare):
        x.observe(snap)
    for _ in range(40):
        snap = sim.step()
        r.observe(snap)
        bare.observe(snap)
    view, vbare = FieldView(r, 1), FieldView(bare, 1)
    a = np.asarray(view.frame(snap, *sim.attractor_terms(1)))
    b = np.asarray(vbare.frame(snap, *sim.attractor_terms(1)))
    top = r.height - r.legend_h
    paper_px = r.c["PAPER"]
    # with trails, many more light halo pixels over the (orange) field than without
    assert (a[:top] == paper_px).sum() > (b[:top] == paper_px).sum() + 500
    # the legend's colour-bar caption differs from the obstacle one
    plain = np.asarray(r.render(snap))
    assert not (a[top:] == plain[top:]).all()


def test_play_legend_makes_taller_frames(tmp_path, capsys):
    assert main(["play", str(PAPER), "--steps", "5", "--scale", "10", "--frames", str(tmp_path / "a")]) == 0
    assert main(["play", str(PAPER), "--steps", "5", "--scale", "10", "--legend", "--frames", str(tmp_path / "b")]) == 0
    with Image.open(tmp_path / "a" / "frame_00000.png") as a, Image.open(tmp_path / "b" / "frame_00000.png") as b:
        assert a.width == b.width and b.height > a.height + 40


def test_fig7_threshold_label_is_out_of_the_datas_way(paper):
    from pfarena.render import figures as FG
    from pfarena.report import record_run

    rec = record_run(paper, steps=200)
    fig = FG.fig_battery(rec)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    ax = fig.axes[0]
    labels = [t for t in ax.texts if "threshold" in t.get_text()]
    assert len(labels) == 1
    box, area = labels[0].get_window_extent(canvas.get_renderer()), ax.get_window_extent()
    assert box.x0 >= area.x1  # in the right margin: no battery curve or charge drop can cross it
    assert box.x1 <= fig.bbox.x1 and area.y0 <= (box.y0 + box.y1) / 2 <= area.y1


def test_fig9_left_panel_has_units():
    from pfarena.render import figures as FG

    fig = FG.fig_stall_band(steps=50)
    left = fig.axes[0]
    assert left.get_xlabel() == "x (world units)" and left.get_ylabel() == "y (world units)"


def test_sweep_plots_state_the_fixed_settings_and_std_stops_at_zero(tmp_path, monkeypatch):
    import matplotlib.axes

    from pfarena.sweep import fixed_settings, plot_summary

    rows = [{"status": "ok", "level": "paper", "level_hash": "h", "seed": s, "steps": 300,
             "field.beta": b, "controller.noise": 0.01, "trips": t}
            for b, ts in ((1, (0, 0, 3)), (2, (1, 1, 1))) for s, t in enumerate(ts)]
    keys = ["field.beta", "controller.noise"]
    text = fixed_settings(rows, keys)
    assert text == "fixed: level paper, 300 steps, controller.noise=0.01; every other parameter as in the level file"
    bands = []
    real = matplotlib.axes.Axes.fill_between
    monkeypatch.setattr(matplotlib.axes.Axes, "fill_between",
                        lambda self, x, lo, hi, **kw: bands.append((kw.get("label"), list(lo))) or real(self, x, lo, hi, **kw))
    texts = []
    import matplotlib.figure

    real_text = matplotlib.figure.Figure.text
    monkeypatch.setattr(matplotlib.figure.Figure, "text",
                        lambda self, x, y, s, **kw: texts.append(s) or real_text(self, x, y, s, **kw))
    written = plot_summary(rows, keys, "trips", tmp_path)
    assert [p.name for p in written] == ["lines_trips_field.beta.png"]
    std = [lo for label, lo in bands if label == "± std"]
    assert std and min(std[0]) == 0.0  # mean 1, std 1.41 at beta=1: the band is cut at 0, not at -0.41
    assert text in texts


def test_report_tables_fit_and_code_is_code(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", str(PAPER), "--out", str(out), "--steps", "20", "--no-compare"]) == 0
    page = (out / "report.html").read_text()
    body = page.split("</style>", 1)[1]
    import re

    visible = re.sub(r'src="data:[^"]+"', "", body)
    assert "`" not in visible  # Markdown code spans became <code>
    assert "<code>pfarena play</code>" in visible
    assert '<div class="wide">\n<table>' in visible and "contacts.<wbr>obstacle" in visible


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs chromium to lay out the page")
def test_report_tables_fit_1280px_in_a_browser(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", str(PAPER), "--out", str(out), "--steps", "20", "--no-compare"]) == 0
    page = (out / "report.html").read_text()
    probe = ("<script>window.addEventListener('load',()=>{const o=[];document.querySelectorAll('table').forEach("
             "t=>{const d=t.parentElement;o.push([Math.round(t.getBoundingClientRect().right),"
             "d.scrollWidth,d.clientWidth])});const p=document.createElement('pre');p.id='m';"
             "p.textContent=JSON.stringify({vw:document.documentElement.clientWidth,t:o});"
             "document.body.appendChild(p)})</script>")
    (out / "m.html").write_text(page.replace("</body>", probe + "</body>"))
    dom = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--window-size=1280,900",
                          "--dump-dom", (out / "m.html").as_uri()], capture_output=True, text=True, timeout=120).stdout
    import json
    import re

    m = json.loads(re.search(r'<pre id="m">([^<]*)</pre>', dom).group(1))
    for right, scroll, client in m["t"]:
        assert right <= m["vw"] and scroll <= client  # nothing runs off the page or hides behind a scrollbar
