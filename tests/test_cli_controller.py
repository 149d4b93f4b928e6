"""``--controller MODULE:CLASS`` on play, check, figures and sweep: a user's file outside the package."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from pfarena.cli import main

PAPER = str(Path(__file__).resolve().parent.parent / "levels" / "paper.json")

USER = '''
import numpy as np


class Straight:
    """Head for the current target at top speed, slowing down within a unit of it."""

    def __init__(self, level):
        self.slow = 1.0

    def command(self, state):
        to = state.target_positions - state.positions
        d = np.hypot(to[:, 0], to[:, 1])[:, None]
        return to / np.maximum(d, 1e-9) * np.minimum(state.max_speed, state.max_speed * d / self.slow)


class NaN:
    def command(self, state):
        return np.full((state.n, 2), np.nan)


class Raises:
    def command(self, state):
        raise KeyError("gain")


class Flat:
    def command(self, state):
        return np.zeros(state.n)
'''


@pytest.fixture
def user(tmp_path):
    d = tmp_path / "elsewhere"
    d.mkdir()
    (d / "my_ctrl.py").write_text(USER)
    return d / "my_ctrl.py"


def test_play_runs_a_controller_from_a_file_with_frames_metrics_and_trace(tmp_path, user, capsys):
    out = tmp_path / "out"
    rc = main(["play", PAPER, "--steps", "200", "--every", "100", "--controller", f"{user}:Straight",
               "--frames", str(out / "f"), "--metrics", str(out / "m.json"), "--trace", str(out / "t.csv")])
    assert rc == 0, capsys.readouterr().err
    m = json.loads((out / "m.json").read_text())
    assert m["controller"] == f"{user}:Straight" and m["steps"] == 200 and m["totals"]["goal_arrivals"] >= 1
    assert sorted(p.name for p in (out / "f").iterdir()) == ["frame_00000.png", "frame_00001.png", "frame_00002.png"]
    rows = list(csv.DictReader((out / "t.csv").open()))
    assert len(rows) == 200 * 5
    # the straight line has no brake: the robots run into each other, and the contacts are counted
    assert m["totals"]["contacts"] > 0


def test_brake_opt_in_prevents_the_contacts(tmp_path, user):
    args = ["play", PAPER, "--steps", "200", "--controller", f"{user}:Straight"]
    assert main(args + ["--metrics", str(tmp_path / "a.json")]) == 0
    assert main(args + ["--brake", "--metrics", str(tmp_path / "b.json")]) == 0
    a, b = (json.loads((tmp_path / f).read_text())["totals"]["contacts"] for f in ("a.json", "b.json"))
    assert a > 0 and b < a


def test_a_module_spec_works_and_gives_the_field(tmp_path):
    assert main(["play", PAPER, "--steps", "300", "--metrics", str(tmp_path / "a.json")]) == 0
    assert main(["play", PAPER, "--steps", "300", "--metrics", str(tmp_path / "b.json"),
                 "--controller", "pfarena.controllers.field:FieldController"]) == 0
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert b.pop("controller") == "pfarena.controllers.field:FieldController" and a == b


@pytest.mark.parametrize("spec, rc, message", [
    ("{u}:NaN", 2, "controller NaN.command: robot 'r1' has a non-finite velocity (nan)"),
    ("{u}:Flat", 2, "controller Flat.command: expected shape (5, 2)"),
    ("{u}:Raises", 1, "controller Raises.command raised at step 1: KeyError: 'gain'"),
    ("{u}:Straigth", 2, "has no 'Straigth' (did you mean 'Straight'?)"),
    ("{d}/missing.py:X", 2, "no such file"),
    ("no_such_module:X", 2, "no module named 'no_such_module'"),
    ("{u}", 2, "expected MODULE:CLASS or FILE.py:CLASS"),
])
def test_bad_controllers_get_one_line_and_the_right_exit_code(tmp_path, user, capsys, spec, rc, message):
    spec = spec.format(u=user, d=user.parent)
    metrics = tmp_path / "m.json"
    assert main(["play", PAPER, "--steps", "20", "--controller", spec, "--metrics", str(metrics)]) == rc
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and err.startswith("pfarena: error: ")
    assert not metrics.exists()  # nothing is written


def test_no_traceback_in_a_real_process(user):
    p = subprocess.run([sys.executable, "-m", "pfarena", "check", PAPER, "--steps", "5", "--controller",
                        f"{user}:Raises"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and "Traceback" not in p.stderr and p.stderr.count("\n") == 1


def test_brake_without_controller_is_refused(capsys):
    assert main(["check", PAPER, "--steps", "5", "--brake"]) == 2
    assert "--brake applies to --controller" in capsys.readouterr().err


def test_check_figures_and_sweep_take_the_controller(tmp_path, user, capsys):
    assert main(["check", PAPER, "--steps", "100", "--controller", f"{user}:Straight"]) == 1  # it collides
    out = capsys.readouterr().out
    assert f"controller {user}:Straight" in out and "FAIL" in out
    assert main(["figures", PAPER, "--steps", "60", "--controller", f"{user}:Straight",
                 "--out", str(tmp_path / "fig")]) == 0
    man = json.loads((tmp_path / "fig" / "figures.json").read_text())
    assert "fig8_sum_vs_switch" not in man["figures"] and man["metrics"]["steps"] == 60
    assert main(["sweep", PAPER, "--steps", "40", "--seeds", "0,1", "--workers", "1", "--no-plots",
                 "--controller", f"{user}:Straight", "--out", str(tmp_path / "sw")]) == 0
    rows = list(csv.DictReader((tmp_path / "sw" / "runs.csv").open()))
    assert len(rows) == 2 and all(r["status"] == "ok" and r["controller"] == f"{user}:Straight" for r in rows)
    assert all(int(r["contacts"]) > 0 for r in rows)
    assert main(["sweep", PAPER, "--steps", "40", "--controller", f"{user}:Nope", "--out", str(tmp_path / "sw2")]) == 2
