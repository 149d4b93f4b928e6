"""What docs/reliability.md promises, tested through the command line: outputs never land outside
the path the user named, signals clean up, input and work are bounded, level strings stay text.

Tests that need root-only tricks (a read-only or a tiny tmpfs) skip cleanly where ``mount`` is
not available; CI runs as root.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import errno
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import pfarena.output as output
from pfarena.cli import main
from pfarena.output import AtomicDir, OutputConflict, OutputError, Outputs

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "levels" / "paper.json"


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def hidden(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir() if p.name.startswith("."))


def level_dict(**top) -> dict:
    data = json.loads(PAPER.read_text(encoding="utf-8"))
    data.update(copy.deepcopy(top))
    return data


def write_level(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


@contextlib.contextmanager
def mounted_tmpfs(where: Path, options: str):
    """A tmpfs at ``where`` (root only); skips the test where it cannot be mounted."""
    where.mkdir(parents=True, exist_ok=True)
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], capture_output=True,
                           timeout=30)
    except (OSError, subprocess.SubprocessError):
        pytest.skip("mount is not available")
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode(errors='replace').strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=30)


# --------------------------------------------------------------------------------------------
# symbolic links: nothing lands outside the output directory
# --------------------------------------------------------------------------------------------


def sweep_args(out: Path, *extra) -> list:
    return ["sweep", PAPER, "--random", "1", "--steps", "10", "--workers", "1", "--no-plots", "--out", out, *extra]


@pytest.mark.parametrize("name,is_dir", [("levels", True), ("runs.csv", False), ("journal.jsonl", False),
                                         ("sweep.json", False), (".sweep.lock", False),
                                         ("heatmap_trips.png", False), ("lines_trips_field.beta.png", False)])
def test_sweep_refuses_links_inside_its_out_dir_and_leaves_their_targets_alone(tmp_path, capsys, name, is_dir):
    out = tmp_path / "s0"
    assert run_cli(capsys, *sweep_args(out))[0] == 0
    victim = tmp_path / "victim"
    if is_dir:
        victim.mkdir()
        (victim / "precious.txt").write_text("keep", encoding="utf-8")
    else:
        victim.write_text("keep", encoding="utf-8")
    link = out / name
    if os.path.lexists(link):
        if link.is_dir() and not link.is_symlink():
            import shutil

            shutil.rmtree(link)
        else:
            link.unlink()
    link.symlink_to(victim)
    rc, _, err = run_cli(capsys, *sweep_args(out))
    assert rc == 2
    assert "symbolic link" in one_line(err) and name in err
    if is_dir:
        assert (victim / "precious.txt").read_text(encoding="utf-8") == "keep"
    else:
        assert victim.read_text(encoding="utf-8") == "keep"
    assert link.is_symlink()


def test_confined_outputs_refuse_a_link_planted_after_the_check(tmp_path):
    """Even past the command's own check: the table writer never follows a link it finds."""
    from pfarena.sweep import write_tables

    victim = tmp_path / "victim.txt"
    victim.write_text("keep", encoding="utf-8")
    (tmp_path / "runs.csv").symlink_to(victim)
    with pytest.raises(OutputError, match="symbolic link"):
        write_tables([], [], tmp_path)
    with pytest.raises(OutputError, match="symbolic link"):
        AtomicDir(tmp_path / "runs.csv", overwrite=True, confined=True)
    assert victim.read_text(encoding="utf-8") == "keep"


def test_a_journal_link_is_never_appended_to(tmp_path):
    from pfarena.sweep import Journal

    victim = tmp_path / "victim.jsonl"
    victim.write_text("", encoding="utf-8")
    (tmp_path / "journal.jsonl").symlink_to(victim)
    with pytest.raises(OutputError, match="symbolic link"):
        Journal(tmp_path)
    assert victim.read_text(encoding="utf-8") == ""


@pytest.mark.parametrize("command", ["play", "report"])
def test_replacing_an_output_dir_removes_links_in_it_not_their_targets(tmp_path, capsys, command):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "precious.txt").write_text("keep", encoding="utf-8")
    out = tmp_path / "out"
    out.mkdir()
    (out / "figures").symlink_to(victim)
    (out / "frame_00000.png").symlink_to(victim / "precious.txt")
    args = (["play", PAPER, "--frames", out, "--steps", "4", "--every", "2", "--scale", "5", "--overwrite"]
            if command == "play" else
            ["report", PAPER, "--out", out, "--steps", "5", "--no-compare", "--dpi", "30", "--overwrite"])
    assert run_cli(capsys, *args)[0] == 0
    assert (victim / "precious.txt").read_text(encoding="utf-8") == "keep"
    assert not (out / "figures").is_symlink() and not (out / "frame_00000.png").is_symlink()


# --------------------------------------------------------------------------------------------
# signals
# --------------------------------------------------------------------------------------------


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (from /proc)."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            children.setdefault(int(fields[1]), []).append(int(d.name))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_for(cond, seconds: float) -> bool:
    """Poll ``cond`` until true or ``seconds`` pass (a bound on waiting, not a timing assertion)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["KILL", "TERM"])
def test_killing_only_the_sweep_parent_ends_its_worker_pool(tmp_path, sig):
    cmd = [sys.executable, "-m", "pfarena", "sweep", str(PAPER), "--set", "field.beta=1:2:40", "--steps", "3000",
           "--out", str(tmp_path / "res"), "--workers", "2", "--no-plots"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            cwd=ROOT)
    try:
        # the pool is up when the forkserver has its two workers below it
        assert _wait_for(lambda: len(_descendants(proc.pid)) >= 3, 60), "the worker pool never started"
        below = _descendants(proc.pid)
        os.kill(proc.pid, sig)  # only the parent, not its process group
        proc.wait(timeout=60)
        assert _wait_for(lambda: not any(_alive(p) for p in below), 30), \
            f"processes outlived the sweep: {[p for p in below if _alive(p)]}"
    finally:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)


def _terminate_when(tmp_path: Path, cmd: list[str], ready) -> tuple[int, str]:
    proc = subprocess.Popen([sys.executable, "-m", "pfarena", *cmd], cwd=tmp_path, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        ok = _wait_for(lambda: ready() or proc.poll() is not None, 120)
        assert ok and proc.poll() is None, "the command finished before its outputs were being written"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
        return proc.returncode, err
    finally:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
@pytest.mark.parametrize("overwrite", [False, True], ids=["fresh", "overwrite"])
def test_sigterm_during_play_removes_every_temporary(tmp_path, overwrite):
    if overwrite:
        (tmp_path / "f").mkdir()
        (tmp_path / "f" / "old.png").write_bytes(b"old")
        (tmp_path / "t.csv").write_text("old trace", encoding="utf-8")
    cmd = ["play", str(PAPER), "--frames", "f", "--trace", "t.csv", "--steps", "200000", "--every", "50",
           "--scale", "5"] + (["--overwrite"] if overwrite else [])

    def writing():
        names = hidden(tmp_path)
        return any(n.startswith(".f.tmp-") for n in names) and any(n.startswith(".t.csv.tmp-") for n in names)

    rc, err = _terminate_when(tmp_path, cmd, writing)
    assert rc == 128 + signal.SIGTERM, f"exit {rc}, stderr: {err!r}"
    assert "SIGTERM" in one_line(err)
    assert hidden(tmp_path) == [], f"stderr: {err!r}"
    if overwrite:
        assert (tmp_path / "t.csv").read_text(encoding="utf-8") == "old trace"
        assert [p.name for p in (tmp_path / "f").iterdir()] == ["old.png"]
    else:
        assert sorted(p.name for p in tmp_path.iterdir()) == []


# SIGTERM sent at the first Python call inside the initialisation of a pybind11 module of
# matplotlib's (argv[1]; ft2font builds its enums with Python's enum module), then the command
_SIGTERM_IN_MODULE_INIT = """
import os, signal, sys
import importlib._bootstrap_external as be
target = sys.argv.pop(1)
state = {"in": False, "sent": False}
orig = be.ExtensionFileLoader.exec_module
def exec_module(self, module):
    state["in"] = module.__name__ == target
    try:
        return orig(self, module)
    finally:
        state["in"] = False
be.ExtensionFileLoader.exec_module = exec_module
def profile(frame, event, arg):
    if state["in"] and event == "call" and "importlib" not in frame.f_code.co_filename:
        sys.setprofile(None)
        state["sent"] = True
        os.kill(os.getpid(), signal.SIGTERM)
sys.setprofile(profile)
from pfarena.cli import main
rc = main(sys.argv[1:])
sys.exit(rc if state["sent"] else 99)
"""


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
@pytest.mark.parametrize("module, cmd", [
    ("matplotlib.ft2font", ["play", str(PAPER), "--frames", "f", "--trace", "t.csv", "--steps", "2", "--every", "1",
                            "--scale", "5"]),
    ("matplotlib.backends._backend_agg", ["report", str(PAPER), "--out", "r", "--steps", "20", "--no-compare"]),
], ids=["play-ft2font", "report-backend_agg"])
def test_sigterm_while_matplotlib_initialises_ends_cleanly(tmp_path, module, cmd):
    """pybind11 turns an exception raised while its module initialises into "ImportError:
    initialization failed", and the half-made module aborts the interpreter at exit (exit -6 with
    a traceback): the commands import matplotlib with signals held, so the SIGTERM is raised after."""
    proc = subprocess.run([sys.executable, "-c", _SIGTERM_IN_MODULE_INIT, module, *cmd], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    if proc.returncode == 99:
        pytest.skip(f"{module}'s initialisation runs no Python code in this matplotlib")
    assert proc.returncode == 128 + signal.SIGTERM, f"exit {proc.returncode}, stderr: {proc.stderr!r}"
    assert "SIGTERM" in one_line(proc.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
def test_sigterm_during_report_removes_every_temporary(tmp_path):
    cmd = ["report", str(PAPER), "--out", "r", "--steps", "100000", "--no-compare"]
    rc, err = _terminate_when(tmp_path, cmd, lambda: any(n.startswith(".r.tmp-") for n in hidden(tmp_path)))
    assert rc == 128 + signal.SIGTERM, f"exit {rc}, stderr: {err!r}"
    one_line(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_later_run_removes_temporaries_whose_process_is_dead(tmp_path, capsys):
    dead, live = _dead_pid(), os.getpid()
    stale_dir = tmp_path / f".f.tmp-{dead}-0123abcd"
    stale_dir.mkdir()
    (stale_dir / "frame_00000.png").write_bytes(b"half")
    stale_file = tmp_path / f".t.csv.tmp-{dead}-89abcdef"
    stale_file.write_text("half a trace", encoding="utf-8")
    busy = tmp_path / f".t.csv.tmp-{live}-00000000"  # a run still going on: not ours to remove
    busy.write_text("in progress", encoding="utf-8")
    other = tmp_path / ".unrelated.tmp-1-00000000"
    other.write_text("not pfarena's", encoding="utf-8")
    rc, _, _ = run_cli(capsys, "play", PAPER, "--frames", tmp_path / "f", "--trace", tmp_path / "t.csv",
                       "--steps", "4", "--every", "2", "--scale", "5")
    assert rc == 0
    assert not stale_dir.exists() and not stale_file.exists()
    assert busy.exists() and other.exists()


def test_a_previous_output_moved_aside_by_a_killed_commit_is_put_back(tmp_path):
    target = tmp_path / "m.json"
    aside = tmp_path / f".m.json.old-{_dead_pid()}-0123abcd"
    aside.write_text("the old metrics", encoding="utf-8")
    output.remove_stale(target)
    assert target.read_text(encoding="utf-8") == "the old metrics" and not aside.exists()


# --------------------------------------------------------------------------------------------
# cleanup never hides the cause
# --------------------------------------------------------------------------------------------


def test_a_failing_cleanup_neither_masks_the_error_nor_stops_the_other_cleanups(tmp_path, capsys, monkeypatch):
    erofs = OSError(errno.EROFS, os.strerror(errno.EROFS))
    real_open, real_unlink = open, Path.unlink

    def ro_open(path, mode="r", *a, **kw):
        if Path(path).name.startswith(".t.csv.tmp-"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real_open(path, mode, *a, **kw)

    def ro_unlink(self, *a, **kw):
        if self.name.startswith(".t.csv.tmp-"):
            raise erofs
        return real_unlink(self, *a, **kw)

    monkeypatch.setattr(output, "open", ro_open, raising=False)
    monkeypatch.setattr(Path, "unlink", ro_unlink)
    monkeypatch.chdir(tmp_path)
    rc, _, err = run_cli(capsys, "play", PAPER, "--frames", "F", "--trace", "t.csv", "--steps", "4", "--scale", "5")
    assert rc == 1
    assert one_line(err) == "pfarena: error: t.csv: Read-only file system"
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # the frames' temporary went too


def test_trace_on_a_read_only_mount(tmp_path, capsys):
    with mounted_tmpfs(tmp_path / "ro", "ro,size=1m") as ro:
        (tmp_path / "w").mkdir()
        rc, _, err = run_cli(capsys, "play", PAPER, "--frames", tmp_path / "w" / "F", "--trace", ro / "t.csv",
                             "--steps", "4", "--scale", "5")
        assert rc == 1
        line = one_line(err)
        assert f"{ro / 't.csv'}: Read-only file system" in line and ".tmp-" not in line
        assert list((tmp_path / "w").iterdir()) == []


# --------------------------------------------------------------------------------------------
# bounded work
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seeds", ["0:1180591620717411303424", "0:1000000000", "0:20000000", "-5:3",
                                   "3:9223372036854775809", ",".join(["1"] * 100_001)])
def test_huge_or_bad_seed_ranges_are_refused_before_they_are_expanded(tmp_path, capsys, seeds):
    out = tmp_path / "s"
    rc, _, err = run_cli(capsys, "sweep", PAPER, f"--seeds={seeds}", "--steps", "5", "--out", out)
    assert rc == 2
    assert one_line(err).startswith("pfarena: error: --seeds")
    assert not out.exists()


def test_a_plan_too_big_to_build_is_refused_before_it_is_built(tmp_path, capsys):
    rc, _, err = run_cli(capsys, "sweep", PAPER, "--set", "field.beta=1:2:100000", "--set", "field.alpha=0.01:1:100",
                         "--seeds", "0:10", "--steps", "5", "--out", tmp_path / "s")
    assert rc == 2
    assert "100,000,000 runs" in one_line(err)
    assert not (tmp_path / "s").exists()


def _fifo(tmp_path: Path) -> Path:
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs here")
    p = tmp_path / "pipe.json"
    os.mkfifo(p)
    return p


@contextlib.contextmanager
def never_blocks(seconds: int = 30):
    """Fail instead of hanging if the block blocks (SIGALRM interrupts a blocking open)."""
    def boom(signum, frame):
        raise AssertionError("blocked")

    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


READERS = {
    "play": ["play", "{f}", "--steps", "1"],
    "check": ["check", "{f}"],
    "validate": ["validate", "{f}"],
    "figures": ["figures", "{f}", "--out", "{d}/o"],
    "report": ["report", "{f}", "--out", "{d}/o"],
    "sweep": ["sweep", "{f}", "--out", "{d}/o"],
    "sweep --levels": ["sweep", "--levels", "{f}", "--out", "{d}/o"],
    "level add": ["level", "add", "{f}", "robot", "--at", "1", "1"],
    "level set": ["level", "set", "{f}", "r1", "--at", "1", "1"],
    "level rm": ["level", "rm", "{f}", "r1"],
    "level render": ["level", "render", "{f}", "--png", "{d}/p.png"],
}


@pytest.mark.skipif(os.name != "posix", reason="FIFOs and SIGALRM")
@pytest.mark.parametrize("command", sorted(READERS))
def test_a_fifo_with_no_writer_is_refused_not_waited_on(tmp_path, capsys, command):
    f = _fifo(tmp_path)
    argv = [a.format(f=f, d=tmp_path) for a in READERS[command]]
    with never_blocks():
        rc, out, err = run_cli(capsys, *argv)
    assert rc == 2
    line = one_line(out if command == "validate" else err)  # validate lists problems on stdout
    assert "FIFO (named pipe), not a regular file" in line


def test_editor_open_refuses_a_fifo(tmp_path):
    from pfarena.editing import load_draft
    from pfarena.level import LevelError

    f = _fifo(tmp_path)
    with never_blocks(), pytest.raises(LevelError, match="FIFO"):
        load_draft(f)


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_level_add_on_dev_zero_is_refused_without_reading_it(capsys):
    with never_blocks():
        rc, _, err = run_cli(capsys, "level", "add", "/dev/zero", "robot", "--at", "1", "1")
    assert rc == 2
    assert "character device, not a regular file" in one_line(err)


def test_drafts_are_read_with_the_loaders_size_cap(tmp_path):
    from pfarena.editing import load_draft
    from pfarena.level import MAX_FILE_BYTES, LevelError

    big = tmp_path / "big.json"
    with open(big, "wb") as fh:
        fh.truncate(MAX_FILE_BYTES + 1)  # sparse: nothing is really written
    with pytest.raises(LevelError, match="over the"):
        load_draft(big)


def test_a_sweep_journal_that_is_a_fifo_is_refused(tmp_path, capsys):
    out = tmp_path / "s"
    out.mkdir()
    os.mkfifo(out / "journal.jsonl")
    with never_blocks():
        rc, _, err = run_cli(capsys, *sweep_args(out))
    assert rc == 2
    assert "not a regular file" in one_line(err)


# --------------------------------------------------------------------------------------------
# two runs, one destination
# --------------------------------------------------------------------------------------------


def test_a_directory_filled_by_another_run_meanwhile_is_not_replaced(tmp_path):
    d = tmp_path / "frames"
    with pytest.raises(OutputConflict, match="another process wrote there"):
        with Outputs() as outs:
            with outs.file(tmp_path / "m.json") as fh:
                fh.write("{}")
            tmp = outs.dir(d)
            (tmp / "frame_00000.png").write_bytes(b"mine")
            d.mkdir()  # the other run commits first
            (d / "frame_00000.png").write_bytes(b"theirs")
    assert (d / "frame_00000.png").read_bytes() == b"theirs"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames"]  # m.json was rolled back


def test_the_losing_play_into_the_same_new_frames_dir_exits_1(tmp_path, capsys, monkeypatch):
    import pfarena.render.frames as frames_mod

    real = frames_mod.save_png
    target = tmp_path / "F"

    def other_run_finishes_first(img, path):
        if not target.exists():
            target.mkdir()
            real(img, target / "frame_00000.png")
        return real(img, path)

    monkeypatch.setattr(frames_mod, "save_png", other_run_finishes_first)
    rc, out, err = run_cli(capsys, "play", PAPER, "--frames", target, "--steps", "6", "--every", "2", "--scale", "5")
    assert rc == 1 and out == ""
    assert "F: another process wrote there" in one_line(err)
    assert [p.name for p in target.iterdir()] == ["frame_00000.png"]
    assert hidden(tmp_path) == []


# --------------------------------------------------------------------------------------------
# level strings stay text: matplotlib, Markdown, spreadsheets
# --------------------------------------------------------------------------------------------

HOSTILE_NAME = "<script>alert(1)</script> [click](javascript:alert(1)) $\\q$ | `x`"


@pytest.fixture(scope="module")
def hostile_level(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("hostile")
    data = level_dict(name=HOSTILE_NAME, description="# not a heading\n<img src=x onerror=alert(1)>",
                      notes={"<b>key</b>": "<script>x</script>"})
    data["robots"][0]["id"] = "$\\q$"
    data["robots"][1]["id"] = "=1+1"
    data["robots"][2]["id"] = "@SUM(A1)"
    data["robots"][3]["id"] = "+cmd|calc!A0"
    data["goals"][0]["id"] = "-2+3"
    for r in data["robots"]:
        r["goal"] = "-2+3"
    return write_level(d / "hostile.json", data)


def test_figures_draw_ids_with_dollars_as_text(hostile_level, tmp_path, capsys):
    rc, _, err = run_cli(capsys, "figures", hostile_level, "--out", tmp_path / "f", "--steps", "60", "--dpi", "30")
    assert rc == 0, err
    assert len(list((tmp_path / "f").glob("*.png"))) >= 9


def test_report_escapes_level_strings_in_markdown_as_in_html(hostile_level, tmp_path, capsys):
    rc, _, err = run_cli(capsys, "report", hostile_level, "--out", tmp_path / "r", "--steps", "60", "--dpi", "30",
                         "--no-compare")
    assert rc == 0, err
    md = (tmp_path / "r" / "report.md").read_text(encoding="utf-8")
    page = (tmp_path / "r" / "report.html").read_text(encoding="utf-8")
    for text in (md, page):
        assert "<script" not in text and "<img src=x" not in text
    assert "<b>key</b>" not in md and "&lt;b&gt;key&lt;/b&gt;" in md
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in md
    assert not re.search(r"(?<!\\)\]\(javascript:", md) and "\\[click\\](javascript:alert(1))" in md
    assert "\n# not a heading" not in md and "\\# not a heading" in md
    assert "\\$\\\\q\\$" in md  # no math on renderers that read $...$


def test_sweep_plot_titles_with_dollars(hostile_level, tmp_path, capsys):
    rc, out, err = run_cli(capsys, "sweep", hostile_level, "--set", "controller.mode=sum,switch", "--steps", "5",
                           "--workers", "1", "--out", tmp_path / "s")
    assert rc == 0, err
    assert "lines_trips_controller.mode.png" in out


def _csv(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_trace_ids_never_become_spreadsheet_formulas(hostile_level, tmp_path, capsys):
    rc, _, err = run_cli(capsys, "play", hostile_level, "--trace", tmp_path / "t.csv", "--steps", "20")
    assert rc == 0, err
    rows = _csv(tmp_path / "t.csv")
    assert {r["robot"] for r in rows} >= {"$\\q$", "'=1+1", "'@SUM(A1)", "'+cmd|calc!A0"}
    assert {r["target"] for r in rows} >= {"'-2+3"}
    vx = [float(r["vx"]) for r in rows]  # numbers stay numbers, negative ones included
    assert any(v < 0 for v in vx)


def test_runs_csv_text_cells_never_become_formulas(tmp_path, capsys):
    lv = write_level(tmp_path / "f.json", level_dict(name="=HYPERLINK(\"http://x\")"))
    rc, _, err = run_cli(capsys, "sweep", lv, "--steps", "5", "--workers", "1", "--no-plots", "--out", tmp_path / "s")
    assert rc == 0, err
    (row,) = _csv(tmp_path / "s" / "runs.csv")
    assert row["level"] == "'=HYPERLINK(\"http://x\")"
    assert float(row["sim_time"]) > 0


@pytest.mark.parametrize("text", ["=1+1", "+1", "-1", "@A1", "\tx", "\rx"])
def test_formula_starts_are_neutralised(text):
    from pfarena.textsafe import csv_text

    assert csv_text(text) == "'" + text
    assert csv_text("r" + text) == "r" + text


# --------------------------------------------------------------------------------------------
# error messages that help
# --------------------------------------------------------------------------------------------


def test_a_full_disk_names_the_output(tmp_path, capsys, monkeypatch):
    real = os.fsync

    def full(fd):
        if os.readlink(f"/proc/self/fd/{fd}").rsplit("/", 1)[-1].startswith(".t.csv.tmp-"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # like the kernel: no file name
        return real(fd)

    if not Path("/proc/self/fd").exists():
        pytest.skip("needs /proc")
    monkeypatch.setattr(output.os, "fsync", full)
    monkeypatch.chdir(tmp_path)
    rc, _, err = run_cli(capsys, "play", PAPER, "--trace", "t.csv", "--steps", "3")
    assert rc == 1
    assert one_line(err) == "pfarena: error: t.csv: No space left on device"
    assert list(tmp_path.iterdir()) == []


def test_a_really_full_disk_names_the_outputs(tmp_path, capsys):
    with mounted_tmpfs(tmp_path / "tiny", "size=64k") as tiny:
        rc, _, err = run_cli(capsys, "play", PAPER, "--frames", tiny / "F", "--steps", "200", "--every", "1",
                             "--scale", "40")
        assert rc == 1
        line = one_line(err)
        assert str(tiny / "F") in line and "No space left on device" in line
        assert list(tiny.iterdir()) == []


def test_figures_of_a_huge_world_need_no_scale_option(tmp_path, capsys):
    data = level_dict(world={"width": 100000, "height": 100000})
    rc, _, err = run_cli(capsys, "figures", write_level(tmp_path / "huge.json", data), "--out", tmp_path / "f",
                         "--steps", "5", "--no-compare", "--dpi", "30")
    assert rc == 0, err
    fv = json.loads((tmp_path / "f" / "figures.json").read_text(encoding="utf-8"))["field_view"]
    assert max(fv["width"], fv["height"]) <= 1300


def test_a_world_too_thin_to_draw_says_so_without_naming_a_missing_option(tmp_path, capsys):
    data = level_dict(world={"width": 100000, "height": 20})
    rc, _, err = run_cli(capsys, "report", write_level(tmp_path / "thin.json", data), "--out", tmp_path / "r",
                         "--steps", "5", "--no-compare", "--dpi", "30")
    assert rc == 2
    line = one_line(err)
    assert "--scale" not in line and "world" in line
    assert not (tmp_path / "r").exists()


def test_the_editors_recovery_file_is_never_written_through_a_link(tmp_path):
    import shutil

    import matplotlib.pyplot as plt
    from matplotlib.backend_bases import CloseEvent

    import pfarena.editing as E
    import pfarena.editor_gui as G

    path = tmp_path / "paper.json"
    shutil.copy(PAPER, path)
    victim = tmp_path / "victim.json"
    victim.write_text("keep", encoding="utf-8")
    (tmp_path / "paper.unsaved.json").symlink_to(victim)
    app = G.LevelEditorApp(E.Editor.open(path), preview_steps=5)
    try:
        app.ed.do(E.move_item, "r1", 2.0, 2.0)
        app.fig.canvas.callbacks.process("close_event", CloseEvent("close_event", app.fig.canvas))
    finally:
        plt.close(app.fig)
    assert victim.read_text(encoding="utf-8") == "keep"
    assert app.recovered is not None and not app.recovered.is_symlink()
    assert E.get(E.load_draft(app.recovered), "r1")["x"] == 2.0


def test_a_file_created_by_another_run_meanwhile_is_not_replaced(tmp_path):
    with pytest.raises(OutputConflict, match="another process wrote it"):
        with Outputs(overwrite=False) as outs:
            with outs.file(tmp_path / "t.csv") as fh:
                fh.write("mine")
            (tmp_path / "m.json").write_text("theirs", encoding="utf-8")  # the other run commits first
            with outs.file(tmp_path / "m.json") as fh:
                fh.write("mine")
    assert (tmp_path / "m.json").read_text(encoding="utf-8") == "theirs"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]  # t.csv was rolled back


def test_the_losing_play_writing_the_same_new_metrics_file_exits_1(tmp_path, capsys, monkeypatch):
    from pfarena.sim import Simulation

    real = Simulation.metrics
    target = tmp_path / "m.json"

    def other_run_finishes_first(self):
        target.write_text("{}\n", encoding="utf-8")
        return real(self)

    monkeypatch.setattr(Simulation, "metrics", other_run_finishes_first)
    rc, out, err = run_cli(capsys, "play", PAPER, "--metrics", target, "--trace", tmp_path / "t.csv", "--steps", "3")
    assert rc == 1 and out == ""
    assert "m.json: another process wrote it" in one_line(err)
    assert target.read_text(encoding="utf-8") == "{}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
def test_a_sigterm_swallowed_by_a_finaliser_is_delivered_again():
    """Python ignores an exception raised inside ``__del__``; a SIGTERM that lands there must
    still stop the command."""
    from pfarena.cli import _terminate_like_ctrl_c
    from pfarena.errors import Terminated

    class Finaliser:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)  # the handler runs inside this finaliser
            sum(range(1000))

    seen: list[int] = []
    with pytest.raises(Terminated):
        with _terminate_like_ctrl_c(seen):
            Finaliser()
            end = time.monotonic() + 30
            while time.monotonic() < end:  # a long run that only the signal should end
                sum(range(1000))
    assert seen[0] == signal.SIGTERM


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
def test_a_sigterm_swallowed_by_a_library_stops_the_loop_at_the_next_step():
    """Code that catches BaseException (a library's ``except:``) can eat the Terminated that
    SIGTERM raises; the progress bar every long command steps with raises it again."""
    from pfarena.cli import _terminate_like_ctrl_c
    from pfarena.cli.common import progress
    from pfarena.errors import Terminated

    seen: list[int] = []
    steps = 0
    with pytest.raises(Terminated):
        with _terminate_like_ctrl_c(seen), progress(10_000, "t", enabled=False) as bar:
            for steps in range(10_000):
                if steps == 5:
                    try:  # the handler raises in here, and this "library" swallows it
                        os.kill(os.getpid(), signal.SIGTERM)
                        sum(range(1000))
                    except BaseException:
                        pass
                bar.update()
    assert steps == 5 and seen == [signal.SIGTERM]  # stopped at that step's update


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
def test_a_sigterm_swallowed_by_a_finaliser_stops_a_loop_once():
    """The signal resent after a finaliser swallowed its exception is the one stop: the progress
    bar does not raise it as well, and no resent signal lands during the cleanup or after the
    handlers are back (the default one would kill the process)."""
    from pfarena.cli import _terminate_like_ctrl_c
    from pfarena.cli.common import progress
    from pfarena.errors import Terminated

    class Finaliser:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)  # the handler runs inside this finaliser
            sum(range(1000))

    seen: list[int] = []
    done: list[str] = []
    with pytest.raises(Terminated):
        with _terminate_like_ctrl_c(seen), progress(1_000_000, "t", enabled=False) as bar:
            try:
                for step in range(1_000_000):
                    if step == 5:
                        Finaliser()
                    bar.update()
            except Terminated:
                done.append("stopped")
                end = time.monotonic() + 0.5  # a cleanup, while a second stop could still land
                while time.monotonic() < end:
                    sum(range(1000))
                done.append("cleaned up")
                raise
    end = time.monotonic() + 0.3  # the default handlers are back: nothing more may arrive
    while time.monotonic() < end:
        sum(range(1000))
    assert done == ["stopped", "cleaned up"] and seen[0] == signal.SIGTERM


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
def test_a_second_sigterm_while_the_first_is_cleaned_up_is_only_noted():
    """The signal resent after a finaliser swallowed one can cross its own delivery (the thread's
    wait ends as the main thread takes the signal), and a user can send SIGTERM twice: while the
    first one is being handled, a later one must not cut its cleanup short."""
    from pfarena.cli import _terminate_like_ctrl_c
    from pfarena.errors import Terminated

    seen: list[int] = []
    done: list[str] = []
    with pytest.raises(Terminated):
        with _terminate_like_ctrl_c(seen):
            try:
                signal.raise_signal(signal.SIGTERM)
            except Terminated:
                signal.raise_signal(signal.SIGTERM)  # the second one, in the middle of the cleanup
                done.append("cleaned up")
                raise
    assert done == ["cleaned up"] and seen == [signal.SIGTERM, signal.SIGTERM]


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
def test_a_second_sigterm_as_the_command_reports_the_first_still_exits_143(capsys, monkeypatch):
    """A second SIGTERM landing in the top level's ``except Terminated`` would escape ``main``
    with a traceback and the interpreter's exit code instead of 143."""
    import pfarena.cli as cli

    def parser():
        signal.raise_signal(signal.SIGTERM)  # the first: the command stops

    def err(message):
        signal.raise_signal(signal.SIGTERM)  # the second, while the first one is reported
        print(f"pfarena: error: {message}", file=sys.stderr)

    monkeypatch.setattr(cli, "build_parser", parser)
    monkeypatch.setattr(cli, "err", err)
    from pfarena.errors import Terminated

    try:
        rc, _, err_text = run_cli(capsys, "play")
    except Terminated:
        pytest.fail("the second SIGTERM escaped main")
    assert rc == 128 + signal.SIGTERM
    assert "SIGTERM" in one_line(err_text)


@pytest.fixture
def handlers_back():
    """Put SIGINT's and SIGTERM's handlers back after the test, whatever it left."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


def _signal_while_holding(monkeypatch, when):
    """Make ``signal.signal`` deliver SIGTERM as ``signals_deferred`` installs its holding handler
    for ``when``, once per call of the returned ``arm()``: for SIGTERM, pending before the change
    (``signal.signal`` runs the old handler first); for SIGINT, as the change returns (with SIGTERM
    not yet held)."""
    real = signal.signal
    armed: list[bool] = []

    def fake(signum, handler):
        holding = getattr(handler, "__qualname__", "").startswith("signals_deferred.")
        if armed and holding and signum == when:
            armed.clear()
            if when == signal.SIGTERM:  # pending before the change: its handler runs first
                signal.raise_signal(signal.SIGTERM)
            old = real(signum, handler)
            signal.raise_signal(signal.SIGTERM)  # arrives as the change returns
            return old
        return real(signum, handler)

    monkeypatch.setattr(signal, "signal", fake)
    return lambda: armed.append(True)


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
@pytest.mark.parametrize("when", [signal.SIGINT, signal.SIGTERM], ids=["holding-INT", "holding-TERM"])
def test_a_sigterm_pending_as_the_cleanup_holds_signals_still_removes_the_temporaries(tmp_path, monkeypatch, when,
                                                                                     handlers_back):
    """A failed run removes its temporaries with signals held; ``signal.signal`` runs a pending
    signal's handler before it changes anything, so a Terminated raised while the holding is set
    up must neither skip the removal nor leave a handler (SIGINT's) replaced for good."""
    from pfarena.cli import _terminate_like_ctrl_c
    from pfarena.errors import Terminated

    arm = _signal_while_holding(monkeypatch, when)
    seen: list[int] = []
    with _terminate_like_ctrl_c(seen):
        ours = signal.getsignal(signal.SIGTERM)
        with pytest.raises(Terminated) as ei:
            with Outputs() as outs:
                (outs.dir(tmp_path / "f") / "frame_00000.png").write_bytes(b"png")
                arm()
                raise OSError(errno.EIO, "the run failed")
        assert isinstance(ei.value.__context__, OSError)  # raised once the cleanup was done
        assert signal.getsignal(signal.SIGTERM) is ours
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert list(tmp_path.iterdir()) == []
    assert seen[0] == signal.SIGTERM


@pytest.mark.skipif(os.name != "posix", reason="SIGINT")
def test_a_ctrl_c_as_the_held_signals_are_put_back_leaves_none_held(monkeypatch, handlers_back):
    """Ctrl-C pressed just as SIGINT's handler is back, before SIGTERM's is, raises there; SIGTERM
    must not stay held (ignored) for the rest of the process."""
    real = signal.signal
    sent: list[bool] = []

    def fake(signum, handler):
        old = real(signum, handler)
        if signum == signal.SIGINT and handler is signal.default_int_handler and not sent:
            sent.append(True)
            signal.raise_signal(signal.SIGINT)
        return old

    monkeypatch.setattr(signal, "signal", fake)
    term = signal.getsignal(signal.SIGTERM)
    ran: list[str] = []
    with pytest.raises(KeyboardInterrupt):
        with output.signals_deferred():
            ran.append("block")
    assert sent and ran == ["block"]
    assert signal.getsignal(signal.SIGTERM) is term
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
def test_a_second_sigterm_as_the_cleanup_holds_signals_still_removes_the_temporaries(tmp_path, monkeypatch,
                                                                                    handlers_back):
    """The same for a second SIGTERM landing in the holding's set-up while a first one's
    cleanup runs: the first Terminated reaches the top, the temporaries are gone."""
    from pfarena.cli import _terminate_like_ctrl_c
    from pfarena.errors import Terminated

    arm = _signal_while_holding(monkeypatch, signal.SIGINT)
    seen: list[int] = []
    with _terminate_like_ctrl_c(seen):
        with pytest.raises(Terminated) as ei:
            with Outputs() as outs:
                (outs.dir(tmp_path / "f") / "frame_00000.png").write_bytes(b"png")
                arm()
                signal.raise_signal(signal.SIGTERM)
        assert ei.value.__context__ is None  # the first one
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.name != "posix", reason="SIGTERM")
def test_a_frame_worker_whose_start_was_interrupted_is_waited_for(monkeypatch):
    """SIGTERM landing in ``Thread.start`` (after the thread exists, while it is waited for) left
    the pool without a record of that worker: the pool's shutdown did not wait for it, and it
    wrote its frame into the temporary directory while that was being removed."""
    import threading

    from pfarena.cli import _terminate_like_ctrl_c
    from pfarena.cli.play import _FrameWriter
    from pfarena.errors import Terminated

    real_start = threading.Thread.start
    sent: list[bool] = []

    def start(self):
        real_start(self)
        if self.name.startswith("ThreadPoolExecutor") and not sent:
            sent.append(True)
            signal.raise_signal(signal.SIGTERM)

    monkeypatch.setattr(threading.Thread, "start", start)
    log: list[str] = []
    released = threading.Event()

    def save_png():
        log.append("start")
        released.wait(1.0)  # a frame being written
        log.append("end")

    seen: list[int] = []
    with pytest.raises(Terminated):
        with _terminate_like_ctrl_c(seen), _FrameWriter() as writer:
            writer.submit(save_png)
    when_closed = list(log)  # the frames' directory is removed here
    released.set()
    for t in threading.enumerate():
        if t.name.startswith("ThreadPoolExecutor"):
            t.join(timeout=10)
    assert sent and seen == [signal.SIGTERM]
    assert when_closed in ([], ["start", "end"]), "a frame was still being written as the writer closed"
    assert log == when_closed, "a frame was written after the writer closed"
