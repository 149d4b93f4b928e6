"""``pfarena check --require RULE`` (pfarena.rules): each rule judged on its own line, its value in
--json, the defaults as before, exit 0 / 1 / 2, and the summary of a large team."""

from __future__ import annotations

import doctest
import json
from pathlib import Path

import pytest

from pfarena import rules as R
from pfarena.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "levels" / "paper.json"


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def rule_lines(out: str) -> list[str]:
    lines = out.splitlines()
    k = lines.index("rules:")
    return [ln for ln in lines[k + 1:] if ln.startswith(("  pass  ", "  FAIL  "))]


def test_paper_contacts_rule_alone_passes_a_short_run(capsys):
    rc, out, err = run(capsys, "check", PAPER, "--require", "contacts=0", "--steps", 20)
    assert rc == 0, out + err
    assert rule_lines(out) == ["  pass  contacts=0  measured: 0 episodes, 0 s in contact"]
    assert out.splitlines()[-1] == "PASS: 1 of 1 rules hold"


def test_defaults_are_no_contact_no_depletion_a_trip_each(capsys):
    rc, out, _ = run(capsys, "check", PAPER, "--steps", 20)
    assert rc == 1
    lines = rule_lines(out)
    assert [ln.split()[:2] for ln in lines] == [["pass", "contacts=0"], ["pass", "depleted=0"], ["FAIL", "trips>=1"]]
    assert "measured: fewest of any robot 0; 5 of 5 robots break it" in lines[2]
    assert "FAIL: 1 of 3 rules broken (trips>=1); 5 of 5 robots offend" in out
    assert sum("no goal->home trip completed" in ln for ln in out.splitlines()) == 5
    rc, out, _ = run(capsys, "check", PAPER)  # the full run: all three hold
    assert rc == 0 and out.splitlines()[-1] == "PASS: 3 of 3 rules hold"


def test_every_rule_has_its_line_and_json_value(crowd, capsys):
    reqs = ["contacts=0", "depleted=0", "trips>=1", "stalled<=5%", "contacts.robot_obstacle<1000",
            "penetration<=0.5", "impulse>=0"]
    argv = ["check", crowd, "--steps", 120]
    for r in reqs:
        argv += ["--require", r]
    rc, out, _ = run(capsys, *argv)
    assert rc == 1
    lines = rule_lines(out)
    assert [ln.split()[1] for ln in lines] == reqs
    rc_j, out_j, _ = run(capsys, *argv, "--json")
    assert rc_j == 1
    j = json.loads(out_j)
    m = j
    v = {r["rule"]: r for r in j["rules"]}
    assert list(v) == reqs and j["ok"] is False
    assert v["contacts=0"]["value"] == m["totals"]["contacts"] > 0 and v["contacts=0"]["ok"] is False
    assert set(v["contacts=0"]["offenders"]) == {rid for rid, r in m["robots"].items() if sum(r["contacts"].values())}
    assert v["depleted=0"]["value"] == 0 and v["depleted=0"]["ok"]
    assert v["trips>=1"]["value"] == min(r["trips"] for r in m["robots"].values())
    assert v["stalled<=5%"]["value"] == pytest.approx(100.0 * m["totals"]["stalled_steps"] / (8 * 120))
    assert v["stalled<=5%"]["unit"] == "%"
    assert v["contacts.robot_obstacle<1000"]["value"] == m["contacts"]["robot_obstacle"]
    worst = max(e["worst_penetration"] for e in m["contact_episodes"].values())
    assert v["penetration<=0.5"]["value"] == worst > 0 and v["penetration<=0.5"]["ok"]
    assert v["impulse>=0"]["value"] == max(e["max_impulse"] for e in m["contact_episodes"].values()) > 0
    # the text lines say the same values
    assert f"measured: {m['totals']['contacts']:g} episodes" in lines[0]
    assert all(k in j for k in ("robots", "totals", "contacts", "contact_episodes", "reasons"))


def test_a_single_failing_rule_exits_1_and_names_both_robots_of_a_pair(crowd, capsys):
    rc, out, _ = run(capsys, "check", crowd, "--steps", 120, "--require", "contacts.robot_robot=0")
    assert rc == 1
    offenders = [ln.strip() for ln in out.splitlines() if ln.startswith("  r") and ": contacts robot=" in ln]
    assert len(offenders) >= 2  # a robot-robot episode involves two robots, and each is named
    rc, _, _ = run(capsys, "check", crowd, "--steps", 120, "--require", "contacts.robot_robot>=1")
    assert rc == 0


@pytest.mark.parametrize("rule,fragment", [
    ("trips=>1", "'=>' is not an operator"),
    ("trip>=1", "unknown quantity 'trip' (did you mean 'trips'?)"),
    ("trips>=x", "'x' is not a number"),
    ("trips>=10%", "trips is a count of trips, not a share; drop the %"),
    ("contacts<=-1", "the value must be >= 0"),
    ("stalled<=150%", "a percentage must be at most 100"),
    ("stalled<=nan", "must be a finite number"),
    ("", "expected NAME OP VALUE"),
])
def test_bad_rules_exit_2_before_running(capsys, monkeypatch, rule, fragment):
    import pfarena.sim

    def boom(*a, **k):
        raise AssertionError("ran the level")

    monkeypatch.setattr(pfarena.sim, "Simulation", boom)
    rc, out, err = run(capsys, "check", PAPER, "--require", "contacts=0", "--require", rule)
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"pfarena: error: --require {rule!r}: ") and fragment in lines[0]


def test_summary_by_default_above_20_robots_with_rules(tmp_path, capsys):
    f = tmp_path / "big.json"
    assert main(["level", "random", str(f), "--robots", "30", "--obstacles", "3", "--seed", "2"]) == 0
    capsys.readouterr()
    rc, out, _ = run(capsys, "check", f, "--steps", 10, "--require", "trips>=1", "--require", "stalled<=50%")
    assert rc == 1
    lines = out.splitlines()
    assert lines[1].startswith("robots: 30;") and len(lines) < 25
    assert [ln.split()[:2] for ln in rule_lines(out)] == [["FAIL", "trips>=1"], ["pass", "stalled<=50%"]]
    reason = next(ln for ln in lines if "no goal->home trip completed" in ln)  # once, its robots grouped
    assert " robots: no goal->home trip completed (r" in reason and " more)" in reason


def test_rule_semantics_on_hand_made_metrics():
    robots = {"a": {"trips": 2, "depleted": False, "depleted_at_step": None, "stalled_steps": 0,
                    "contacts": {"robot": 0, "obstacle": 0, "wall": 0}},
              "b": {"trips": 0, "depleted": True, "depleted_at_step": 7, "stalled_steps": 10,
                    "contacts": {"robot": 0, "obstacle": 1, "wall": 0}}}
    ep = {k: {"episodes": 0, "contact_time": 0.0, "worst_penetration": 0.0, "max_impulse": 0.0,
              "max_impact_speed": 0.0} for k in ("robot_robot", "robot_obstacle", "robot_wall")}
    ep["robot_obstacle"].update(episodes=1, contact_time=0.3, worst_penetration=0.02, max_impulse=1.5)
    m = {"steps": 100, "robots": robots, "totals": {"depleted": 1, "stalled_steps": 10, "contacts": 1},
         "contacts": {"robot_robot": 0, "robot_obstacle": 1, "robot_wall": 0}, "contact_episodes": ep}

    def judge(text):
        return R.evaluate(R.parse_rule(text), m)

    assert (judge("depleted=0").holds, judge("depleted<=50%").holds, judge("depleted<50%").holds) == (False, True, False)
    assert judge("depleted<=50%").value == 50.0
    assert judge("stalled<=5%").value == 5.0 and judge("stalled<=5%").holds and not judge("stalled<5%").holds
    assert judge("stalled<=10").holds and not judge("stalled<=9").holds
    v = judge("trips>=1")
    assert (v.value, v.holds, v.reasons) == (0.0, False, ("b: no goal->home trip completed",))
    assert judge("trips<=1").value == 2.0 and judge("trips<=1").reasons == ("a: more trips than allowed (2)",)
    assert judge("trips>=3").reasons == ("a: fewer trips than required (2)", "b: no goal->home trip completed")
    assert judge("stalled<=5").reasons == ("b: stalled (10 steps)",)
    assert judge("contacts.robot_wall=0").holds and not judge("contacts.robot_obstacle=0").holds
    assert judge("penetration<=0.02").holds and not judge("penetration<0.02").holds
    assert judge("impulse==1.5").holds and judge("impulse==1.5").rule.text == "impulse=1.5"


def test_rules_doctest():
    res = doctest.testmod(R)
    assert res.attempted >= 2 and res.failed == 0
