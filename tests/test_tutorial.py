"""docs/tutorial.md runs: its bash and python blocks, in order, in one fresh directory."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "tutorial.md"
BLOCK = re.compile(r"^```(bash|python)\n(.*?)^```", re.S | re.M)


def blocks() -> list[tuple[str, str]]:
    return BLOCK.findall(PAGE.read_text(encoding="utf-8"))


def test_the_tutorial_has_its_steps():
    kinds = [k for k, _ in blocks()]
    text = "\n".join(code for _, code in blocks())
    assert kinds.count("python") >= 1 and kinds.count("bash") >= 8
    for step in ("level new", "level add", "play", "check", "--set", "level set", "report", "sweep"):
        assert f"pfarena {step}" in text or step in text, step


@pytest.mark.slow
def test_every_code_block_runs(tmp_path, monkeypatch):
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
               MPLBACKEND="Agg")
    monkeypatch.chdir(tmp_path)
    for k, (kind, code) in enumerate(blocks()):
        if kind == "bash":
            p = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", code], cwd=tmp_path, env=env,
                               capture_output=True, text=True, timeout=600)
            assert p.returncode == 0, f"block {k}:\n{code}\nstdout:\n{p.stdout}\nstderr:\n{p.stderr}"
        else:
            exec(compile(code, f"{PAGE}:block{k}", "exec"), {"__name__": "__tutorial__"})
            os.chdir(tmp_path)
    work = tmp_path / "arena-work"
    assert (work / "arena.gif").is_file() and (work / "report" / "report.html").is_file()
    assert (work / "sweep" / "runs.csv").is_file()
