"""What a run is judged by, collected from snapshots and their events (outside the model).

``MetricsCollector.update(snap)`` is called once per snapshot; ``result()`` returns a
JSON-ready dict (no NaN, ids as keys)::

    {"steps", "time", "robots": {id: {goal_arrivals, home_arrivals, trips, charges, min_battery,
     final_battery, depleted, distance, stalled_steps, contacts: {robot, obstacle, wall},
     contact_time, downtime, energy_per_trip}},
     "contacts": {robot_robot, robot_obstacle, robot_wall},
     "contact_episodes": {robot_robot: {episodes, contact_time, worst_penetration, max_impulse,
     max_impact_speed}, robot_obstacle: {...}, robot_wall: {...}},
     "chargers": {id: {capacity, rate, charges, utilisation, mean_charging, max_charging,
                       mean_queue, max_queue, mean_wait, max_wait}},
     "totals": {...}}

A *trip* is a goal arrival followed by a home arrival. Contacts are counted as episodes
(:mod:`pfarena.contacts`): a press held for many steps is one, each bounce is one. A robot-robot
episode counts once per pair in ``contacts.robot_robot`` and once for each of the two robots in
their own counts and contact time. ``contact_time`` is in seconds, penetrations in world units,
impulses in mass units x units/s, speeds in units/s.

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

from .modes import CHARGING, DEPLETED, MODES, QUEUED, STALLED, TO_CHARGER

#: Per mode code: whether a robot in that mode is off its task (on its way to, waiting at or at a
#: charger, or flat): its downtime.
_OFF_TASK = np.isin(np.arange(len(MODES)), [TO_CHARGER, QUEUED, CHARGING, DEPLETED])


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
        self._stalled_steps = np.zeros(n, dtype=np.int64)
        self.book = sim.contacts  # contact episodes are read from the run's contact book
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
        self._downtime_steps = np.zeros(n, dtype=np.int64)
        self._queued_at = np.full(n, -1, dtype=np.int64)
        self.waits: list[list[float]] = [[] for _ in range(n)]
        self.charger_waits: list[list[float]] = [[] for _ in range(c)]
        self._no_row = np.zeros(c, dtype=np.int64)
        self._no_row.flags.writeable = False
        self._queue_rows: list[np.ndarray] = []  # per step: (C,) queued robots
        self._charging_rows: list[np.ndarray] = []  # per step: (C,) charging robots
        self._run_modes, self._run_len = None, 0  # the modes of the last steps, and how many steps
        self._row_modes = self._row_targets = self._rows = None  # the last step's queue rows and what they are of

    def update(self, snap) -> None:
        self.last = snap
        np.minimum(self.min_battery, snap.batteries, out=self.min_battery)
        modes = snap.modes
        # Modes change on events, not every step, and a snapshot's modes and targets are the same
        # (read-only) arrays until they do: the per-mode counts are added once per run of equal
        # modes (_add_run), and a step with the last step's modes and targets has its queue rows.
        if modes is not self._run_modes:
            self._add_run()
            self._run_modes = modes
        self._run_len += 1
        if self.charger_ids:
            if modes is not self._row_modes or snap.targets is not self._row_targets:
                self._row_modes, self._row_targets = modes, snap.targets
                c = len(self.charger_ids)
                q = modes == QUEUED
                ch = modes == CHARGING
                if np.count_nonzero(q) or np.count_nonzero(ch):
                    t = snap.targets - self.first_charger
                    self._rows = (np.bincount(t[q], minlength=c), np.bincount(t[ch], minlength=c))
                    for row in self._rows:
                        row.flags.writeable = False
                else:  # nobody at a charger: the same (read-only) row of zeros
                    self._rows = (self._no_row, self._no_row)
            self._queue_rows.append(self._rows[0])
            self._charging_rows.append(self._rows[1])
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

    def _add_run(self) -> None:
        """Add the steps since the modes last changed to the per-mode counts (stalled steps, and
        downtime when the level has chargers)."""
        k, modes = self._run_len, self._run_modes
        if k:
            self._stalled_steps += (modes == STALLED) * k
            if self.charger_ids:
                self._downtime_steps += _OFF_TASK[modes] * k
        self._run_len = 0

    @property
    def stalled_steps(self) -> np.ndarray:
        """Steps each robot spent stalled so far ``(N,)``."""
        self._add_run()
        return self._stalled_steps

    @property
    def downtime_steps(self) -> np.ndarray:
        """Steps each robot spent off its task so far ``(N,)`` (0 without chargers)."""
        self._add_run()
        return self._downtime_steps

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
        self._add_run()
        snap = self.last
        counts, ctime = self.book.per_robot()
        episodes = self.book.stats()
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
                "contacts": {"robot": int(counts[i, 0]), "obstacle": int(counts[i, 1]), "wall": int(counts[i, 2])},
                "contact_time": round(float(ctime[i]), 9),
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
            "contacts": int(sum(e["episodes"] for e in episodes.values())),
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
                "contacts": {k: e["episodes"] for k, e in episodes.items()}, "contact_episodes": episodes,
                "chargers": self._chargers(int(snap.step)), "totals": totals}


def story_ok(metrics: dict) -> tuple[bool, list[str]]:
    """The default `pfarena check` verdict (:data:`pfarena.rules.DEFAULT_RULES`: no contact, no
    depletion, and every robot completed a goal -> home trip). Returns (ok, reasons)."""
    from .rules import DEFAULT_RULES, judge, parse_rules

    ok, verdicts = judge(parse_rules(DEFAULT_RULES), metrics)
    return ok, [r for v in verdicts for r in v.reasons]
