"""What a run is judged by, collected from snapshots and their events (outside the model).

``MetricsCollector.update(snap)`` is called once per snapshot; ``result()`` returns a
JSON-ready dict (no NaN, ids as keys)::

    {"steps", "time", "robots": {id: {goal_arrivals, home_arrivals, trips, charges, min_battery,
     final_battery, depleted, distance, stalled_steps, contacts: {robot, obstacle, wall},
     contact_time}},
     "contacts": {robot_robot, robot_obstacle, robot_wall},
     "contact_episodes": {robot_robot: {episodes, contact_time, worst_penetration, max_impulse,
     max_impact_speed}, robot_obstacle: {...}, robot_wall: {...}}, "totals": {...}}

A *trip* is a goal arrival followed by a home arrival. Contacts are counted as episodes
(:mod:`pfarena.contacts`): a press held for many steps is one, each bounce is one. A robot-robot
episode counts once per pair in ``contacts.robot_robot`` and once for each of the two robots in
their own counts and contact time. ``contact_time`` is in seconds, penetrations in world units,
impulses in mass units x units/s, speeds in units/s.
"""

from __future__ import annotations

import numpy as np

from .modes import STALLED


class MetricsCollector:
    """Accumulates per-robot counters from a Simulation's snapshots."""

    def __init__(self, sim):
        self.ids = sim.robot_ids
        self.dt = sim.dt
        n = len(self.ids)
        self._index = {rid: i for i, rid in enumerate(self.ids)}
        self.goal = np.zeros(n, dtype=np.int64)
        self.home = np.zeros(n, dtype=np.int64)
        self.trips = np.zeros(n, dtype=np.int64)
        self.charges = np.zeros(n, dtype=np.int64)
        self.stalled_steps = np.zeros(n, dtype=np.int64)
        self.book = sim.contacts  # contact episodes are read from the run's contact book
        self.min_battery = np.full(n, np.inf)
        self._been_to_goal = np.zeros(n, dtype=bool)
        self.depleted_at: dict[str, int] = {}
        self.last = None

    def update(self, snap) -> None:
        self.last = snap
        np.minimum(self.min_battery, snap.batteries, out=self.min_battery)
        self.stalled_steps += snap.modes == STALLED
        for ev in snap.events:
            i = self._index[ev.robot]
            if ev.kind == "goal":
                self.goal[i] += 1
                self._been_to_goal[i] = True
            elif ev.kind == "home":
                self.home[i] += 1
                if self._been_to_goal[i]:
                    self.trips[i] += 1
                    self._been_to_goal[i] = False
            elif ev.kind == "charge":
                self.charges[i] += 1
                # an instant charge refills within the step: the low point is only in the event
                self.min_battery[i] = min(self.min_battery[i], ev.value)
            elif ev.kind == "depleted":
                self.depleted_at.setdefault(ev.robot, ev.step)

    def result(self) -> dict:
        snap = self.last
        counts, ctime = self.book.per_robot()
        episodes = self.book.stats()
        robots = {}
        for i, rid in enumerate(self.ids):
            robots[rid] = {
                "goal_arrivals": int(self.goal[i]),
                "home_arrivals": int(self.home[i]),
                "trips": int(self.trips[i]),
                "charges": int(self.charges[i]),
                "min_battery": round(float(self.min_battery[i]), 6),
                "final_battery": round(float(snap.batteries[i]), 6),
                "depleted": rid in self.depleted_at,
                "depleted_at_step": self.depleted_at.get(rid),
                "distance": round(float(snap.odometer[i]), 6),
                "stalled_steps": int(self.stalled_steps[i]),
                "contacts": {"robot": int(counts[i, 0]), "obstacle": int(counts[i, 1]), "wall": int(counts[i, 2])},
                "contact_time": round(float(ctime[i]), 9),
            }
        totals = {
            "trips": int(self.trips.sum()),
            "goal_arrivals": int(self.goal.sum()),
            "home_arrivals": int(self.home.sum()),
            "charges": int(self.charges.sum()),
            "depleted": len(self.depleted_at),
            "min_battery": round(float(self.min_battery.min()), 6),
            "contacts": int(sum(e["episodes"] for e in episodes.values())),
            "stalled_steps": int(self.stalled_steps.sum()),
            "distance": round(float(snap.odometer.sum()), 6),
        }
        return {"steps": int(snap.step), "time": round(float(snap.time), 9), "robots": robots,
                "contacts": {k: e["episodes"] for k, e in episodes.items()}, "contact_episodes": episodes,
                "totals": totals}


def story_ok(metrics: dict) -> tuple[bool, list[str]]:
    """The default `pfarena check` verdict (:data:`pfarena.rules.DEFAULT_RULES`: no contact, no
    depletion, and every robot completed a goal -> home trip). Returns (ok, reasons)."""
    from .rules import DEFAULT_RULES, judge, parse_rules

    ok, verdicts = judge(parse_rules(DEFAULT_RULES), metrics)
    return ok, [r for v in verdicts for r in v.reasons]
