"""`pfarena play` features: --field-of, --apng, --mp4 (and its missing-extra message), --show, progress."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from PIL import Image

from pfarena.cli import main
from pfarena.cli import play as play_cli


@pytest.fixture
def paper(paper_level):
    from conftest import LEVELS

    return str(LEVELS / "paper.json")


# --------------------------------------------------------------------------------------------
# --field-of
# --------------------------------------------------------------------------------------------


def _sim_at(level, steps):
    from pfarena.sim import Simulation

    sim = Simulation(level)
    for _ in range(steps):
        sim.step()
    return sim


@pytest.mark.parametrize("mode", ["switch", "sum"])
def test_field_view_is_the_field_the_robot_sees(paper_level, mode):
    """The cached-static + vectorised-dynamic heatmap equals Simulation.potential on every pixel,
    for every robot, including one heading to its charger (its battery-scaled term)."""
    from pfarena.render.fieldview import FieldView
    from pfarena.render.frames import FrameRenderer

    level = paper_level.with_overrides({"controller.mode": mode})
    sim = _sim_at(level, 445)
    if mode == "switch":  # go on until a robot heads to its charger (the battery-scaled term)
        while "to_charger" not in sim.mode_names() and sim.step_count < 3000:
            sim.step()
        assert sim.mode_names().count("to_charger") >= 1, "the paper run has a robot heading to its charger"
    r = FrameRenderer(level, scale=8)
    pts = r.pixel_centres()
    for i in range(sim.n):
        view = FieldView(r, i)
        got = view.values(sim.positions, *sim.attractor_terms(i))
        want = sim.potential(i, pts).reshape(r.world_h, r.width)
        np.testing.assert_allclose(got, want, atol=1e-4, rtol=0)


def test_field_view_caches_the_static_layer(paper_level, monkeypatch):
    """After construction, a frame evaluates only the dynamic terms: the Gaussian routine of
    pfarena.field (used for the obstacles) is never called again, yet the frame still changes."""
    import pfarena.field as F
    from pfarena.render.fieldview import FieldView
    from pfarena.render.frames import FrameRenderer

    sim = _sim_at(paper_level, 10)
    r = FrameRenderer(paper_level, scale=8)
    view = FieldView(r, 0)

    def forbidden(*a, **k):
        raise AssertionError("static layer recomputed")

    monkeypatch.setattr(F, "gaussian_potential", forbidden)
    a = view.values(sim.positions, *sim.attractor_terms(0))
    for _ in range(40):
        sim.step()
    b = view.values(sim.positions, *sim.attractor_terms(0))
    assert np.abs(a - b).max() > 0.01  # other robots moved
    img = view.frame(sim.snapshot(), *sim.attractor_terms(0))
    assert img.size == (r.width, r.height)


def test_robust_colour_scale_survives_outliers():
    from pfarena.render.fieldview import robust_unit

    v = np.linspace(-4.0, 30.0, 10_000)
    v[0], v[-1] = -1e9, 1e9  # a singular well and a huge bowl
    t = robust_unit(v)
    assert t.min() == 0.0 and t.max() == 1.0
    mid = t[100:-100]
    assert np.all(np.diff(mid) >= 0)
    assert np.ptp(mid) > 0.9  # the ordinary range still spans the colour scale


def test_play_field_of_changes_the_frames(paper, tmp_path):
    plain, field = tmp_path / "plain", tmp_path / "field"
    assert main(["play", paper, "--steps", "30", "--every", "10", "--scale", "10", "--frames", str(plain)]) == 0
    assert main(["play", paper, "--steps", "30", "--every", "10", "--scale", "10", "--frames", str(field),
                 "--field-of", "r2"]) == 0
    names = sorted(p.name for p in field.iterdir())
    assert names == sorted(p.name for p in plain.iterdir()) and len(names) == 4
    for name in names:
        a = np.asarray(Image.open(plain / name).convert("RGB"), dtype=int)
        b = np.asarray(Image.open(field / name).convert("RGB"), dtype=int)
        assert a.shape == b.shape
        assert (np.abs(a - b).sum(axis=2) > 30).mean() > 0.3  # the background is another field
    f0 = np.asarray(Image.open(field / names[0]).convert("RGB"), dtype=int)
    f2 = np.asarray(Image.open(field / names[2]).convert("RGB"), dtype=int)
    assert (np.abs(f0 - f2).sum(axis=2) > 0).mean() > 0.01  # updated every frame


def test_field_of_bad_robot_and_missing_frames(paper, tmp_path, capsys):
    assert main(["play", paper, "--steps", "5", "--frames", str(tmp_path / "f"), "--field-of", "r22"]) == 2
    assert main(["play", paper, "--steps", "5", "--field-of", "r2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].startswith("pfarena: error: --field-of: no robot 'r22'") and "did you mean 'r2'" in err[0]
    assert err[1].startswith("pfarena: error: --field-of draws into frames")
    assert len(err) == 2
    assert not (tmp_path / "f").exists()


# --------------------------------------------------------------------------------------------
# --apng, --mp4
# --------------------------------------------------------------------------------------------


def test_apng(paper, tmp_path):
    out = tmp_path / "run.png"
    assert main(["play", paper, "--steps", "25", "--every", "5", "--scale", "10", "--apng", str(out)]) == 0
    with Image.open(out) as im:
        assert im.format == "PNG" and im.is_animated
        assert im.n_frames == math.ceil(25 / 5) + 1  # and the final state
        assert im.size == (200, 200 + 18)
        first = np.asarray(im.convert("RGB"))
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"))
    assert not np.array_equal(first, last)


def test_mp4(paper, tmp_path):
    ffmpeg = pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "run.mp4"
    # scale 10.5 -> 210 x 228: even; scale 9.5 -> 190 x 208 too; use 9.55 -> 191 wide (odd, padded)
    assert main(["play", paper, "--steps", "30", "--every", "5", "--scale", "9.55", "--mp4", str(out)]) == 0
    reader = ffmpeg.read_frames(str(out))
    meta = next(reader)
    frames = list(reader)
    assert len(frames) == 7
    assert meta["size"] == (192, 210)  # 191 x 209 padded to even
    assert meta["fps"] == pytest.approx(20.0)


def test_mp4_without_the_extra_names_it_and_writes_nothing(paper, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import raises ImportError
    out, frames = tmp_path / "run.mp4", tmp_path / "frames"
    assert main(["play", paper, "--steps", "10", "--frames", str(frames), "--mp4", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pfarena: error: ")
    assert "pip install 'pfarena[video]'" in err
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------
# --show
# --------------------------------------------------------------------------------------------


def _space(fig):
    from matplotlib.backend_bases import KeyEvent

    fig.canvas.callbacks.process("key_press_event", KeyEvent("key_press_event", fig.canvas, " "))


def test_live_window_space_pauses_and_resumes():
    from pfarena.render.live import LiveWindow

    frames = [Image.new("RGB", (40, 30), (k * 20, 0, 0)) for k in range(6)]
    pulled = []

    def advance():
        if len(pulled) == 5:
            return None
        pulled.append(1)
        return frames[len(pulled)]

    win = LiveWindow(advance, frames[0], interval_ms=10)
    win.update()
    assert len(pulled) == 1 and win.image.get_array()[0, 0, 0] == 20
    _space(win.fig)
    assert win.paused
    for _ in range(3):
        win.update()
    assert len(pulled) == 1  # paused: nothing pulled
    assert "paused" in win.status.get_text()
    _space(win.fig)
    assert not win.paused
    for _ in range(10):
        win.update()
    assert len(pulled) == 5 and win.finished and win.frames_shown == 6
    assert win.image.get_array()[0, 0, 0] == 100
    calls = []
    assert win.run(show=lambda w: calls.append(w)) == 6 and calls == [win]


def test_play_show_drives_the_run(paper, monkeypatch, capsys):
    seen = {}

    def fake_show(win):
        win.update()
        _space(win.fig)
        win.update()  # paused: no step
        seen["paused_frames"] = win.frames_shown
        _space(win.fig)
        while not win.finished:
            win.update()
        seen["frames"] = win.frames_shown

    monkeypatch.setattr(play_cli, "SHOW", fake_show)
    assert main(["play", paper, "--show", "--steps", "25", "--every", "10", "--scale", "8", "--field-of", "r1"]) == 0
    assert seen == {"paused_frames": 2, "frames": 1 + 3}
    assert "25 of 25 steps shown live" in capsys.readouterr().out


def test_show_refuses_without_a_display_or_with_file_outputs(paper, tmp_path, capsys):
    import matplotlib

    assert matplotlib.get_backend().lower() == "agg"
    assert main(["play", paper, "--show", "--steps", "5"]) == 1
    assert main(["play", paper, "--show", "--steps", "5", "--gif", str(tmp_path / "a.gif")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--show needs a window" in err[0] and "drop --gif" in err[1] and len(err) == 2
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------
# progress
# --------------------------------------------------------------------------------------------


def test_progress_bar_on_request_and_quiet_otherwise(paper, tmp_path, capsys):
    assert main(["play", paper, "--steps", "40", "--progress"]) == 0
    err = capsys.readouterr().err
    assert "play:" in err and "/40 [" in err  # a tqdm bar with the total (and an ETA once it ticks)
    assert main(["play", paper, "--steps", "40"]) == 0  # stderr is not a terminal under pytest
    assert capsys.readouterr().err == ""
    assert main(["figures", paper, "--out", str(tmp_path / "f"), "--steps", "10", "--dpi", "20", "--no-compare",
                 "--progress"]) == 0
    assert "figures" in capsys.readouterr().err
