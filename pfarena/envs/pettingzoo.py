"""A PettingZoo ``ParallelEnv`` with one agent per robot of a pfarena level.

``pfarena.envs.parallel_env(level=PATH_OR_LEVEL, **options)``. Agents are the robot ids, in
level order. Per agent: observation ``Box((D,), float32)`` (:mod:`pfarena.envs.core`); action
``Box((2,), float64)``, the robot's velocity, or with ``action="force"`` its force (normalized or
in world units, as in :mod:`pfarena.envs.gymnasium`); reward the robot's own (docs/controllers.md).
A robot whose battery runs flat is terminated and leaves ``agents``; every robot is truncated
after ``max_steps`` steps. A live agent missing from the actions gets a zero action for the
step: it stands still (velocity) or coasts (force).
"""

from __future__ import annotations

import functools

import numpy as np

from .core import Core, EnvOptions, extra_hint

try:
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as e:  # pragma: no cover - the [rl] extra is in the test extra
    raise ImportError(extra_hint("pettingzoo")) from e


class PfarenaParallelEnv(ParallelEnv):
    """Each robot an agent. ``level``: a level file path, a Level, or ``"paper"``; the other
    keyword arguments are :class:`~pfarena.envs.core.EnvOptions`."""

    metadata = {"render_modes": ["rgb_array"], "name": "pfarena_v0", "render_fps": 10}

    def __init__(self, level="paper", render_mode: str | None = None, **options):
        self.core = c = Core(level, EnvOptions(render_mode=render_mode, **options))
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / c.level.run.dt, 6)}
        self.possible_agents = list(c.robot_ids)
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        low, high = c.obs_bounds()
        b = c.action_bound()
        self._obs_spaces = {a: spaces.Box(low, high, dtype=np.float32) for a in self.possible_agents}
        self._act_spaces = {a: spaces.Box(-b, b, shape=(2,), dtype=np.float64) for a in self.possible_agents}
        self._rng = None

    @functools.lru_cache(maxsize=None)  # noqa: B019 - the same space object per agent, as PettingZoo asks
    def observation_space(self, agent):
        return self._obs_spaces[agent]

    @functools.lru_cache(maxsize=None)  # noqa: B019
    def action_space(self, agent):
        return self._act_spaces[agent]

    @property
    def level(self):
        return self.core.level

    def team_state(self):
        """The simulation's :class:`~pfarena.controllers.base.TeamState` now."""
        return self.core.state

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            sim_seed = int(seed)
        else:
            if self._rng is None:
                self._rng = np.random.default_rng()
            sim_seed = int(self._rng.integers(0, 2**31 - 1))
        obs = self.core.reset(sim_seed)
        self.agents = list(self.possible_agents)
        self._zero = np.zeros((self.core.n, 2))
        return dict(zip(self.agents, obs)), self.core.infos(self.agents)

    def step(self, actions: dict):
        c = self.core
        cmd = None
        if len(actions) == c.n and list(actions) == self.possible_agents:  # the usual case: every agent, in order
            try:  # every action at once when they stack into (N, 2)
                cmd = np.asarray(list(actions.values()), dtype=np.float64)
            except (TypeError, ValueError):
                cmd = None
            if cmd is not None and cmd.shape != (c.n, 2):
                cmd = None
        if cmd is None:
            cmd = self._command(actions)
        obs, reward, depleted, truncated = c.step(cmd)
        live = self.agents
        rew, dep = reward.tolist(), depleted.tolist()
        if len(live) == c.n:  # every agent still live, in robot order: rows 0 .. N-1 (the usual case)
            o, r, term, info = dict(zip(live, obs)), dict(zip(live, rew)), dict(zip(live, dep)), c.infos(live)
        else:
            rows = [self._index[a] for a in live]
            o = {a: obs[i] for a, i in zip(live, rows)}
            r = {a: rew[i] for a, i in zip(live, rows)}
            dep = [dep[i] for i in rows]
            term = dict(zip(live, dep))
            info = c.infos(live, rows)
        if truncated:  # every agent leaves: the depleted ones terminated, the others truncated
            trunc = {a: not d for a, d in zip(live, dep)}
            self.agents = []
        else:
            trunc = dict.fromkeys(live, False)
            self.agents = [a for a, d in zip(live, dep) if not d] if True in dep else list(live)
        return o, r, term, trunc, info

    def _command(self, actions: dict) -> np.ndarray:
        """The ``(N, 2)`` actions of any subset of the agents, in any order; a zero action for
        every agent left out. An unknown agent is a KeyError naming it."""
        cmd = self._zero.copy()
        index = self._index
        rows = []
        for agent in actions:  # one entry per agent: PettingZoo's dict API
            i = index.get(agent)
            if i is None:
                raise KeyError(f"actions: no agent {agent!r} in this environment")
            rows.append(i)
        try:  # every action at once when they stack into (K, 2)
            stacked = np.asarray(list(actions.values()), dtype=np.float64)
        except (TypeError, ValueError):
            stacked = None
        if stacked is not None and stacked.shape == (len(rows), 2):
            cmd[rows] = stacked
        else:  # something odd in one of them: one at a time, so numpy names the bad one
            for i, a in zip(rows, actions.values()):
                cmd[i] = a
        return cmd

    def render(self):
        return self.core.render()

    def state(self) -> np.ndarray:
        """Every robot's observation, stacked: ``(N, D)`` float32."""
        return c.observe(c.state) if (c := self.core).sim is not None else np.zeros((c.n, c.obs_dim), np.float32)

    def close(self):
        pass

    def metrics(self) -> dict:
        """The run's metrics so far, exactly as ``pfarena play --metrics`` writes them."""
        return self.core.sim.metrics()
