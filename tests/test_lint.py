"""The code passes ruff with the project's settings (pyproject.toml): pyflakes, pycodestyle, import
order, and the banned-api rule that keeps pymunk inside pfarena/physics.py."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_is_clean():
    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(ruff).exists():
        pytest.skip("ruff is not installed (pip install '.[test]' brings it)")
    p = subprocess.run([ruff, "check", "--no-cache", "pfarena", "tools", "tests"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr


def test_banned_api_catches_pymunk_outside_physics(tmp_path):
    """The ruff rule itself works: a module importing pymunk outside physics.py is flagged."""
    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(ruff).exists():
        pytest.skip("ruff is not installed")
    bad = tmp_path / "probe.py"
    bad.write_text("import pymunk\n\nprint(pymunk.version)\n", encoding="utf-8")
    p = subprocess.run([ruff, "check", "--no-cache", "--config", str(ROOT / "pyproject.toml"), "--select", "TID251",
                        str(bad)], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode != 0 and "TID251" in p.stdout, p.stdout + p.stderr
