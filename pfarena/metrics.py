"""What a run is judged by, collected from snapshots and their events (outside the model).

``MetricsCollector.update(snap)`` is called once per snapshot; ``result()`` returns a
JSON-ready dict (no NaN, ids as keys)::

    {"steps", "time", "robots": {id: {goal_arrivals, home_arrivals, trips, charges, min_battery,
     final_battery, depleted, distance, stalled_steps, contacts: {robot, obstacle, wall},
     downtime, energy_per_trip}},
     "contacts": {robot_robot, robot_obstacle, robot_wall},
     "chargers": {id: {capacity, rate, charges, utilisation, mean_charging, max_charging,
                       mean_queue, max_queue, mean_wait, max_wait}},
     "totals": {...}}

A *trip* is a goal arrival followed by a home arrival. Robot-robot contacts count once per
pair in ``contacts.robot_robot`` and once for each of the two robots in their own counts.

Charger metrics: a *wait* is the time (s) from joining a charger's queue to starting to charge (0
for a robot that found a free slot), summed up per charger and in ``totals``; a robot's *downtime* the time (s) a robot spends off its task:
heading to, queued at or charging at a charger, or flat; *energy_per_trip* the battery it used
(percent of a standard battery, that is times its ``battery_capacity``) over its trips (``null``
without a trip); ``totals.energy`` is the team's total. A charger's *utilisation* is its charging robot-time over slots x run time
(``null`` for a charger without a slot limit, whose ``mean_charging`` says how busy it was).
:meth:`MetricsCollector.queue_series` gives queue length and charging robots per charger per step.
"""

from __future__ import annotations

import numpy as np

from .modes import CHARGING, DEPLETED, QUEUED, STALLED, TO_CHARGER

_CONTACT_KEY = {"robot-robot": "robot", "robot-obstacle": "obstacle", "robot-wall": "wall"}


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
        self.contacts = np.zeros((n, 3), dtype=np.int64)
        self.pair_contacts = {"robot_robot": 0, "robot_obstacle": 0, "robot_wall": 0}
        self.min_battery = np.full(n, np.inf)
        self._been_to_goal = np.zeros(n, dtype=bool)
        self.depleted_at: dict[str, int] = {}
        self.last = None
        lv = sim.level
        self.charger_ids = tuple(c.id for c in lv.chargers)
        self._charger_index = {cid: k for k, cid in enumerate(self.charger_ids)}
        self.charger_capacity = [c.capacity for c in lv.chargers]
        self.charger_rate = [None if not np.isfinite(r) else float(r) for r in sim.chargers.rate]
        self.first_charger = sim.first_charger
        self.battery_capacity = np.array([r.battery_capacity for r in lv.robots], dtype=np.float64)
        c = len(self.charger_ids)
        self.charger_charges = np.zeros(c, dtype=np.int64)
        self.downtime_steps = np.zeros(n, dtype=np.int64)
        self._queued_at = np.full(n, -1, dtype=np.int64)
        self.waits: list[list[float]] = [[] for _ in range(n)]
        self.charger_waits: list[list[float]] = [[] for _ in range(c)]
        self._queue_rows: list[np.ndarray] = []  # per step: (C,) queued robots
        self._charging_rows: list[np.ndarray] = []  # per step: (C,) charging robots

    def update(self, snap) -> None:
        self.last = snap
        np.minimum(self.min_battery, snap.batteries, out=self.min_battery)
        modes = snap.modes
        self.stalled_steps += modes == STALLED
        if self.charger_ids:
            off = (modes == TO_CHARGER) | (modes == QUEUED) | (modes == CHARGING) | (modes == DEPLETED)
            self.downtime_steps += off
            c = len(self.charger_ids)
            t = snap.targets - self.first_charger
            q = modes == QUEUED
            self._queue_rows.append(np.bincount(t[q], minlength=c) if q.any() else np.zeros(c, dtype=np.int64))
            ch = modes == CHARGING
            self._charging_rows.append(np.bincount(t[ch], minlength=c) if ch.any() else np.zeros(c, dtype=np.int64))
        self.energy = snap.energy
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
            elif ev.kind == "queue":
                self._queued_at[i] = ev.step
            elif ev.kind == "charge":
                self.charges[i] += 1
                k = self._charger_index.get(ev.other)
                wait = 0.0 if self._queued_at[i] < 0 else (ev.step - self._queued_at[i]) * self.dt
                self._queued_at[i] = -1
                self.waits[i].append(wait)
                if k is not None:
                    self.charger_charges[k] += 1
                    self.charger_waits[k].append(wait)
                # an instant charge refills within the step: the low point is only in the event
                self.min_battery[i] = min(self.min_battery[i], ev.value)
            elif ev.kind == "depleted":
                self.depleted_at.setdefault(ev.robot, ev.step)
            elif ev.kind == "contact":
                key = _CONTACT_KEY[ev.detail]
                self.pair_contacts[ev.detail.replace("-", "_")] += 1
                self.contacts[i, ("robot", "obstacle", "wall").index(key)] += 1
                if key == "robot":
                    self.contacts[self._index[ev.other], 0] += 1

    def queue_series(self) -> tuple[np.ndarray, np.ndarray]:
        """Queued and charging robots per charger at every step recorded: two ``(S, C)`` int arrays."""
        c = len(self.charger_ids)
        if not self._queue_rows:
            return np.zeros((0, c), dtype=np.int64), np.zeros((0, c), dtype=np.int64)
        return np.array(self._queue_rows), np.array(self._charging_rows)

    def _chargers(self, steps: int) -> dict:
        queue, charging = self.queue_series()
        out = {}
        for k, cid in enumerate(self.charger_ids):
            cap = self.charger_capacity[k]
            w = self.charger_waits[k]
            busy = float(charging[1:, k].sum()) if len(charging) else 0.0  # steps 1..S: charging over each step
            out[cid] = {
                "capacity": cap, "rate": self.charger_rate[k], "charges": int(self.charger_charges[k]),
                "utilisation": None if cap is None or steps == 0 else round(busy / (cap * steps), 6),
                "mean_charging": round(busy / steps, 6) if steps else 0.0,
                "max_charging": int(charging[:, k].max()) if len(charging) else 0,
                "mean_queue": round(float(queue[1:, k].mean()), 6) if len(queue) > 1 else 0.0,
                "max_queue": int(queue[:, k].max()) if len(queue) else 0,
                "mean_wait": round(float(np.mean(w)), 6) if w else 0.0,
                "max_wait": round(float(np.max(w)), 6) if w else 0.0,
            }
        return out

    def result(self) -> dict:
        snap = self.last
        robots = {}
        energy = (snap.energy if snap.energy is not None else np.zeros(len(self.ids))) * self.battery_capacity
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
                "contacts": {"robot": int(self.contacts[i, 0]), "obstacle": int(self.contacts[i, 1]),
                             "wall": int(self.contacts[i, 2])},
                "downtime": round(float(self.downtime_steps[i] * self.dt), 3),
                "energy_per_trip": round(float(energy[i] / self.trips[i]), 3) if self.trips[i] else None,
            }
        totals = {
            "trips": int(self.trips.sum()),
            "goal_arrivals": int(self.goal.sum()),
            "home_arrivals": int(self.home.sum()),
            "charges": int(self.charges.sum()),
            "depleted": len(self.depleted_at),
            "min_battery": round(float(self.min_battery.min()), 6),
            "contacts": int(sum(self.pair_contacts.values())),
            "stalled_steps": int(self.stalled_steps.sum()),
            "distance": round(float(snap.odometer.sum()), 6),
        }
        waits = [w for ws in self.waits for w in ws]
        trips = int(self.trips.sum())
        totals.update({
            "mean_wait": round(float(np.mean(waits)), 6) if waits else 0.0,
            "max_wait": round(float(np.max(waits)), 6) if waits else 0.0,
            "downtime": round(float(self.downtime_steps.sum() * self.dt), 6),
            "energy": round(float(energy.sum()), 6),
            "energy_per_trip": round(float(energy.sum() / trips), 6) if trips else None,
        })
        return {"steps": int(snap.step), "time": round(float(snap.time), 9), "robots": robots,
                "contacts": dict(self.pair_contacts), "chargers": self._chargers(int(snap.step)), "totals": totals}


def story_ok(metrics: dict) -> tuple[bool, list[str]]:
    """The `pfarena check` verdict: no contact, no depletion, and every robot completed a
    goal -> home trip. Returns (ok, reasons)."""
    reasons = []
    for rid, m in metrics["robots"].items():
        if m["depleted"]:
            reasons.append(f"{rid}: battery ran flat at step {m['depleted_at_step']}")
        c = m["contacts"]
        if c["robot"] or c["obstacle"] or c["wall"]:
            reasons.append(f"{rid}: contacts robot={c['robot']} obstacle={c['obstacle']} wall={c['wall']}")
        if m["trips"] < 1:
            reasons.append(f"{rid}: no goal->home trip completed")
    return not reasons, reasons
