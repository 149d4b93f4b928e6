"""pfarena sweep: value syntax, up-front validation, rows that match a direct run, resuming,
failed runs, Ctrl-C, plots, many levels, and the same table from every executor."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pfarena import sweep as sw
from pfarena.cli import main
from pfarena.level import LevelError, load_level

REPO = Path(__file__).resolve().parent.parent
PAPER = str(REPO / "levels" / "paper.json")
# A small sweep whose seeds matter (noise > 0): 2 x 2 combinations x 2 seeds = 8 runs.
SMALL = ["--set", "field.beta=1:2:2", "--set", "controller.noise=0,0.05", "--seeds", "0:2", "--steps", "40"]


def sweep_cli(out, *extra, level=PAPER):
    args = ["sweep", level, *SMALL, "--out", str(out), *extra] if level else ["sweep", *extra, "--out", str(out)]
    return main(args)


def csv_rows(out) -> list[dict]:
    return sw.read_csv_rows(Path(out) / "runs.csv")


# --------------------------------------------------------------------------------------------
# syntax
# --------------------------------------------------------------------------------------------


def test_range_is_inclusive_with_count_values():
    assert sw.parse_values("field.beta", "10:60:6") == [10, 20, 30, 40, 50, 60]
    assert sw.parse_values("field.alpha", "0.1:0.3:3") == [0.1, 0.2, 0.3]  # no 0.30000000000000004
    assert sw.parse_values("field.beta", "2:2:1") == [2]
    assert sw.parse_values("physics.substeps", "0:8:5") == [0, 2, 4, 6, 8]


def test_lists_single_values_and_choices():
    assert sw.parse_values("field.obstacle_amplitude", "5,10,20") == [5, 10, 20]
    assert sw.parse_values("field.beta", "1.5") == [1.5]
    assert sw.parse_values("field.beta", "1,2,1") == [1, 2]  # duplicates dropped, order kept
    assert sw.parse_values("controller.mode", "sum, switch") == ["sum", "switch"]
    assert sw.parse_set("field.beta=10:60:6") == ("field.beta", [10, 20, 30, 40, 50, 60])


@pytest.mark.parametrize("text, needle", [
    ("field.beta=1:2", "START:STOP:COUNT"),
    ("field.beta=1:2:0", "COUNT must be"),
    ("field.beta=a:2:3", "must be numbers"),
    ("field.beta=", "no value"),
    ("field.beta=1,,2", "empty value"),
    ("field.beta", "expected SECTION.KEY=VALUES"),
    ("run.seed=1,2", "use --seeds"),
])
def test_bad_set_syntax(text, needle):
    with pytest.raises(sw.SweepSpecError, match=needle):
        sw.parse_set(text)


def test_seeds_syntax():
    assert sw.parse_seeds("0:8") == list(range(8))
    assert sw.parse_seeds("3") == [3]
    assert sw.parse_seeds("1,5,9,5") == [1, 5, 9]
    for bad in ("5:2", "a:b", "1:2:3", "-1"):
        with pytest.raises(sw.SweepSpecError):
            sw.parse_seeds(bad)


# --------------------------------------------------------------------------------------------
# planning and validation
# --------------------------------------------------------------------------------------------


def test_plan_is_the_cartesian_product_with_stable_distinct_keys(paper_level):
    src = [sw.LevelSource(paper_level, PAPER)]
    grid = [("field.beta", [1, 2, 3]), ("field.obstacle_amplitude", [5, 10])]
    tasks = sw.plan(src, grid, [0, 1], 50)
    assert len(tasks) == 3 * 2 * 2
    assert len({t.key for t in tasks}) == len(tasks)
    assert [t.key for t in sw.plan(src, grid, [0, 1], 50)] == [t.key for t in tasks]  # deterministic
    combos = {(dict(t.params)["field.beta"], dict(t.params)["field.obstacle_amplitude"], t.seed) for t in tasks}
    assert combos == {(b, a, s) for b in (1.0, 2.0, 3.0) for a in (5.0, 10.0) for s in (0, 1)}
    # the override is really in the level a task runs
    t = tasks[-1]
    assert json.loads(t.level_json)["field"]["beta"] == dict(t.params)["field.beta"]
    # the key changes with the steps and the seed; 1 and 1.0 are the same run
    assert sw.plan(src, grid, [0, 1], 51)[0].key != tasks[0].key
    same = [("field.beta", [1.0]), ("field.obstacle_amplitude", [5.0])]
    assert sw.plan(src, same, [0], 50)[0].key == tasks[0].key
    assert sw.plan(src, same, [1], 50)[0].key == tasks[1].key
    # the key is of the level the run uses: overriding a value with the level's own is the same run
    own = paper_level.field.obstacle_amplitude
    assert (sw.plan(src, [("field.beta", [1]), ("field.obstacle_amplitude", [own])], [0], 50)[0].key
            == sw.plan(src, [("field.beta", [1])], [0], 50)[0].key)


def test_plan_refuses_unknown_keys_and_out_of_range_values(paper_level):
    src = [sw.LevelSource(paper_level, PAPER)]
    with pytest.raises(LevelError, match=r"did you mean 'field.beta'"):
        sw.plan(src, [("field.bta", [1])], [0], 10)
    with pytest.raises(LevelError, match=r"field.beta: must be"):
        sw.plan(src, [("field.beta", [1, -1])], [0], 10)  # the second value is the bad one
    with pytest.raises(LevelError, match=r"controller.mode: .*did you mean 'switch'"):
        sw.plan(src, [("controller.mode", ["sum", "swich"])], [0], 10)


@pytest.mark.parametrize("setting, needle", [
    ("field.bta=1", "did you mean 'field.beta'"),
    ("field.beta=2,-1", "field.beta: must be"),
    ("physics.substeps=0:3:3", "must be a whole number"),
    ("field.beta=1:2", "START:STOP:COUNT"),
])
def test_cli_refuses_bad_overrides_before_anything_runs(tmp_path, capsys, setting, needle):
    out = tmp_path / "res"
    assert main(["sweep", PAPER, "--set", setting, "--out", str(out), "--steps", "5"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pfarena: error: ") and needle in err and err.count("\n") == 1
    assert not out.exists()  # nothing ran, nothing was written


# --------------------------------------------------------------------------------------------
# one sweep, end to end
# --------------------------------------------------------------------------------------------


def test_rows_hold_parameters_and_the_metrics_of_a_direct_run(tmp_path, capsys):
    from pfarena.sim import Simulation

    out = tmp_path / "res"
    assert sweep_cli(out, "--workers", "1") == 0
    rows = csv_rows(out)
    assert len(rows) == 8
    assert list(rows[0]) == sw.columns(["field.beta", "controller.noise"])
    assert {(r["field.beta"], r["controller.noise"], r["seed"]) for r in rows} == {
        (b, n, s) for b in ("1.0", "2.0") for n in ("0.0", "0.05") for s in ("0", "1")}
    assert all(r["status"] == "ok" and r["error"] == "" for r in rows)

    # the row of (beta=2, noise=0.05, seed=1) equals what a direct run reports
    row = next(r for r in rows if r["field.beta"] == "2.0" and r["controller.noise"] == "0.05" and r["seed"] == "1")
    level = load_level(PAPER).with_overrides({"field.beta": 2.0, "controller.noise": 0.05})
    sim = Simulation(level, seed=1)
    for _ in range(40):
        sim.step()
    m = sim.metrics()
    tot = m["totals"]
    assert int(row["trips"]) == tot["trips"] and int(row["charges"]) == tot["charges"]
    assert int(row["depleted"]) == tot["depleted"] and int(row["contacts"]) == tot["contacts"]
    assert float(row["min_battery"]) == tot["min_battery"]
    assert float(row["distance"]) == tot["distance"]
    assert float(row["time_stalled"]) == pytest.approx(tot["stalled_steps"] * level.run.dt)
    assert int(row["contacts_robot_robot"]) == m["contacts"]["robot_robot"]
    assert row["level"] == "paper" and row["steps"] == "40" and row["n_robots"] == "5"
    # noise makes the seeds differ: the sweep really passed the seed to the simulation
    same = [r for r in rows if r["field.beta"] == "2.0" and r["controller.noise"] == "0.05"]
    assert same[0]["distance"] != same[1]["distance"]

    stdout = capsys.readouterr().out
    assert "8 runs = 1 level x 4 combinations x 2 seeds: 0 already done, 8 ran" in stdout
    spec = json.loads((out / "sweep.json").read_text())
    assert spec["runs"] == 8 and spec["grid"]["field.beta"] == [1, 2]


def test_plots_are_written_and_show_the_swept_parameters(tmp_path):
    from PIL import Image

    out = tmp_path / "res"
    assert sweep_cli(out, "--workers", "1", "--metric", "distance") == 0
    names = sorted(p.name for p in out.glob("*.png"))
    assert names == ["heatmap_distance.png", "lines_distance_controller.noise.png",
                     "lines_distance_field.beta.png"]
    for n in names:
        with Image.open(out / n) as im:
            assert im.size[0] > 300 and im.size[1] > 200
            # not a blank canvas: a plot has many colours
            assert len(im.convert("RGB").getcolors(maxcolors=1 << 20)) > 50


def test_heatmap_holds_the_mean_over_seeds(tmp_path):
    rows = [
        {"status": "ok", "level_hash": "h", "seed": s, "a": a, "b": b, "trips": a * 10 + b + s}
        for a in (1, 2) for b in (5, 6) for s in (0, 2)
    ]
    table = sw.replicate_table(rows, ("a", "b"), "trips")
    assert sw._stats(table[(2, 6)].values())[0] == 2 * 10 + 6 + 1  # mean over seeds 0 and 2
    best = sw.best_combination(rows, ("a", "b"), "trips")
    assert best == ({"a": 2, "b": 6}, 27.0, 2)
    assert sw.best_combination(rows, ("a", "b"), "trips", maximize=False)[0] == {"a": 1, "b": 5}
    paths = sw.plot_summary(rows, ["a", "b"], "trips", tmp_path)
    assert {p.name for p in paths} == {"heatmap_trips.png", "lines_trips_a.png", "lines_trips_b.png"}


def _rows(means: dict) -> list[dict]:
    """Two seeds per combination of a, with the given mean trips."""
    return [{"status": "ok", "level_hash": "h", "seed": s, "a": a, "trips": m + d}
            for a, m in means.items() for s, d in ((0, -1), (1, 1))]


def test_best_combinations_keep_ties_and_see_when_all_are_equal():
    b = sw.best_combinations(_rows({1: 5, 2: 9, 3: 7}), ("a",), "trips")
    assert ([c["a"] for c in b.combos], b.mean, b.n, b.all_equal) == ([2], 9.0, (2,), False)
    b = sw.best_combinations(_rows({1: 9, 2: 5, 3: 9, 4: 9}), ("a",), "trips")
    assert [c["a"] for c in b.combos] == [1, 3, 4] and not b.all_equal
    b = sw.best_combinations(_rows({1: 10, 2: 10, 3: 10}), ("a",), "trips")
    assert b.all_equal and b.mean == 10 and b.n_combos == 3
    assert sw.best_combinations(_rows({1: 5, 2: 9, 2.5: 5}), ("a",), "trips", maximize=False).combos == (
        {"a": 1}, {"a": 2.5})


def test_the_summary_line_says_when_every_combination_has_the_same_mean(tmp_path, capsys):
    # two steps: no robot gets anywhere, trips are 0 for every beta
    assert main(["sweep", PAPER, "--set", "field.beta=1:3:3", "--set", "controller.noise=0.01", "--seeds", "0:2",
                 "--steps", "2", "--out", str(tmp_path / "r"), "--workers", "1", "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "  mean trips is 0 for every combination (over 2 replicates each)\n" in out
    assert "best mean" not in out


def test_the_summary_line_lists_tied_combinations():
    from pfarena.cli.sweep import _best_line

    best = sw.best_combinations(_rows({1: 9, 2: 5, 3: 9}), ("a",), "trips")
    assert _best_line(best, "trips", 3) == ("best mean trips: 9, tied between 2 combinations: a=1; a=3 "
                                            "(over 2 replicates each)")
    best = sw.best_combinations(_rows({1: 9, 2: 9, 3: 9, 4: 9, 5: 9, 6: 1}), ("a",), "trips")
    assert _best_line(best, "trips", 6) == ("best mean trips: 9, tied between 5 combinations: a=1; a=2; a=3; +2 more "
                                            "(over 2 replicates each)")
    best = sw.best_combinations(_rows({1: 5, 2: 9}), ("a",), "trips")
    assert _best_line(best, "trips", 2) == "best mean trips: 9 at a=2 (over 2 replicates)"
    best = sw.best_combinations(_rows({1: 4, 2: 4}), ("a",), "trips")
    assert _best_line(best, "trips", 3) == ("mean trips is 4 for every combination with a finished run (2 of 3) "
                                            "(over 2 replicates each)")


@pytest.mark.parametrize("extra, noted", [
    (["--seeds", "0:3"], True),  # paper.json has controller.noise = 0
    (["--seeds", "0:3", "--set", "controller.noise=0,0.0"], True),
    (["--seeds", "0"], False),  # one seed: nothing to say
    ([], False),  # the level's own run.seed
    (["--seeds", "0:3", "--set", "controller.noise=0.01"], False),
    (["--seeds", "0:3", "--set", "controller.noise=0,0.01"], False),  # some runs do use the seed
])
def test_a_note_says_seeds_only_matter_with_noise(tmp_path, capsys, paper_level, extra, noted):
    assert paper_level.controller.noise == 0
    assert main(["sweep", PAPER, "--set", "field.beta=1,2", *extra, "--out", str(tmp_path / "r"), "--dry-run"]) == 0
    captured = capsys.readouterr()
    assert "dry run" in captured.out and "note" not in captured.out
    if noted:
        assert captured.err.startswith("pfarena: note: controller.noise is 0, so the 3 seeds give identical runs")
        assert "--set controller.noise=0.01" in captured.err and captured.err.count("\n") == 1
    else:
        assert captured.err == ""


# --------------------------------------------------------------------------------------------
# resuming, failures, interruption
# --------------------------------------------------------------------------------------------


def test_rerun_skips_finished_runs_and_runs_only_the_missing(tmp_path, capsys):
    out = tmp_path / "res"
    assert sweep_cli(out, "--workers", "1", "--no-plots") == 0
    first = (out / "runs.csv").read_text()
    capsys.readouterr()
    assert sweep_cli(out, "--workers", "1", "--no-plots") == 0
    assert "8 already done, 0 ran" in capsys.readouterr().out
    assert (out / "runs.csv").read_text() == first

    # lose the last four rows, one of them cut short as a crash mid-write would leave it
    journal = out / "journal.jsonl"
    lines = journal.read_text().splitlines(keepends=True)
    journal.write_text("".join(lines[:4]) + lines[4][: len(lines[4]) // 2])
    assert sweep_cli(out, "--workers", "1", "--no-plots") == 0
    assert "4 already done, 4 ran" in capsys.readouterr().out
    assert (out / "runs.csv").read_text() == first

    # a bigger grid in the same directory reuses the runs it shares with the first
    assert main(["sweep", PAPER, "--set", "field.beta=1:3:3", "--set", "controller.noise=0,0.05", "--seeds", "0:2",
                 "--steps", "40", "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    assert "8 already done, 4 ran" in capsys.readouterr().out
    assert len(csv_rows(out)) == 12


def _fail_on_seed_1(task):
    if task.seed == 1:
        raise FloatingPointError("blew up\non two lines")
    return sw.run_task(task)


def test_a_failed_run_is_recorded_and_the_sweep_goes_on(tmp_path, paper_level):
    tasks = sw.plan([sw.LevelSource(paper_level, PAPER)], [("field.beta", [1.0, 2.0])], [0, 1, 2], 20)
    res = sw.run_sweep(tasks, tmp_path, workers=1, runner=_fail_on_seed_1)
    assert (res.total, res.ran, res.errors) == (6, 6, 2)
    rows = csv_rows(tmp_path)
    bad = [r for r in rows if r["status"] == "error"]
    assert [r["seed"] for r in bad] == ["1", "1"]
    assert bad[0]["error"] == "FloatingPointError: blew up on two lines"  # one line
    assert bad[0]["trips"] == ""
    assert all(r["trips"] != "" for r in rows if r["status"] == "ok")
    # errors count as finished ... unless asked to retry them
    again = sw.run_sweep(tasks, tmp_path, workers=1)
    assert (again.ran, again.errors) == (0, 2)
    retried = sw.run_sweep(tasks, tmp_path, workers=1, retry_errors=True)
    assert (retried.ran, retried.errors) == (2, 0)


def _crash_on_seed_3(task):
    if task.seed == 3:
        os._exit(70)  # the worker process dies, as in a crash in native code
    return sw.run_task(task)


def test_a_dying_worker_costs_only_its_runs_and_the_pool_is_restarted(tmp_path, paper_level):
    tasks = sw.plan([sw.LevelSource(paper_level, PAPER)], [], list(range(8)), 20)
    rows = dict((t.seed, r) for t, r in sw.run_process_pool(tasks, 2, _crash_on_seed_3))
    assert sorted(rows) == list(range(8))
    assert rows[3]["status"] == "error" and "worker process died" in rows[3]["error"]
    bad = [s for s, r in rows.items() if r["status"] != "ok"]
    assert 3 in bad and len(bad) <= 4  # the crashed run and at most the others then in flight (window 4)
    for seed, row in rows.items():  # every run that finished matches a direct run
        if row["status"] == "ok":
            direct = sw.run_task(tasks[seed])
            assert (row["trips"], row["distance"]) == (direct["trips"], direct["distance"])


def test_run_task_turns_an_exception_into_an_error_row(paper_level):
    task = sw.plan([sw.LevelSource(paper_level, PAPER)], [], [0], 5)[0]
    broken = sw.Task(**{**task.__dict__, "level_json": task.level_json.replace('"robots":', '"robotz":')})
    row = sw.run_task(broken)
    assert row["status"] == "error" and row["trips"] is None
    assert row["error"].startswith("LevelError: ") and "robotz" in row["error"]
    assert sw.run_task(task)["status"] == "ok"


def test_output_dir_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert sweep_cli(f, "--workers", "1") == 2
    assert "not a directory" in capsys.readouterr().err


def test_a_non_empty_directory_that_is_not_a_sweeps_is_refused(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    for extra in ((), ("--dry-run",)):
        assert sweep_cli(out, "--workers", "1", *extra) == 2
        err = capsys.readouterr().err
        assert err == (f"pfarena: error: {out}: not empty and not a sweep output directory (no journal.jsonl); "
                       "choose another --out\n")
        assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]  # nothing written
    from pfarena.output import OutputError

    with pytest.raises(OutputError, match="not empty"):
        sw.run_sweep([], out)  # the library refuses it too


def test_an_empty_directory_and_a_sweeps_directory_are_accepted(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert sweep_cli(empty, "--workers", "1", "--no-plots", "--seeds", "0") == 0
    assert (empty / "journal.jsonl").read_text().count("\n") == 4
    capsys.readouterr()
    assert sweep_cli(empty, "--workers", "1", "--no-plots", "--seeds", "0") == 0  # resume: not empty, has a journal
    assert "4 already done, 0 ran" in capsys.readouterr().out


def test_a_sweep_interrupted_before_its_first_run_can_be_resumed(tmp_path, paper_level):
    # the journal exists from the start, so a directory a sweep wrote into is always recognised
    out = sw.prepare_out(tmp_path / "res")
    assert (out / "journal.jsonl").read_text() == ""
    sw.write_spec(out, {"runs": 1})
    tasks = sw.plan([sw.LevelSource(paper_level, PAPER)], [], [0], 5)
    assert sw.run_sweep(tasks, out, workers=1).ran == 1


@pytest.mark.skipif(os.name != "posix", reason="process groups and SIGINT")
def test_ctrl_c_keeps_finished_runs_and_the_next_run_resumes(tmp_path):
    out = tmp_path / "res"
    # 12 runs of 1500 steps (about 0.2 s each on one core)
    cmd = [sys.executable, "-m", "pfarena", "sweep", PAPER, "--set", "field.beta=1:2:12", "--steps", "1500",
           "--out", str(out), "--workers", "2", "--no-plots"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO)
    journal = out / "journal.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_text().count("\n") >= 1:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # like Ctrl-C in a terminal: the whole process group
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the sweep finished before the interrupt")  # a very fast machine
    assert proc.returncode == 130
    assert err.count("\n") == 1 and "interrupted" in err and "Traceback" not in err
    kept = csv_rows(out)
    n = len(kept)
    assert 1 <= n < 12 and all(r["status"] == "ok" for r in kept)
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=120)
    assert done.returncode == 0
    assert f"{n} already done, {12 - n} ran" in done.stdout
    assert len(csv_rows(out)) == 12


# --------------------------------------------------------------------------------------------
# executors
# --------------------------------------------------------------------------------------------


def test_process_pool_gives_the_same_table_as_running_in_process(tmp_path, capsys):
    assert sweep_cli(tmp_path / "inline", "--workers", "1", "--no-plots") == 0
    assert "8 ran in" in capsys.readouterr().out
    assert sweep_cli(tmp_path / "pool", "--workers", "2", "--no-plots") == 0
    assert "on process pool (2 workers)" in capsys.readouterr().out
    assert (tmp_path / "pool" / "runs.csv").read_text() == (tmp_path / "inline" / "runs.csv").read_text()


def test_dask_local_cluster_gives_the_same_table_as_the_process_pool(tmp_path, capsys):
    pytest.importorskip("distributed")
    assert sweep_cli(tmp_path / "pool", "--workers", "2", "--no-plots") == 0
    capsys.readouterr()
    assert sweep_cli(tmp_path / "dask", "--dask", "local", "--workers", "2", "--no-plots") == 0
    said = capsys.readouterr().out
    assert "8 ran in" in said and "on dask tcp://127.0.0.1:" in said and "(2 workers)" in said
    pool = (tmp_path / "pool" / "runs.csv").read_text()
    assert (tmp_path / "dask" / "runs.csv").read_text() == pool
    assert len(pool.splitlines()) == 9


def test_dask_scheduler_address_runs_on_that_cluster(tmp_path, paper_level):
    distributed = pytest.importorskip("distributed")
    tasks = sw.plan([sw.LevelSource(paper_level, PAPER)], [("field.beta", [1.0, 2.0])], [0], 20)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        res = sw.run_sweep(tasks, tmp_path / "remote", dask=cluster.scheduler_address)
    assert (res.ran, res.errors) == (2, 0)
    local = sw.run_sweep(tasks, tmp_path / "inline", workers=1)
    assert [r["trips"] for r in res.rows] == [r["trips"] for r in local.rows]


def test_without_dask_the_message_names_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    # a missing optional package is the runtime environment (exit 1), as for play --mp4, not bad input
    assert sweep_cli(tmp_path / "res", "--dask", "local") == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'pfarena[dask]'" in err
    assert not (tmp_path / "res").exists()


# --------------------------------------------------------------------------------------------
# many levels
# --------------------------------------------------------------------------------------------


def test_levels_glob_sweeps_every_file(tmp_path, capsys):
    from pfarena.level import save_level

    base = load_level(PAPER)
    d = tmp_path / "lv"
    d.mkdir()
    save_level(base, d / "a.json")
    moved = base.to_dict()
    moved["robots"][0]["x"] = 2.0
    moved["name"] = "moved"
    (d / "b.json").write_text(json.dumps(moved))
    out = tmp_path / "res"
    assert main(["sweep", "--levels", str(d / "*.json"), "--set", "field.beta=1,2", "--steps", "20",
                 "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    rows = csv_rows(out)
    assert len(rows) == 4
    assert {r["level"] for r in rows} == {"paper", "moved"}
    assert len({r["level_hash"] for r in rows}) == 2
    assert "2 levels x 2 combinations x 1 seed" in capsys.readouterr().out


def test_random_levels_take_the_parameters_of_the_given_level(tmp_path):
    out = tmp_path / "res"
    assert main(["sweep", PAPER, "--random", "3", "--random-robots", "3", "--random-obstacles", "2",
                 "--set", "field.beta=1,2", "--steps", "20", "--out", str(out), "--workers", "1",
                 "--no-plots"]) == 0
    rows = csv_rows(out)
    assert len(rows) == 4 * 2  # paper + 3 random layouts, 2 values each
    assert len({r["level_hash"] for r in rows}) == 4
    saved = sorted((out / "levels").glob("*.json"))
    assert [p.name for p in saved] == ["random_0000.json", "random_0001.json", "random_0002.json"]
    paper = load_level(PAPER)
    for p in saved:
        lv = load_level(p)
        assert len(lv.robots) == 3
        assert lv.battery == paper.battery and lv.field == paper.field  # base parameters, random layout
    assert all(r["status"] == "ok" for r in rows)


def test_parquet_matches_csv_when_pyarrow_is_installed(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    out = tmp_path / "res"
    assert sweep_cli(out, "--workers", "1", "--no-plots") == 0
    table = pq.read_table(out / "runs.parquet").to_pylist()
    rows = csv_rows(out)
    assert [r["key"] for r in table] == [r["key"] for r in rows]
    assert [r["trips"] for r in table] == [int(r["trips"]) for r in rows]
    assert [r["field.beta"] for r in table] == [float(r["field.beta"]) for r in rows]


def test_bench_sweep_reports_both_worker_counts():
    sys.path.insert(0, str(REPO / "tools"))
    try:
        from bench_sweep import bench_sweep
    finally:
        sys.path.pop(0)
    r = bench_sweep(runs=4, steps=10)
    assert r["runs"] == 4 and r["steps"] == 10
    assert r["runs_per_s_1"] > 0 and r["runs_per_s_2"] > 0
    assert r["speedup"] == pytest.approx(r["runs_per_s_2"] / r["runs_per_s_1"], rel=1e-6)
