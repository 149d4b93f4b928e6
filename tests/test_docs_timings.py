"""A wall-clock time in the docs names the machine and its load, or is given as a ratio: a bare
"runs in under a minute" is true on one machine on one day and misleads everyone else."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: "took 79 s", "in under a minute", "ran in 14.9 s", "in 2 minutes", "142 frames/s"
TIMING = re.compile(r"\b(?:took|takes|run in|runs in|ran in|in under|under|in)\s+(?:about\s+)?"
                    r"(?:a\s+minute|\d[\d,.]*\s?(?:ms|s|seconds?|minutes?|min)\b)"
                    r"|\b\d[\d,.]*\s?(?:steps|runs|frames)/s\b", re.I)
QUALIFIED = re.compile(r"load", re.I)
MACHINE = re.compile(r"machine", re.I)
RATIO = re.compile(r"×|\bratio\b|\bspeed-up\b|times as (?:fast|long)", re.I)


def paragraphs(text: str):
    """Prose paragraphs (blank-line separated), fenced code left out: command output may show times."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return [p for p in re.split(r"\n\s*\n", text) if p.strip()]


def unqualified(text: str) -> list[str]:
    return [" ".join(p.split())[:160] for p in paragraphs(text)
            if TIMING.search(p) and not RATIO.search(p) and not (QUALIFIED.search(p) and MACHINE.search(p))]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_timings_name_the_machine_and_load_or_are_ratios(page):
    assert unqualified(page.read_text(encoding="utf-8")) == []


def test_the_rule_catches_a_bare_timing():
    assert unqualified("The 827 tests run in under a minute.") != []
    assert unqualified("A sweep took 10.8 s.") != []
    assert unqualified("A sweep took 153.8 s on the 2-core machine at load average 4.") == []
    assert unqualified("pfarena is 6.5× slower than bare pymunk; 12,337 steps/s.") == []
    assert unqualified("```\nran in 3.2 s\n```") == []
    assert unqualified("300 steps (30 s simulated) in switch mode.") == []
