"""`pfarena report`: Markdown + self-contained HTML with every metric, parameter and event."""

from __future__ import annotations

import base64
import contextlib
import html
import io
import json
import re

import pytest
from PIL import Image

from pfarena.cli import main
from pfarena.level import PARAMS
from pfarena.render import figures as FG
from pfarena.report import MAX_TIMELINE, ROBOT_COLUMNS, _fmt, _header_html, flatten_metrics, robot_header

STEPS = 900  # the first charge of paper.json happens near step 780
DPI = 40


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    from conftest import LEVELS

    out = tmp_path_factory.mktemp("rep") / "report"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        assert main(["report", str(LEVELS / "paper.json"), "--out", str(out), "--steps", str(STEPS),
                     "--dpi", str(DPI)]) == 0
    md = (out / "report.md").read_text(encoding="utf-8")
    page = (out / "report.html").read_text(encoding="utf-8")
    metrics = json.loads((out / "metrics.json").read_text())
    (out.parent / "stdout.txt").write_text(stdout.getvalue())
    return out, md, page, metrics


def test_summary_line_counts_every_png(report):
    out, _, _, _ = report
    pngs = list((out / "figures").glob("*.png"))
    assert len(pngs) == 12
    line = (out.parent / "stdout.txt").read_text().strip()
    assert "with 12 PNGs (11 figures and field_view.png); trips " in line, line
    assert line.count("(") == line.count(")") == 1


def test_metric_units(report):
    _, md, page, metrics = report
    assert f"| time | {_fmt(metrics['time'])} | s |" in md
    assert f"<td>time</td><td>{_fmt(metrics['time'])}</td><td>s</td>" in page
    assert f"| totals.min_battery | {_fmt(metrics['totals']['min_battery'])} | % |" in md
    assert "| totals.trips | " in md and f"| totals.trips | {metrics['totals']['trips']} |  |" in md
    assert "| min_battery (%) |" in md and "<th>distance (world units)</th>" in page


def test_timeline_wording(report, paper_level):
    from pfarena.sim import Simulation

    _, md, _, _ = report
    assert "(a goal)" not in md and "(a home)" not in md and "% after" not in md
    goal, home, charger = paper_level.goals[0].id, paper_level.homes[0].id, paper_level.chargers[0].id
    events = [e for snap in Simulation(paper_level).run(STEPS) for e in snap.events]
    g = next(e for e in events if e.kind == "goal")
    assert f"| {g.step} | {g.step * paper_level.run.dt:.1f} | {g.robot} | goal | arrived at goal '{goal}' |" in md
    h = next(e for e in events if e.kind == "home")
    assert f"| {h.robot} | home | arrived at home '{home}' |" in md
    c = next(e for e in events if e.kind == "charge")
    # the charge event carries the battery on arrival, below the threshold, before charging
    assert c.value < paper_level.switch_threshold
    assert (f"| {c.step} | {c.step * paper_level.run.dt:.1f} | {c.robot} | charge | arrived at charger "
            f"'{charger}' with {c.value:.1f} % and started charging |") in md


def test_outputs(report):
    out, _, _, _ = report
    assert sorted(p.name for p in out.iterdir()) == ["figures", "metrics.json", "report.html", "report.md"]
    assert sorted(p.name for p in (out / "figures").iterdir()) == sorted(
        [f"{s}.png" for s in FG.FIGURES] + ["figures.json", "field_view.png"])


def test_metrics_are_those_of_the_run(report, paper_level):
    from pfarena.sim import Simulation

    _, _, _, metrics = report
    sim = Simulation(paper_level)
    for _ in sim.run(STEPS):
        pass
    assert metrics == sim.metrics()


def test_every_metric_appears_with_its_value(report):
    _, md, page, metrics = report
    flat = flatten_metrics({k: v for k, v in metrics.items() if k != "robots"})
    assert len(flat) > 10
    for key, value in flat:
        assert f"| {key} | {_fmt(value)} |" in md, key
        assert f"<td>{html.escape(key)}</td><td>{html.escape(_fmt(value))}</td>" in page, key
    # every per-robot metric is a column, and each robot's row holds its values in order
    for rid, rm in metrics["robots"].items():
        keys = [k for k, _ in flatten_metrics(rm)]
        assert sorted(keys) == sorted(ROBOT_COLUMNS), "a per-robot metric is missing from the report"
        fr = dict(flatten_metrics(rm))
        row = "| " + " | ".join([rid] + [_fmt(fr[c]) for c in ROBOT_COLUMNS]) + " |"
        assert row in md, rid
        assert "<tr><td>" + "</td><td>".join(html.escape(x) for x in [rid] + [_fmt(fr[c]) for c in ROBOT_COLUMNS]) \
            + "</td></tr>" in page, rid
    assert robot_header()[1:] != ROBOT_COLUMNS
    for col in robot_header():
        assert f"<th>{_header_html(col)}</th>" in page  # may break after _ and . (<wbr>)


def test_every_parameter_appears(report, paper_level):
    _, md, page, _ = report
    for p in PARAMS:
        value = _fmt(getattr(getattr(paper_level, p.section), p.key))
        assert f"| {p.section}.{p.key} | {value} |" in md, p.key
        assert f"<td>{p.section}.{p.key}</td><td>{html.escape(value)}</td>" in page, p.key


def test_timeline_lists_every_event(report, paper_level):
    from pfarena.sim import Simulation

    _, md, page, _ = report
    events = [e for snap in Simulation(paper_level).run(STEPS) for e in snap.events]
    assert 0 < len(events) < MAX_TIMELINE
    kinds = {e.kind for e in events}
    assert {"goal", "home", "charge"} <= kinds
    section = md.split("## Timeline of events", 1)[1].split("## Scene", 1)[0]
    rows = [line for line in section.splitlines() if re.match(r"\| \d+ \|", line)]
    assert len(rows) == len(events)
    for e, row in zip(events, rows):
        assert row.startswith(f"| {e.step} | {e.step * paper_level.run.dt:.1f} | {e.robot} | {e.kind} |"), row
    assert page.count('<tr class="kind-') == len(events)


def test_html_is_self_contained(report):
    out, _, page, _ = report
    srcs = re.findall(r'src="([^"]*)"', page)
    assert len(srcs) == len(FG.FIGURES) + 1  # and the field view
    assert not re.search(r'(href|src)="(https?:|//|figures/)', page)
    assert "<link" not in page and "<script" not in page
    manifest = json.loads((out / "figures" / "figures.json").read_text())
    sizes = [FG.pixel_size(stem, DPI) for stem in manifest["figures"]]
    sizes.append((manifest["field_view"]["width"], manifest["field_view"]["height"]))
    files = [f"{stem}.png" for stem in manifest["figures"]] + [manifest["field_view"]["file"]]
    for src, file, size in zip(srcs, files, sizes, strict=True):
        assert src.startswith("data:image/png;base64,")
        raw = base64.b64decode(src.split(",", 1)[1])
        assert raw == (out / "figures" / file).read_bytes()
        with Image.open(io.BytesIO(raw)) as im:
            assert im.size == size


def test_markdown_links_the_figure_files(report):
    out, md, _, _ = report
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(links) == len(FG.FIGURES) + 1
    for link in links:
        assert (out / link).is_file(), link


def test_a_failing_report_leaves_nothing(tmp_path, monkeypatch, capsys):
    from conftest import LEVELS

    import pfarena.report as R

    def boom(*a, **k):
        raise RuntimeError("html writer failed")

    monkeypatch.setattr(R, "render_html", boom)
    out = tmp_path / "rep"
    assert main(["report", str(LEVELS / "paper.json"), "--out", str(out), "--steps", "20", "--dpi", "30",
                 "--no-compare"]) == 1
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
    assert capsys.readouterr().err.strip() == "pfarena: error: html writer failed"
