"""What the Gymnasium and PettingZoo environments share: options, observations, rewards, seeding.

Numpy only; the environments' libraries are imported by their own modules
(:mod:`pfarena.envs.gymnasium`, :mod:`pfarena.envs.pettingzoo`). One robot's observation is a
float32 vector of ``obs_size(k_obstacles, k_robots)`` numbers (see docs/controllers.md):

====================  ==========================================================================
index                 meaning (world units, seconds)
====================  ==========================================================================
0, 1                  own position x, y
2, 3                  own velocity vx, vy (units/s)
4                     own battery, as a fraction 0..1
5, 6                  current target (goal, home or charger) relative to the robot: tx - x, ty - y
7                     1 if charging or depleted (the robot cannot move), else 0
8                     1 if heading for its charger or charging, else 0
9 + 4j ...            j-th nearest obstacle (by clearance): dx, dy, radius, present (below)
9 + 4 K_o + 5j ...    j-th nearest other robot: dx, dy, dvx, dvy (relative velocity), present
====================  ==========================================================================

Absent neighbours (fewer obstacles or robots than asked for) are all zeros, ``present = 0``.
Obstacles of every shape are ranked by their true clearance and each is given as the disc that
touches the robot's nearest part of it (:func:`pfarena.sense.nearest_obstacles`): a circle as its
centre and radius, a wall as the nearest point of its centreline and half its thickness, a polygon
as the nearest point of its boundary and radius 0. So ``hypot(dx, dy) - radius`` is the distance
from the robot's centre to the obstacle's surface, whatever its shape.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..controllers.base import TeamState
from ..errors import InputError
from ..level import Level, load_level
from ..modes import MODES
from ..sense import nearest_ids, nearest_obstacle_ids, nearest_obstacles

#: Level names the environments accept instead of a path (shipped with the package).
BUILTIN_LEVELS = {"paper": Path(__file__).resolve().parents[1] / "data" / "levels" / "paper.json"}
OWN = 9
OBSTACLE_FIELDS = 4
ROBOT_FIELDS = 5
ACTION_SCALES = ("normalized", "world")
#: What an action is: a velocity per robot, or a force per robot (see :meth:`Core.command`).
ACTIONS = ("velocity", "force")
#: Velocities in observations are clipped to this many times the top speed ``max_step / dt``.
VELOCITY_BOUND = 10.0
REWARD_KEYS = ("trip", "contact", "depleted", "energy", "progress")
#: Default reward weights (see :class:`EnvOptions`).
DEFAULT_REWARDS = {"trip": 1.0, "contact": -0.1, "depleted": -1.0, "energy": -0.01, "progress": 0.0}


def extra_hint(package: str) -> str:
    return f"{package} is not installed: pip install 'pfarena[rl]'"


def obs_size(k_obstacles: int, k_robots: int) -> int:
    return OWN + OBSTACLE_FIELDS * k_obstacles + ROBOT_FIELDS * k_robots


def resolve_level(level) -> tuple[Level, str]:
    """A Level from a Level, a path or a built-in name ("paper"); ``(level, where)``."""
    if isinstance(level, Level):
        return level, level.name
    if level is None:
        raise InputError("level: give a level file path, a Level, or 'paper'")
    if isinstance(level, str) and level in BUILTIN_LEVELS:
        return load_level(BUILTIN_LEVELS[level]), level
    if not isinstance(level, (str, os.PathLike)):
        raise InputError(f"level: expected a path, a Level or 'paper', got {type(level).__name__}")
    from ..level import LevelError

    try:
        return load_level(level), os.fspath(level)
    except FileNotFoundError:
        raise InputError(f"level: no such level file {os.fspath(level)!r} (built-in: "
                         f"{', '.join(BUILTIN_LEVELS)})") from None
    except LevelError as e:
        e.file = os.fspath(level)
        raise


@dataclass(frozen=True)
class EnvOptions:
    """The environments' options (keyword arguments of ``parallel_env`` and ``gymnasium.make``).

    ``max_steps``: control steps per episode before truncation (default the level's ``run.steps``).
    ``k_obstacles``, ``k_robots``: neighbours in each observation. ``action``: ``"velocity"`` (the
    default) or ``"force"`` (:meth:`Core.command`). ``action_scale``: ``"normalized"`` (actions
    in [-1, 1]^2, times the top speed ``max_step / dt``, or times the force limit) or ``"world"``
    (units/s, or force units: mass x units/s^2). ``brake``: pass actions through the field's safety brake. ``rewards``: weights,
    merged over :data:`DEFAULT_REWARDS`. ``render_mode``: None or ``"rgb_array"``; ``render_scale``
    pixels per world unit.
    """

    max_steps: int | None = None
    k_obstacles: int = 4
    k_robots: int = 4
    action: str = "velocity"
    action_scale: str = "normalized"
    brake: bool = False
    rewards: dict = field(default_factory=dict)
    render_mode: str | None = None
    render_scale: float = 20.0

    def __post_init__(self):
        if self.max_steps is not None and (not isinstance(self.max_steps, (int, np.integer)) or self.max_steps < 1):
            raise InputError(f"max_steps: must be a whole number >= 1, got {self.max_steps!r}")
        for name in ("k_obstacles", "k_robots"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 0:
                raise InputError(f"{name}: must be a whole number >= 0, got {v!r}")
        if self.action not in ACTIONS:
            import difflib

            close = difflib.get_close_matches(str(self.action), ACTIONS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise InputError(f"action: must be one of {', '.join(ACTIONS)}, got {self.action!r}{hint}")
        if self.action_scale not in ACTION_SCALES:
            raise InputError(f"action_scale: must be one of {', '.join(ACTION_SCALES)}, got {self.action_scale!r}")
        unknown = set(self.rewards) - set(REWARD_KEYS)
        if unknown:
            import difflib

            k = sorted(unknown)[0]
            close = difflib.get_close_matches(k, REWARD_KEYS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else f" (keys: {', '.join(REWARD_KEYS)})"
            raise InputError(f"rewards.{k}: unknown reward{hint}")
        for k, v in self.rewards.items():
            if not isinstance(v, (int, float)) or not np.isfinite(v):
                raise InputError(f"rewards.{k}: must be a finite number, got {v!r}")
        if self.render_mode not in (None, "rgb_array"):
            raise InputError(f"render_mode: only 'rgb_array' (or None) is supported, got {self.render_mode!r}")
        if not (isinstance(self.render_scale, (int, float)) and 0 < self.render_scale <= 200):
            raise InputError(f"render_scale: must be in (0, 200], got {self.render_scale!r}")

    @property
    def weights(self) -> dict:
        return {**DEFAULT_REWARDS, **self.rewards}


class _Driven:
    """The simulation's controller in an environment: the actions drive, so it is never called."""

    def command(self, state):
        raise RuntimeError("this simulation is driven by the environment's actions")


class Core:
    """One environment's simulation, observations and rewards (shared by both environments)."""

    def __init__(self, level, options: EnvOptions):
        self.level, self.where = resolve_level(level)
        self.options = options
        lv = self.level
        self.n = len(lv.robots)
        self.robot_ids = tuple(r.id for r in lv.robots)
        self.max_speed = lv.controller.max_step / lv.run.dt
        self.force = options.action == "force"
        from ..physics import drive_force

        #: The largest force an action may ask for: the drive's limit (``physics.max_force``, or the
        #: smaller bound :func:`pfarena.physics.drive_force` puts on it).
        self.max_force = drive_force(lv)
        self.dv_per_force = lv.run.dt / lv.physics.robot_mass
        self.max_steps = options.max_steps or lv.run.steps
        self.k_obs, self.k_rob = options.k_obstacles, options.k_robots
        self.obs_dim = obs_size(self.k_obs, self.k_rob)
        self._low, self._high = self.obs_bounds()
        # the bounds row by row (clipping against them is the same clip, a little faster than broadcast)
        self._low_rows = np.broadcast_to(self._low, (self.n, self.obs_dim)).copy()
        self._high_rows = np.broadcast_to(self._high, (self.n, self.obs_dim)).copy()
        w = options.weights
        self.w_trip, self.w_contact, self.w_depleted = w["trip"], w["contact"], w["depleted"]
        self.w_energy, self.w_progress = w["energy"], w["progress"]
        self._no_contacts = np.zeros(self.n, dtype=np.int64)
        self._no_contacts.flags.writeable = False
        self.obstacles = None  # the level's obstacles for the observations (:meth:`observe`), built once
        self._obstacle_rows = None
        self._robot_rows = np.ones((self.n, ROBOT_FIELDS))  # scratch for :meth:`observe`
        self.sim = None
        self.renderer = None
        self.seed = None

    # -- episodes ----------------------------------------------------------------------------

    def reset(self, seed: int) -> np.ndarray:
        """A new episode: a fresh :class:`~pfarena.sim.Simulation` of the level with ``seed`` (its
        own pymunk space, contact book and metrics, so an episode is bit-identical to a fresh run;
        it costs about 2.5 control steps, docs/controllers.md). Returns the observations."""
        from ..sim import Simulation

        self.seed = int(seed)
        self.sim = Simulation(self.level, seed=self.seed, controller=_Driven(), brake=self.options.brake)
        m = self.sim._metrics
        self._trips = m.trips.copy()
        self._book = self.sim.contacts
        self._contacts = self._book.episodes_per_robot().copy()  # counted on from here (_new_contacts)
        self._counted = self._book.count
        self._battery = self.sim.battery.copy()
        self._depleted = self.sim.depleted.copy()
        self.state = self.sim.team_state()
        if self.obstacles is None:  # the same obstacles as the TeamState's, with the world as the points' region
            from ..sense import Obstacles

            st, lv = self.state, self.level
            self.obstacles = obs = Obstacles(st.obstacles, st.obstacle_radii, st.shaped_obstacles,
                                             bounds=(-1.0, -1.0, lv.width + 1.0, lv.height + 1.0))
            # circles only: each obstacle's observation fields (x, y, radius, present), to gather by index
            self._obstacle_rows = None if obs.shaped else \
                np.column_stack([obs.centres, obs.disc_radii, np.ones(len(obs))])
        self._dist = self._target_distance(self.state)
        self.snap = self.sim.snapshot()
        if self.options.render_mode == "rgb_array":
            from ..render.frames import FrameRenderer

            self.renderer = FrameRenderer(self.level, scale=self.options.render_scale)
            self.renderer.observe(self.snap)
        return self.observe(self.state)

    def command(self, action) -> np.ndarray:
        """Action ``(N, 2)`` -> the velocities (units/s) the simulation's drive servos toward.

        A velocity action is that velocity (the simulation bounds it to the top speed and refuses a
        NaN). A force action ``F`` (checked here the same way: a NaN, an infinity or a wrong shape
        is a :class:`~pfarena.controllers.base.CommandError` naming the robot; a longer ``F`` is
        scaled down to :attr:`max_force`, its direction kept) asks for the velocity change
        ``F dt / m``: the command is ``v + F dt / m``, so the drive delivers the impulse ``F dt``
        within the step (at up to its force limit, so sooner than a constant ``F`` would), a zero
        force lets the robot coast, and the top speed still bounds the result."""
        if not self.force:
            a = np.asarray(action, dtype=np.float64) if not isinstance(action, np.ndarray) else action
            if self.options.action_scale == "normalized":
                a = a * self.max_speed
            return a
        from ..controllers.base import check_command

        scale = self.max_force if self.options.action_scale == "normalized" else 1.0
        bound = 1.0 if self.options.action_scale == "normalized" else self.max_force
        f = check_command(action, self.n, bound, self.robot_ids, "action", quantity="force",
                          unit="normalized" if scale != 1.0 else "mass x units/s^2")
        return self.state.velocities + f * (scale * self.dv_per_force)

    def step(self, action):
        """Advance one control step; returns ``(obs (N, D), reward (N,), depleted (N,) bool, truncated)``."""
        sim = self.sim
        self.snap = sim.step(self.command(action))
        if self.renderer is not None:
            self.renderer.observe(self.snap)
        trips = sim._metrics.trips.copy()
        new_contacts = self._new_contacts()
        battery = sim.battery
        self.state = st = sim.team_state()  # with the next step's mode switches made (idempotent)
        reward = self.w_trip * (trips - self._trips) + self.w_contact * new_contacts
        depleted = sim.depleted.copy()
        if self.w_depleted:
            reward += self.w_depleted * (depleted & ~self._depleted)
        if self.w_energy:
            reward += self.w_energy * np.maximum(self._battery - battery, 0.0)
            self._battery = battery.copy()
        if self.w_progress:  # (the distances are only needed for this term)
            same = st.targets == self._targets  # (before _target_distance keeps this step's targets)
            dist = self._target_distance(st)
            reward += self.w_progress * np.where(same, self._dist - dist, 0.0)
            self._dist = dist
        self._trips, self._depleted = trips, depleted
        return self.observe(st), reward, depleted, sim.step_count >= self.max_steps

    def _new_contacts(self) -> np.ndarray:
        """Contact episodes each robot entered during the step, ``(N,)`` int64, added to the running
        count: the book's rows are only ever appended and never change their robots, so the new
        rows alone say it (the same counts as ``ContactBook.episodes_per_robot``, without a pass
        over every episode so far)."""
        book, start = self._book, self._counted
        end = book.count
        if end == start:
            return self._no_contacts
        rows = slice(start, end)
        b = book.column_at("b", rows)
        new = np.bincount(book.column_at("a", rows), minlength=self.n)
        new += np.bincount(b[book.column_at("kind", rows) == 0], minlength=self.n)  # robot-robot: both robots
        self._contacts += new
        self._counted = end
        return new

    def _target_distance(self, st: TeamState) -> np.ndarray:
        self._targets = st.targets.copy()
        d = st.target_positions - st.positions
        return np.hypot(d[:, 0], d[:, 1])

    # -- observations -------------------------------------------------------------------------

    def observe(self, st: TeamState) -> np.ndarray:
        """Every robot's observation, ``(N, obs_dim)`` float32 (module docstring)."""
        n = self.n
        out = np.zeros((n, self.obs_dim), dtype=np.float32)
        pos, vel = st.positions, st.velocities
        rows = self._robot_rows  # (N, 5): x, y, vx, vy, 1
        rows[:, 0:2] = pos
        rows[:, 2:4] = vel
        out[:, 0:4] = rows[:, 0:4]
        out[:, 4] = st.batteries / 100.0
        out[:, 5:7] = st.target_positions - pos
        out[:, 7] = st.busy
        out[:, 8] = st.to_charger
        col = OWN
        obstacles = self.obstacles
        if self.k_obs:
            k = self.k_obs
            if self._obstacle_rows is not None and len(obstacles) >= k:  # circles, k for every robot
                # each neighbour's row (x, y, radius, 1), then its x, y relative to the robot's
                block = self._obstacle_rows[nearest_obstacle_ids(pos, k, obstacles)]  # (N, k, 4)
                block[..., 0:2] -= pos[:, None, :]
                out[:, col:col + OBSTACLE_FIELDS * k] = block.reshape(n, OBSTACLE_FIELDS * k)
            else:
                idx, off, _ = nearest_obstacles(pos, k, obstacles)  # as st.nearest_obstacles(k)
                block = out[:, col:col + OBSTACLE_FIELDS * k].reshape(n, k, OBSTACLE_FIELDS)  # a view into out
                block[..., 0:2] = off
                radii = obstacles.disc_radii
                if len(radii):
                    have = idx >= 0
                    block[..., 2] = radii[idx] * have
                    block[..., 3] = have
            col += OBSTACLE_FIELDS * k
        if self.k_rob:
            k = self.k_rob
            if n > k:  # k other robots for each: their rows (x, y, vx, vy, 1) less the robot's own
                block = rows[nearest_ids(pos, k, exclude_self=True)]  # (N, k, 5), as st.nearest_robots(k)
                block[..., 0:4] -= rows[:, None, 0:4]
                out[:, col:col + ROBOT_FIELDS * k] = block.reshape(n, ROBOT_FIELDS * k)
            else:
                idx, off, _ = st.nearest_robots(k)
                block = out[:, col:col + ROBOT_FIELDS * k].reshape(n, k, ROBOT_FIELDS)
                block[..., 0:2] = off
                if n > 1:
                    have = idx >= 0
                    block[..., 2:4] = (vel[idx] - vel[:, None, :]) * have[..., None]
                    block[..., 4] = have
        np.clip(out, self._low_rows, self._high_rows, out=out)
        return out

    def obs_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Finite bounds of one robot's observation; :meth:`observe` clips into them (a robot pushed
        faster than VELOCITY_BOUND times the top speed reads as that speed)."""
        lv = self.level
        span = float(max(lv.width, lv.height))
        reach = 2.0 * float(np.hypot(lv.width, lv.height))
        v = VELOCITY_BOUND * self.max_speed
        r_obs = max([o.radius if o.shape == "circle" else 0.5 * o.thickness if o.shape == "segment" else 0.0
                     for o in lv.obstacles], default=0.0)
        low = np.full(self.obs_dim, -reach, dtype=np.float32)
        high = np.full(self.obs_dim, reach, dtype=np.float32)
        low[0:2], high[0:2] = -span, (lv.width + span, lv.height + span)
        low[2:4], high[2:4] = -v, v
        low[4:5], high[4:5] = 0.0, 1.0
        low[7:9], high[7:9] = 0.0, 1.0
        for j in range(self.k_obs):
            c = OWN + OBSTACLE_FIELDS * j
            low[c + 2], high[c + 2] = 0.0, r_obs
            low[c + 3], high[c + 3] = 0.0, 1.0
        for j in range(self.k_rob):
            c = OWN + OBSTACLE_FIELDS * self.k_obs + ROBOT_FIELDS * j
            low[c + 2:c + 4], high[c + 2:c + 4] = -2 * v, 2 * v
            low[c + 4], high[c + 4] = 0.0, 1.0
        return low, high

    def action_bound(self) -> float:
        if self.options.action_scale == "normalized":
            return 1.0
        return self.max_force if self.force else self.max_speed

    # -- info and rendering -------------------------------------------------------------------

    def infos(self, agents, rows=None) -> dict:
        """Each agent's info, keyed by ``agents`` (the robots of ``rows``, default every robot in
        order): its mode's name, battery (percent), trips and contacts so far."""
        names = self.state.modes.tolist()
        battery, trips, contacts = self.sim.battery.tolist(), self._trips.tolist(), self._contacts.tolist()
        if rows is not None:
            names, battery, trips, contacts = ([x[i] for i in rows] for x in (names, battery, trips, contacts))
        # trips and contacts as counted by the last reset or step (the metrics' own numbers)
        return {a: {"mode": MODES[m], "battery": b, "trips": t, "contacts": c} for a, m, b, t, c in
                zip(agents, names, battery, trips, contacts)}

    def team_info(self) -> dict:
        t = self.sim._metrics
        return {"step": self.sim.step_count, "trips": int(t.trips.sum()), "contacts": int(t.book.count),
                "depleted": int(np.count_nonzero(self.sim.depleted)), "events": len(self.snap.events)}

    def render(self):
        if self.renderer is None:
            return None
        img = self.renderer.render(self.snap)
        return np.asarray(img.convert("RGB"))
