"""The rules a run is judged by in ``pfarena check``: ``contacts=0``, ``trips>=1``, ``stalled<=5%``.

A rule is ``NAME OP VALUE``: a measured quantity, one of ``=`` (or ``==``), ``<=``, ``>=``, ``<``,
``>``, and a number, with ``%`` for the quantities that have a whole to be a share of. Parsing
happens before the run (a bad rule is a :class:`RuleError`, exit 2); :func:`evaluate` reads a
run's metrics (:mod:`pfarena.metrics`) and says, per rule, the measured value, whether it holds
and which robots offend.

>>> [r.text for r in parse_rules(["contacts=0", "trips >= 1", "stalled<=5%"])]
['contacts=0', 'trips>=1', 'stalled<=5%']
>>> parse_rules(["trip>=1"])
Traceback (most recent call last):
...
pfarena.rules.RuleError: --require 'trip>=1': unknown quantity 'trip' (did you mean 'trips'?); known: contacts, contacts.robot_robot, contacts.robot_obstacle, contacts.robot_wall, depleted, trips, stalled, penetration, impulse
"""

from __future__ import annotations

import difflib
import math
import operator
import re
from dataclasses import dataclass

from .errors import InputError


class RuleError(InputError):
    """A ``--require`` rule that cannot be read (exit 2)."""


@dataclass(frozen=True)
class Quantity:
    """What a rule can measure. ``scope`` is ``team`` (one value for the run) or ``robot`` (every
    robot must satisfy the rule; the value shown is the worst robot's). ``whole`` names what a
    percentage is a share of (``None``: no percentages)."""

    name: str
    doc: str
    unit: str
    scope: str
    whole: str | None = None


QUANTITIES = {q.name: q for q in (
    Quantity("contacts", "contact episodes of every kind (a robot-robot episode counts once)", "episodes", "team"),
    Quantity("contacts.robot_robot", "robot-robot contact episodes", "episodes", "team"),
    Quantity("contacts.robot_obstacle", "robot-obstacle contact episodes", "episodes", "team"),
    Quantity("contacts.robot_wall", "robot-wall contact episodes", "episodes", "team"),
    Quantity("depleted", "robots whose battery ran flat", "robots", "team", "robots"),
    Quantity("trips", "goal -> home trips completed, by every robot", "trips", "robot"),
    Quantity("stalled", "robot-steps spent stalled", "robot-steps", "team", "robot-steps"),
    Quantity("penetration", "deepest overlap of any contact episode", "world units", "team"),
    Quantity("impulse", "largest summed impulse of any contact episode", "mass*units/s", "team"),
)}

#: The rules of a check given no ``--require``: no contact, no depletion, a trip for every robot.
DEFAULT_RULES = ("contacts=0", "depleted=0", "trips>=1")

_OPS = {"=": operator.eq, "==": operator.eq, "<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt}
_RULE = re.compile(r"^\s*([A-Za-z_][A-Za-z_.]*)\s*(==|<=|>=|=|<|>)\s*([^\s%]+)\s*(%?)\s*$")


@dataclass(frozen=True)
class Rule:
    name: str
    op: str
    limit: float
    percent: bool = False

    @property
    def text(self) -> str:
        op = "=" if self.op == "==" else self.op
        return f"{self.name}{op}{self.limit:g}{'%' if self.percent else ''}"

    def holds(self, value: float) -> bool:
        return bool(_OPS[self.op](value, self.limit))


def parse_rule(text: str) -> Rule:
    """One rule, e.g. ``"stalled<=5%"``; a RuleError naming the rule and what is wrong otherwise."""
    where = f"--require {text!r}"
    m = _RULE.match(text)
    if not m:
        raise RuleError(f"{where}: expected NAME OP VALUE with OP one of =, <=, >=, <, > (e.g. trips>=1 or "
                        "stalled<=5%)")
    name, op, num, pct = m.groups()
    if num[0] in "<>=!":
        bad = op + num[: len(num) - len(num.lstrip("<>=!"))]
        raise RuleError(f"{where}: {bad!r} is not an operator; expected NAME OP VALUE with OP one of =, <=, >=, "
                        "<, > (e.g. trips>=1)")
    if name not in QUANTITIES:
        close = difflib.get_close_matches(name, list(QUANTITIES), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise RuleError(f"{where}: unknown quantity {name!r}{hint}; known: {', '.join(QUANTITIES)}")
    try:
        limit = float(num)
    except ValueError:
        raise RuleError(f"{where}: {num!r} is not a number") from None
    if not math.isfinite(limit):
        raise RuleError(f"{where}: the value must be a finite number, got {num!r}")
    if limit < 0:
        raise RuleError(f"{where}: {name} is never negative; the value must be >= 0")
    q = QUANTITIES[name]
    if pct:
        if q.whole is None:
            raise RuleError(f"{where}: {name} is a count of {q.unit}, not a share; drop the %")
        if limit > 100:
            raise RuleError(f"{where}: a percentage must be at most 100")
    return Rule(name, op, limit, bool(pct))


def parse_rules(texts) -> list[Rule]:
    return [parse_rule(t) for t in texts]


@dataclass(frozen=True)
class Verdict:
    """A rule's outcome: the measured ``value`` (in percent for a percentage rule), whether it
    ``holds``, a short ``measured`` text, and per offending robot a reason ``"r1: ..."``."""

    rule: Rule
    value: float
    holds: bool
    measured: str
    reasons: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        q = QUANTITIES[self.rule.name]
        return {"rule": self.rule.text, "quantity": self.rule.name, "op": "=" if self.rule.op == "==" else self.rule.op,
                "limit": self.rule.limit, "unit": "%" if self.rule.percent else q.unit, "value": self.value,
                "ok": self.holds, "offenders": [r.partition(": ")[0] for r in self.reasons]}


def _contact_text(c: dict) -> str:
    return f"contacts robot={c['robot']} obstacle={c['obstacle']} wall={c['wall']}"


def evaluate(rule: Rule, metrics: dict) -> Verdict:
    """Judge one rule on a run's metrics."""
    robots, t = metrics["robots"], metrics["totals"]
    n = len(robots)
    name = rule.name
    reasons: list[str] = []
    if name == "trips":
        trips = {rid: m["trips"] for rid, m in robots.items()}
        bad = [rid for rid, k in trips.items() if not rule.holds(k)]
        if rule.op in (">=", ">"):
            value, which = min(trips.values(), default=0), "fewest"
        elif rule.op in ("<=", "<"):
            value, which = max(trips.values(), default=0), "most"
        else:
            value, which = (trips[bad[0]] if bad else rule.limit), "worst"
        for rid in bad:
            k = trips[rid]
            if k == 0 and rule.limit >= 1:
                reasons.append(f"{rid}: no goal->home trip completed")
            else:
                what = {">=": "fewer trips than required", ">": "fewer trips than required",
                        "<=": "more trips than allowed", "<": "more trips than allowed"}.get(rule.op, "another trip count")
                reasons.append(f"{rid}: {what} ({k})")
        measured = f"{which} of any robot {value:g}; {len(bad)} of {n} robots break it"
        return Verdict(rule, float(value), not bad, measured, tuple(reasons))
    if name == "depleted":
        count = int(t["depleted"])
        value = 100.0 * count / n if rule.percent else float(count)
        ok = rule.holds(value)
        if not ok:
            reasons = [f"{rid}: battery ran flat at step {m['depleted_at_step']}" for rid, m in robots.items()
                       if m["depleted"]]
        measured = f"{count} of {n} robots" + (f" ({value:.3g} %)" if rule.percent else "")
        return Verdict(rule, value, ok, measured, tuple(reasons))
    if name == "stalled":
        steps = int(t["stalled_steps"])
        whole = max(1, n * int(metrics["steps"]))
        value = 100.0 * steps / whole if rule.percent else float(steps)
        ok = rule.holds(value)
        measured = f"{steps} of {whole} robot-steps ({100.0 * steps / whole:.3g} %)"
        if not ok:
            reasons = [f"{rid}: stalled ({m['stalled_steps']} steps)" for rid, m in
                       sorted(robots.items(), key=lambda kv: -kv[1]["stalled_steps"]) if m["stalled_steps"]]
        return Verdict(rule, value, ok, measured, tuple(reasons))
    if name.startswith("contacts"):
        kind = name.partition(".")[2]
        value = float(metrics["contacts"][kind] if kind else t["contacts"])
        ok = rule.holds(value)
        key = {"robot_robot": "robot", "robot_obstacle": "obstacle", "robot_wall": "wall"}.get(kind)
        if not ok:  # the robots with the most such contacts first
            own = {rid: (m["contacts"][key] if key else sum(m["contacts"].values())) for rid, m in robots.items()}
            reasons = [f"{rid}: {_contact_text(robots[rid]['contacts'])}"
                       for rid in sorted((r for r in own if own[r]), key=lambda r: -own[r])]
        ep = metrics.get("contact_episodes", {})
        kinds = [kind] if kind else list(ep)
        ctime = sum(ep[k]["contact_time"] for k in kinds if k in ep)
        measured = f"{value:g} episodes, {ctime:.3g} s in contact"
        return Verdict(rule, value, ok, measured, tuple(reasons))
    ep = metrics["contact_episodes"]
    field = {"penetration": "worst_penetration", "impulse": "max_impulse"}[name]
    value = max((e[field] for e in ep.values()), default=0.0)
    ok = rule.holds(value)
    return Verdict(rule, float(value), ok, f"{value:.4g} {QUANTITIES[name].unit}")


def judge(rules, metrics: dict) -> tuple[bool, list[Verdict]]:
    """Every rule's verdict, and whether they all hold."""
    verdicts = [evaluate(r, metrics) for r in rules]
    return all(v.holds for v in verdicts), verdicts
