"""Changing a parameter without editing JSON: ``--set`` on play/check/report/figures and
``pfarena level set FILE SECTION.KEY VALUE``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from pfarena.cli import build_parser, main
from pfarena.level import load_level

PAPER = Path(__file__).resolve().parent.parent / "levels" / "paper.json"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("command", ["play", "check", "report", "figures"])
def test_every_run_command_takes_set(command):
    extra = ["--out", "x"] if command in ("report", "figures") else []
    args = build_parser().parse_args([command, "L.json", *extra, "--set", "field.beta=3", "--set", "controller.mode=sum"])
    assert args.sets == ["field.beta=3", "controller.mode=sum"]


def test_check_set_changes_the_run(capsys):
    code, out, _ = run(capsys, "check", PAPER, "--set", "run.steps=7", "--set", "controller.mode=sum")
    assert "7 steps" in out.splitlines()[0] and "mode sum" in out.splitlines()[0]


@pytest.mark.parametrize("arg, message", [
    ("field.bta=3", "--set: field.bta: unknown parameter (did you mean 'field.beta'?)"),
    ("field.beta=-1", "--set: field.beta: must be >= 1e-9, got -1"),
    ("field.beta=1:3:3", "--set field.beta=1:3:3: one value per run (lists and ranges are for `pfarena sweep`)"),
    ("beta", "--set 'beta': expected SECTION.KEY=VALUES, e.g. field.beta=10:60:6"),
    ("run.seed=4", "--set run.seed: use --seed to choose the seed"),
])
def test_set_errors_are_one_line_exit_2(capsys, tmp_path, arg, message):
    frames = tmp_path / "f"
    code, out, err = run(capsys, "play", PAPER, "--steps", "3", "--frames", frames, "--set", arg)
    assert code == 2 and err == f"pfarena: error: {message}\n"
    assert not frames.exists()  # refused before anything was written


def test_set_has_the_sweeps_error_for_the_same_mistake(capsys, tmp_path):
    _, _, sweep_err = run(capsys, "sweep", PAPER, "--set", "field.bta=3", "--out", tmp_path / "s", "--dry-run")
    _, _, play_err = run(capsys, "check", PAPER, "--set", "field.bta=3")
    assert sweep_err == play_err


def test_report_records_the_set_values(capsys, tmp_path):
    out = tmp_path / "rep"
    code, _, err = run(capsys, "report", PAPER, "--out", out, "--steps", "5", "--no-compare", "--set", "field.beta=3.5")
    assert code == 0, err
    md = (out / "report.md").read_text()
    assert "--set field.beta=3.5" in md  # the command line in the header
    assert "| `field.beta` | 3.5 |" in md or "field.beta` | `3.5`" in md or "3.5" in md.split("field.beta", 2)[2][:40]


def test_level_set_key_value(capsys, tmp_path):
    f = tmp_path / "L.json"
    shutil.copy(PAPER, f)
    code, out, err = run(capsys, "level", "set", f, "field.beta", "3")
    assert code == 0, err
    assert "field.beta 2.0 -> 3" in out or "field.beta" in out and "-> 3" in out
    assert load_level(f).field.beta == 3
    code, out, _ = run(capsys, "level", "set", f, "controller.mode", "sum")
    assert code == 0 and load_level(f).controller.mode == "sum"
    code, out, _ = run(capsys, "level", "set", f, "run.steps", "123")
    assert code == 0 and load_level(f).run.steps == 123
    code, out, _ = run(capsys, "level", "set", f, "field.beta", "default")
    assert code == 0 and load_level(f).field.beta == 2.0 and json.loads(f.read_text())["field"]["beta"] == 2.0


@pytest.mark.parametrize("argv, message", [
    (["field.beta", "-1"], "field.beta: must be >= 1e-9, got -1"),
    (["field.beta", "lots"], "field.beta: must be a number, got a string"),
    (["field.bta", "1"], "field.bta: unknown parameter (did you mean 'field.beta'?)"),
    (["controller.mode", "sun"], "controller.mode: must be one of sum, switch; got 'sun' (did you mean 'sum'?)"),
    (["run.steps", "2.5"], "run.steps: must be a whole number, got 2.5"),
])
def test_level_set_refuses_bad_values_and_leaves_the_file(capsys, tmp_path, argv, message):
    f = tmp_path / "L.json"
    shutil.copy(PAPER, f)
    before = f.read_bytes()
    code, out, err = run(capsys, "level", "set", f, *argv)
    assert code == 2 and err == f"pfarena: error: {f}: {message}\n"
    assert f.read_bytes() == before


def test_level_random_help_explains_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["level", "random", "--help"])
    out = capsys.readouterr().out
    for flag, words in (("--robots", "number of robots"), ("--obstacles", "obstacles"), ("--seed", "same seed")):
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(flag))
        assert words in line or words in out.split(flag, 2)[2][:120], flag


def test_level_set_works_on_a_draft_in_progress(capsys, tmp_path):
    f = tmp_path / "d.json"
    assert run(capsys, "level", "new", f)[0] == 0
    code, out, err = run(capsys, "level", "set", f, "field.beta", "3")
    assert code == 0 and "not playable yet" in out
    assert json.loads(f.read_text())["field"] == {"beta": 3}


def test_figures_runs_the_level_with_the_set_values(capsys, tmp_path, monkeypatch):
    import pfarena.report as report

    seen = {}

    def fake_make_figures(level, out_dir, steps, seed, dpi, on_step=None, compare=True):
        seen["level"] = level
        return {"figures": {}}, None

    monkeypatch.setattr(report, "make_figures", fake_make_figures)
    code, out, err = run(capsys, "figures", PAPER, "--out", tmp_path / "figs", "--set", "field.beta=2.5",
                         "--set", "controller.mode=sum", "--no-compare")
    assert code == 0, err
    assert (seen["level"].field.beta, seen["level"].controller.mode) == (2.5, "sum")
