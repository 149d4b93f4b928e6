"""Output that never loses data (issue 3, section 5): pfarena.output and ``pfarena play``.

A full disk is simulated by making a writer raise ``OSError(ENOSPC)`` after writing part of its
data (so a truncated file really exists until pfarena removes it); Ctrl-C by raising
KeyboardInterrupt inside the run, and once by a real SIGINT to a subprocess. No test relies on
file permissions (the tests may run as root).
"""

from __future__ import annotations

import errno
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from PIL import Image

import pfarena.output as output
import pfarena.render.frames as frames_mod
from pfarena.cli import main
from pfarena.output import AtomicDir, AtomicFile, OutputError, Outputs

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "levels" / "paper.json"
ENOSPC = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------

def run_cli(capsys, *argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line_error(err: str) -> str:
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, err
    assert lines[0].startswith("pfarena: error: "), err
    assert "Traceback" not in err
    return lines[0]


def tree(root: Path) -> dict[str, bytes | None]:
    """Every path under root (relative, hidden ones included) -> bytes, or None for a directory."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            p = Path(dirpath, d)
            out[str(p.relative_to(root))] = None
        for f in filenames:
            p = Path(dirpath, f)
            out[str(p.relative_to(root))] = p.read_bytes()
    return out


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A working directory holding a copy of paper.json as level.json; the system temp dir is
    redirected to a private one so that leftovers there are seen too."""
    w = tmp_path / "work"
    w.mkdir()
    shutil.copy(PAPER, w / "level.json")
    systmp = tmp_path / "systmp"
    systmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(systmp))
    monkeypatch.chdir(w)
    return w


def systmp_of(work: Path) -> Path:
    return work.parent / "systmp"


def all_outputs(extra=()) -> list[str]:
    return ["play", "level.json", "--frames", "frames", "--every", "5", "--steps", "40", "--scale", "10",
            "--metrics", "m.json", "--trace", "t.csv", "--gif", "a.gif", *extra]


def make_old_outputs(work: Path) -> None:
    """Outputs of an earlier run, which a failed run must leave exactly as they are."""
    (work / "frames").mkdir()
    (work / "frames" / "frame_00000.png").write_bytes(b"old frame")
    (work / "frames" / "notes.txt").write_text("old notes", encoding="utf-8")
    (work / "m.json").write_text('{"old": true}', encoding="utf-8")
    (work / "t.csv").write_text("old,trace\n", encoding="utf-8")
    (work / "a.gif").write_bytes(b"GIF89a old")


def assert_no_png_anywhere(root: Path) -> None:
    assert not [p for p in root.rglob("*.png")], "a PNG was left behind"


def assert_clean(work: Path, before: dict) -> None:
    """Nothing added, removed or changed under work, and no temporaries in the system temp dir."""
    assert tree(work) == before
    assert list(systmp_of(work).iterdir()) == []


def partial_png(img: Image.Image) -> bytes:
    buf = io.BytesIO()
    img.save(buf, format="PNG", compress_level=1)
    data = buf.getvalue()
    return data[: len(data) // 2]


class DiskFull:
    """Patch the PNG writer to fail after ``after`` frames, like a disk that fills up: the failing
    call writes half a PNG, then raises ENOSPC."""

    def __init__(self, monkeypatch, after: int, how: str = "save_png", exc: BaseException = ENOSPC):
        self.after, self.calls, self.exc = after, 0, exc
        self.lock = threading.Lock()
        self.truncated: list[Path] = []
        if how == "save_png":
            real = frames_mod.save_png

            def fake(img, path):
                if self._should_fail():
                    Path(path).write_bytes(partial_png(img))
                    self.truncated.append(Path(path))
                    raise self.exc
                return real(img, path)

            monkeypatch.setattr(frames_mod, "save_png", fake)
        else:  # PIL's own Image.save
            real_save = Image.Image.save

            def fake_save(img, fp, format=None, **params):
                if isinstance(fp, (str, os.PathLike)) and str(fp).endswith(".png") and self._should_fail():
                    Path(fp).write_bytes(partial_png(img))
                    self.truncated.append(Path(fp))
                    raise self.exc
                return real_save(img, fp, format, **params)

            monkeypatch.setattr(Image.Image, "save", fake_save)

    def _should_fail(self) -> bool:
        with self.lock:
            self.calls += 1
            return self.calls > self.after


class _FullFile:
    """A file object over a real temporary file that accepts ``budget`` characters/bytes, writes
    part of the next chunk and then raises ENOSPC (or, with ``on_flush``, fails when flushed)."""

    def __init__(self, real, budget: int, on_flush: bool):
        self._real, self._budget, self._on_flush = real, budget, on_flush

    def write(self, data):
        if not self._on_flush and len(data) > self._budget:
            self._real.write(data[: self._budget])
            self._real.flush()
            self._budget = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._budget -= len(data)
        return self._real.write(data)

    def writelines(self, lines):
        for line in lines:
            self.write(line)

    def flush(self):
        self._real.flush()
        if self._on_flush:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def fileno(self):  # make Pillow write through write() rather than straight to the descriptor
        if self._on_flush:
            return self._real.fileno()
        raise io.UnsupportedOperation("fileno")

    def __getattr__(self, name):
        return getattr(self._real, name)


def fill_disk_for(monkeypatch, target_name: str, budget: int = 200, on_flush: bool = False) -> list[Path]:
    """Make the file pfarena.output opens for the output named ``target_name`` run out of space."""
    opened: list[Path] = []
    real_open = open

    def fake_open(path, mode="r", *a, **kw):
        fh = real_open(path, mode, *a, **kw)
        if Path(path).name.startswith(f".{target_name}.tmp-"):
            opened.append(Path(path))
            return _FullFile(fh, budget, on_flush)
        return fh

    monkeypatch.setattr(output, "open", fake_open, raising=False)
    return opened


# --------------------------------------------------------------------------------------------
# where outputs may go
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("flag", ["--frames", "--metrics", "--trace", "--gif"])
@pytest.mark.parametrize("under", ["plain.txt/out", "plain.txt/a/b/out"])
def test_output_under_a_regular_file_is_refused(work, capsys, monkeypatch, flag, under):
    (work / "plain.txt").write_text("not a directory", encoding="utf-8")
    from pfarena.sim import Simulation

    def no_run(self, *a, **kw):
        raise AssertionError("the simulation was set up before the output paths were checked")

    monkeypatch.setattr(Simulation, "__init__", no_run)
    before = tree(work)
    rc, out, err = run_cli(capsys, "play", "level.json", flag, under, "--steps", "5", "--scale", "10")
    assert rc == 2
    line = one_line_error(err)
    assert under in line and "plain.txt" in line and "is a file" in line
    assert out == ""
    assert_clean(work, before)


def test_frames_naming_a_regular_file_is_refused(work, capsys):
    (work / "plain.txt").write_text("keep me", encoding="utf-8")
    before = tree(work)
    rc, _, err = run_cli(capsys, "play", "level.json", "--frames", "plain.txt", "--steps", "5", "--overwrite")
    assert rc == 2
    assert "not a directory" in one_line_error(err)
    assert_clean(work, before)


def test_file_output_naming_a_directory_is_refused(work, capsys):
    (work / "somedir").mkdir()
    before = tree(work)
    rc, _, err = run_cli(capsys, "play", "level.json", "--metrics", "somedir", "--steps", "5", "--overwrite")
    assert rc == 2
    assert "is a directory" in one_line_error(err)
    assert_clean(work, before)


@pytest.mark.parametrize("where", ["x" * 300, "sub/" + "y" * 300 + "/frames"])
def test_name_too_long_is_refused_before_the_run(work, capsys, where):
    before = tree(work)
    rc, _, err = run_cli(capsys, "play", "level.json", "--frames", where, "--steps", "5")
    assert rc == 2
    assert "longer than" in one_line_error(err)
    assert_clean(work, before)


def test_frames_dir_that_cannot_be_created(work, capsys, monkeypatch):
    """mkdir fails (as on a read-only file system, simulated without chmod): one line naming the
    user's path, exit 1, nothing left behind, not even the parent directories."""
    real_mkdir = Path.mkdir

    def mkdir(self, *a, **kw):
        if self.name.startswith(".frames.tmp-"):
            raise PermissionError(errno.EROFS, os.strerror(errno.EROFS), str(self))
        return real_mkdir(self, *a, **kw)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    before = tree(work)
    rc, _, err = run_cli(capsys, "play", "level.json", "--frames", "new/deeper/frames", "--steps", "5",
                         "--metrics", "m.json")
    assert rc == 1
    line = one_line_error(err)
    assert "new/deeper/frames" in line and ".tmp-" not in line
    assert_clean(work, before)


def test_current_directory_is_never_replaced(work, capsys):
    before = tree(work)
    for target in (".", "..", str(work), "/"):
        rc, _, err = run_cli(capsys, "play", "level.json", "--frames", target, "--steps", "5", "--overwrite")
        assert rc == 2, target
        assert "refusing to replace the current" in one_line_error(err)
    assert_clean(work, before)


def test_home_directory_is_never_replaced(work, capsys, monkeypatch):
    home = work.parent / "home"
    home.mkdir()
    (home / "thesis.tex").write_text("years of work", encoding="utf-8")
    monkeypatch.setenv("HOME", str(home))
    rc, _, err = run_cli(capsys, "play", "level.json", "--frames", home, "--steps", "5", "--overwrite")
    assert rc == 2
    assert "home directory" in one_line_error(err)
    assert (home / "thesis.tex").read_text(encoding="utf-8") == "years of work"


def test_directory_holding_the_level_is_never_replaced(work, capsys):
    (work / "levels").mkdir()
    shutil.copy(PAPER, work / "levels" / "mine.json")
    before = tree(work)
    rc, _, err = run_cli(capsys, "play", "levels/mine.json", "--frames", "levels", "--steps", "5", "--overwrite")
    assert rc == 2
    assert "input" in one_line_error(err)
    assert_clean(work, before)


@pytest.mark.parametrize("flag", ["--metrics", "--trace", "--gif"])
def test_the_level_is_never_overwritten(work, capsys, flag):
    before = tree(work)
    rc, _, err = run_cli(capsys, "play", "level.json", flag, "./level.json", "--steps", "5", "--overwrite")
    assert rc == 2
    assert "input" in one_line_error(err)
    assert_clean(work, before)


def test_colliding_outputs_are_refused(work, capsys):
    before = tree(work)
    rc, _, err = run_cli(capsys, "play", "level.json", "--frames", "out", "--metrics", "out/m.json", "--steps", "5")
    assert rc == 2 and "inside the output directory" in one_line_error(err)
    rc, _, err = run_cli(capsys, "play", "level.json", "--metrics", "same", "--trace", "same", "--steps", "5")
    assert rc == 2 and "two outputs" in one_line_error(err)
    assert_clean(work, before)


def test_outputs_through_symlinks_land_at_the_destination(work, capsys):
    real = work.parent / "bigdisk"
    real.mkdir()
    (real / "old_frames").mkdir()
    (real / "old_frames" / "frame_00000.png").write_bytes(b"old")
    (work / "frames").symlink_to(real / "old_frames")
    (real / "m.json").write_text("old metrics", encoding="utf-8")
    (work / "m.json").symlink_to(real / "m.json")
    rc, _, err = run_cli(capsys, "play", "level.json", "--frames", "frames", "--metrics", "m.json", "--steps", "10",
                         "--every", "5", "--scale", "10", "--overwrite")
    assert rc == 0, err
    assert (work / "frames").is_symlink() and (work / "m.json").is_symlink()  # the links are kept
    assert sorted(p.name for p in (real / "old_frames").iterdir()) == ["frame_00000.png", "frame_00001.png",
                                                                       "frame_00002.png"]
    with Image.open(real / "old_frames" / "frame_00000.png") as im:
        im.verify()
    assert json.loads((real / "m.json").read_text(encoding="utf-8"))["steps"] == 10
    assert sorted(p.name for p in real.iterdir()) == ["m.json", "old_frames"]  # no temporaries


def test_a_symlink_to_the_level_is_not_an_escape(work, capsys):
    (work / "alias.json").symlink_to(work / "level.json")
    before = tree(work)
    rc, _, err = run_cli(capsys, "play", "level.json", "--metrics", "alias.json", "--steps", "5", "--overwrite")
    assert rc == 2
    assert "input" in one_line_error(err)
    assert tree(work) == before


def test_level_strings_never_become_path_components(work, capsys):
    """A level whose name and ids look like paths writes exactly the files asked for, nowhere else."""
    data = json.loads(PAPER.read_text(encoding="utf-8"))
    data["name"] = "../../escape/../../etc/evil"
    evil_ids = ["../r1", "a/b", "..", "/abs", "r5\\x"]
    for r, new in zip(data["robots"], evil_ids):
        r["id"] = new
    data["goals"][0]["id"] = "../../goal"
    data["homes"][0]["id"] = "/tmp/home"
    data["chargers"][0]["id"] = "c/../../c"
    data["obstacles"][0]["id"] = "../o1"
    (work / "level.json").write_text(json.dumps(data), encoding="utf-8")
    parent_before = sorted(p.name for p in work.parent.iterdir())
    grand_before = sorted(p.name for p in work.parent.parent.iterdir())
    rc, out, err = run_cli(capsys, *all_outputs())
    assert rc == 0, err
    names = set(tree(work))
    frames = {f"frames/frame_{k:05d}.png" for k in range(9)}
    assert names == {"level.json", "frames", "m.json", "t.csv", "a.gif"} | frames
    assert sorted(p.name for p in work.parent.iterdir()) == parent_before
    assert sorted(p.name for p in work.parent.parent.iterdir()) == grand_before
    assert list(systmp_of(work).iterdir()) == []
    # the strings are data: they appear in the outputs verbatim
    m = json.loads((work / "m.json").read_text(encoding="utf-8"))
    assert list(m["robots"]) == evil_ids and m["level"] == data["name"]
    import csv

    with open(work / "t.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["robot"] for r in rows} == set(evil_ids)
    assert {r["target"] for r in rows} <= {"../../goal", "/tmp/home", "c/../../c"}


# --------------------------------------------------------------------------------------------
# a disk that fills up mid-run
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("how", ["save_png", "Image.save"])
def test_disk_full_while_writing_frames(work, capsys, monkeypatch, how):
    disk = DiskFull(monkeypatch, after=3, how=how)
    before = tree(work)
    rc, out, err = run_cli(capsys, *all_outputs())
    assert rc == 1
    assert "No space left on device" in one_line_error(err)
    assert disk.truncated, "the simulated disk never filled up"
    assert out == ""
    assert_clean(work, before)  # no frames dir, no metrics, no trace, no GIF, no temporaries
    assert_no_png_anywhere(work.parent)


def test_errors_name_the_users_path_not_the_temporary(work, capsys, monkeypatch):
    real = frames_mod.save_png

    def fake(img, path):
        if Path(path).name == "frame_00002.png":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(img, path)

    monkeypatch.setattr(frames_mod, "save_png", fake)
    before = tree(work)
    rc, _, err = run_cli(capsys, *all_outputs())
    assert rc == 1
    line = one_line_error(err)
    assert line == "pfarena: error: frames/frame_00002.png: No space left on device"
    assert_clean(work, before)


def test_disk_full_while_writing_frames_keeps_old_outputs(work, capsys, monkeypatch):
    make_old_outputs(work)
    DiskFull(monkeypatch, after=2)
    before = tree(work)
    rc, _, err = run_cli(capsys, *all_outputs(["--overwrite"]))
    assert rc == 1
    one_line_error(err)
    assert_clean(work, before)  # every old output byte for byte


def test_disk_full_in_gif_only_run_cleans_its_temp_frames(work, capsys, monkeypatch):
    DiskFull(monkeypatch, after=1)
    before = tree(work)
    rc, _, err = run_cli(capsys, "play", "level.json", "--gif", "a.gif", "--steps", "30", "--every", "5",
                         "--scale", "10")
    assert rc == 1
    one_line_error(err)
    assert_clean(work, before)


@pytest.mark.parametrize("target,budget", [("t.csv", 3000), ("m.json", 300), ("a.gif", 5000)])
@pytest.mark.parametrize("old", [False, True], ids=["fresh", "overwrite"])
def test_disk_full_while_writing_a_file(work, capsys, monkeypatch, target, budget, old):
    if old:
        make_old_outputs(work)
    opened = fill_disk_for(monkeypatch, target, budget=budget)
    before = tree(work)
    rc, _, err = run_cli(capsys, *all_outputs(["--overwrite"] if old else []))
    assert opened, "the writer under test was never opened"
    assert rc == 1
    line = one_line_error(err)
    assert "No space left on device" in line
    assert_clean(work, before)
    if not old:
        assert not (work / "m.json").exists()


@pytest.mark.parametrize("on_flush", [False, True], ids=["write", "flush"])
def test_disk_full_while_writing_an_apng(work, capsys, monkeypatch, on_flush):
    make_old_outputs(work)
    (work / "a.png").write_bytes(b"old apng")
    opened = fill_disk_for(monkeypatch, "a.png", budget=4000, on_flush=on_flush)
    before = tree(work)
    rc, _, err = run_cli(capsys, *all_outputs(["--apng", "a.png", "--overwrite"]))
    assert opened
    assert rc == 1
    assert "No space left on device" in one_line_error(err)
    assert_clean(work, before)


@pytest.mark.parametrize("target", ["t.csv", "m.json", "a.gif"])
def test_disk_full_reported_only_at_flush(work, capsys, monkeypatch, target):
    """Some file systems report ENOSPC only when buffered data is flushed at the end. The trace is
    finished after the metrics are written, so this is where a metrics file could wrongly appear."""
    fill_disk_for(monkeypatch, target, on_flush=True)
    before = tree(work)
    rc, _, err = run_cli(capsys, *all_outputs())
    assert rc == 1
    assert "No space left on device" in one_line_error(err)
    assert_clean(work, before)


def test_fsync_failure_commits_nothing(work, capsys, monkeypatch):
    real = os.fsync
    calls = []

    def fsync(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        return real(fd)

    monkeypatch.setattr(output.os, "fsync", fsync)
    before = tree(work)
    rc, _, err = run_cli(capsys, *all_outputs())
    assert rc == 1
    one_line_error(err)
    assert_clean(work, before)


# --------------------------------------------------------------------------------------------
# Ctrl-C
# --------------------------------------------------------------------------------------------

def _interrupt_at_step(monkeypatch, k: int) -> None:
    from pfarena.sim import Simulation

    real = Simulation.step

    def step(self, *a, **kw):
        if self.snapshot().step == k:
            raise KeyboardInterrupt
        return real(self, *a, **kw)

    monkeypatch.setattr(Simulation, "step", step)


@pytest.mark.parametrize("old", [False, True], ids=["fresh", "overwrite"])
def test_ctrl_c_in_the_loop(work, capsys, monkeypatch, old):
    if old:
        make_old_outputs(work)
    _interrupt_at_step(monkeypatch, 17)
    before = tree(work)
    rc, out, err = run_cli(capsys, *all_outputs(["--overwrite"] if old else []))
    assert rc == 130
    assert "interrupted" in one_line_error(err)
    assert out == ""
    assert_clean(work, before)


def test_ctrl_c_in_the_frame_writer(work, capsys, monkeypatch):
    DiskFull(monkeypatch, after=4, exc=KeyboardInterrupt())
    before = tree(work)
    rc, _, err = run_cli(capsys, *all_outputs())
    assert rc == 130
    one_line_error(err)
    assert_clean(work, before)


def test_ctrl_c_while_writing_the_gif(work, capsys, monkeypatch):
    import pfarena.cli.play as play

    real = play._write_gif

    def write_gif(fh, *a, **kw):
        fh.write(b"GIF89a partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(play, "_write_gif", write_gif)
    assert real is not write_gif
    make_old_outputs(work)
    before = tree(work)
    rc, _, err = run_cli(capsys, *all_outputs(["--overwrite"]))
    assert rc == 130
    one_line_error(err)
    assert_clean(work, before)


def test_real_sigint_to_a_subprocess(work):
    """A real Ctrl-C (SIGINT) in the middle of a long run: exit 130, no output, no temporaries."""
    env = dict(os.environ, TMPDIR=str(systmp_of(work)))
    proc = subprocess.Popen(
        [sys.executable, "-m", "pfarena", "play", "level.json", "--frames", "frames", "--every", "1",
         "--steps", "100000", "--scale", "5", "--metrics", "m.json", "--trace", "t.csv", "--gif", "a.gif",
         "--no-progress"],
        cwd=work, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            tmps = [p for p in work.iterdir() if p.name.startswith(".frames.tmp-")]
            if tmps and len(list(tmps[0].iterdir())) >= 5:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        assert tmps and len(list(tmps[0].iterdir())) >= 5, "the run never got going"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted" in one_line_error(err)
    assert out == ""
    assert sorted(p.name for p in work.iterdir()) == ["level.json"]
    assert list(systmp_of(work).iterdir()) == []


# --------------------------------------------------------------------------------------------
# success replaces
# --------------------------------------------------------------------------------------------

def test_successful_run_replaces_every_old_output(work, capsys):
    make_old_outputs(work)
    rc, _, err = run_cli(capsys, *all_outputs(["--overwrite"]))
    assert rc == 0, err
    assert sorted(p.name for p in (work / "frames").iterdir()) == [f"frame_{k:05d}.png" for k in range(9)]
    with Image.open(work / "frames" / "frame_00000.png") as im:
        im.verify()
    assert json.loads((work / "m.json").read_text(encoding="utf-8"))["steps"] == 40
    assert (work / "t.csv").read_text(encoding="utf-8").startswith("step,")
    with Image.open(work / "a.gif") as im:
        assert im.n_frames == 9
    assert sorted(p.name for p in work.iterdir()) == ["a.gif", "frames", "level.json", "m.json", "t.csv"]
    assert list(systmp_of(work).iterdir()) == []


# --------------------------------------------------------------------------------------------
# pfarena.output, directly
# --------------------------------------------------------------------------------------------

def test_atomic_file_appears_only_on_success(tmp_path):
    p = tmp_path / "f.txt"
    p.write_text("old", encoding="utf-8")
    with pytest.raises(RuntimeError), AtomicFile(p) as fh:
        fh.write("new, half")
        raise RuntimeError("boom")
    assert p.read_text(encoding="utf-8") == "old"
    assert [x.name for x in tmp_path.iterdir()] == ["f.txt"]
    with AtomicFile(p) as fh:
        fh.write("new")
    assert p.read_text(encoding="utf-8") == "new"
    assert [x.name for x in tmp_path.iterdir()] == ["f.txt"]


def test_atomic_file_binary_and_parents(tmp_path):
    p = tmp_path / "a" / "b" / "f.bin"
    with AtomicFile(p, "wb") as fh:
        fh.write(b"\x00\x01")
    assert p.read_bytes() == b"\x00\x01"
    q = tmp_path / "x" / "y" / "g.bin"
    with pytest.raises(OSError), AtomicFile(q, "wb") as fh:
        raise OSError(errno.ENOSPC, "full")
    assert not (tmp_path / "x").exists()  # the parents it created are gone again


def test_atomic_dir_refuses_non_empty_and_replaces_with_overwrite(tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    (d / "old").write_text("x", encoding="utf-8")
    with pytest.raises(OutputError, match="not empty"):
        AtomicDir(d)
    with pytest.raises(KeyboardInterrupt), AtomicDir(d, overwrite=True) as tmp:
        (tmp / "new").write_text("y", encoding="utf-8")
        raise KeyboardInterrupt
    assert sorted(x.name for x in d.iterdir()) == ["old"]
    with AtomicDir(d, overwrite=True) as tmp:
        (tmp / "new").write_text("y", encoding="utf-8")
    assert sorted(x.name for x in d.iterdir()) == ["new"]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["d"]


def test_outputs_commit_together_in_order(tmp_path):
    order = []
    real = os.replace

    def spy(a, b):
        if ".tmp-" in Path(a).name:
            order.append(Path(b).name)
        return real(a, b)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(output.os, "replace", spy)
        with Outputs() as outs:
            d = outs.dir(tmp_path / "frames")
            (d / "frame_00000.png").write_bytes(b"x")
            m = outs.file(tmp_path / "m.json")
            with outs.file(tmp_path / "t.csv") as fh:
                fh.write("trace")
            with m as fh:
                fh.write("{}")
            assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == []
    assert order == ["frames", "m.json", "t.csv"]  # declaration order
    assert (tmp_path / "m.json").read_text(encoding="utf-8") == "{}"


def test_outputs_roll_back_when_a_move_fails(tmp_path, monkeypatch):
    """If the second output cannot be moved into place, the first is put back as it was."""
    (tmp_path / "a.txt").write_text("old a", encoding="utf-8")
    (tmp_path / "b.txt").write_text("old b", encoding="utf-8")
    real = os.replace

    def replace(src, dst):
        if ".tmp-" in Path(src).name and Path(dst).name == "b.txt":
            raise OSError(errno.EXDEV, os.strerror(errno.EXDEV), str(src))
        return real(src, dst)

    monkeypatch.setattr(output.os, "replace", replace)
    with pytest.raises(OSError) as ei, Outputs() as outs:
        with outs.file(tmp_path / "a.txt") as fh:
            fh.write("new a")
        with outs.file(tmp_path / "b.txt") as fh:
            fh.write("new b")
    assert (tmp_path / "a.txt").read_text(encoding="utf-8") == "old a"
    assert (tmp_path / "b.txt").read_text(encoding="utf-8") == "old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]
    assert ei.value.filename == str(tmp_path / "b.txt")  # the user's name, not the temporary's


def test_outputs_declared_but_never_written_commit_nothing(tmp_path):
    with pytest.raises(RuntimeError, match="never written"), Outputs() as outs:
        with outs.file(tmp_path / "a.txt") as fh:
            fh.write("a")
        outs.file(tmp_path / "b.txt")
    assert list(tmp_path.iterdir()) == []


def test_signals_are_held_during_commit_and_cleanup():
    got = []
    with pytest.raises(KeyboardInterrupt):
        with output._signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
            got.append("still running")  # not interrupted inside the block
    assert got == ["still running"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
