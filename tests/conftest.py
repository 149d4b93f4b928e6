"""Shared test setup: a headless matplotlib backend, Ctrl-C as Python's default, and small level
fixtures."""

from __future__ import annotations

import copy
import json
import signal
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

# The signal tests need Ctrl-C to raise KeyboardInterrupt, here and in the commands they start. A
# test run launched with SIGINT ignored (by nohup, or as a background job of a non-interactive
# shell) passes the ignoring on to every process it starts; Python's default is put back instead.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

REPO = Path(__file__).resolve().parent.parent
LEVELS = REPO / "levels"
#: The bad-level corpus: tests/levels/bad_*.json, with the expected loader message of each.
BAD = REPO / "tests" / "levels"
EXPECTED = json.loads((BAD / "expected.json").read_text(encoding="utf-8"))["files"]
GOOD_LEVELS = sorted(LEVELS.rglob("*.json"))
BAD_LEVELS = sorted(BAD.glob("bad_*.json"))


def _base_level() -> dict:
    """A minimal valid level dict: a 20 x 20 world, one robot, one home, goal and charger."""
    return {
        "format": "pfarena-level",
        "version": 1,
        "name": "test",
        "world": {"width": 20, "height": 20},
        "obstacles": [],
        "robots": [{"id": "r1", "x": 5.0, "y": 10.0, "radius": 0.2, "battery": 100}],
        "homes": [{"id": "home", "x": 3.0, "y": 10.0}],
        "goals": [{"id": "goal", "x": 17.0, "y": 10.0}],
        "chargers": [{"id": "charger", "x": 10.0, "y": 3.0}],
    }


@pytest.fixture
def make_level():
    """Factory ``make_level(overrides=None, **top)`` -> validated Level.

    ``top`` replaces top-level keys of the base level (e.g. ``robots=[...]``, ``chargers=[]``);
    ``overrides`` is a ``{"section.key": value}`` dict applied with ``Level.with_overrides``.
    """
    from pfarena.level import parse_level

    def build(overrides: dict | None = None, **top):
        data = copy.deepcopy(_base_level())
        data.update(copy.deepcopy(top))
        level = parse_level(data)
        return level.with_overrides(overrides) if overrides else level

    return build


@pytest.fixture(scope="session")
def paper_level():
    """levels/paper.json, loaded."""
    from pfarena.level import load_level

    return load_level(LEVELS / "paper.json")


@pytest.fixture(scope="module")
def crowd(tmp_path_factory):
    """Eight robots pulled at a goal behind a post with the paper's literal controller and no
    repulsion: robot-robot and robot-obstacle contacts, some still touching at the end."""
    d = json.loads((LEVELS / "paper.json").read_text(encoding="utf-8"))
    d["name"] = "crowd"
    d["robots"] = [{"id": f"r{k}", "x": 3.0 + 0.5 * (k % 4), "y": 9.0 + 0.6 * (k // 4), "radius": 0.2,
                    "battery": 100, "goal": d["goals"][0]["id"], "home": d["homes"][0]["id"]} for k in range(8)]
    d["obstacles"] = [{"id": "post", "x": 10.0, "y": 9.3, "radius": 1.0}]
    d["goals"][0].update(x=17.0, y=9.3)
    d.setdefault("field", {}).update(alpha=10.0, obstacle_amplitude=0.0, robot_amplitude_factor=0.0,
                                     obstacle_form="centre", wall_factor=0.0, target_zone=0.0)
    d.setdefault("controller", {}).update(safety="none", keep_right=0.0, escape="none", arrival_gain=1.0,
                                          max_step=0.48)
    f = tmp_path_factory.mktemp("crowd") / "crowd.json"
    f.write_text(json.dumps(d), encoding="utf-8")
    return f
