"""docs/controllers.md runs: its python blocks, in order, in one interpreter, from the repository root."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "controllers.md"
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)

pytest.importorskip("gymnasium", reason="the test extra installs pfarena[rl]")


def test_the_page_has_its_examples():
    text = PAGE.read_text(encoding="utf-8")
    code = BLOCK.findall(text)
    assert len(code) >= 6
    for needle in ("class Straight", "parallel_env", "FieldController", "action_space(agent).sample()",
                   "for seed in range"):
        assert any(needle in c for c in code), needle
    straight = next(c for c in code if "class Straight" in c)
    assert len(straight.strip().splitlines()) <= 22  # "a controller in about 20 lines"


def test_the_examples_run_and_the_field_matches_play(tmp_path):
    code = "\n\n".join(BLOCK.findall(PAGE.read_text(encoding="utf-8")))
    code += ("\n\nimport json\nfrom pfarena.cli import main\n"
             f"assert main(['play', 'levels/paper.json', '--steps', '300', '--metrics', {str(tmp_path / 'm.json')!r}]) == 0\n"
             f"play = json.load(open({str(tmp_path / 'm.json')!r}))\n"
             "field_env = gymnasium.make('pfarena/Paper-v0', action_scale='world', max_steps=300)\n"
             "field_env.reset(seed=0)\n"
             "fc = FieldController(field_env.unwrapped.level, np.random.default_rng(0))\n"
             "for _ in range(300):\n    field_env.step(fc.command(field_env.unwrapped.team_state()))\n"
             "m = field_env.unwrapped.metrics()\n"
             "assert m == {k: v for k, v in play.items() if k not in ('frames', 'every', 'seed', 'level')}\n"
             "print('DOC-OK')\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "DOC-OK" in p.stdout and "field " in p.stdout and "straight " in p.stdout
