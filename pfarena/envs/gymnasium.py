"""A Gymnasium ``Env`` that controls the whole team of a pfarena level.

``gymnasium.make("pfarena/Paper-v0")`` (after ``import pfarena.envs``) or
``gymnasium.make("pfarena/Level-v0", level=PATH)``. Spaces (``N`` robots, ``D`` =
:func:`pfarena.envs.core.obs_size`):

* observation: ``Box((N, D), float32)``, one row per robot in level order (:mod:`pfarena.envs.core`);
* action: ``Box((N, 2), float64)``, a velocity per robot: in ``[-1, 1]`` times the top speed
  (``action_scale="normalized"``, the default) or in units/s (``"world"``). The simulation bounds
  each robot's speed to the top speed (a faster action keeps its direction) and refuses a NaN or
  infinite action with :class:`pfarena.controllers.base.CommandError`. With ``action="force"``
  it is a force per robot instead, in ``[-1, 1]`` times the drive's force limit
  (``physics.max_force``) or in force units (``"world"``), bounded and checked the same way
  (:meth:`pfarena.envs.core.Core.command`).

Reward: the team's sum of the per-robot rewards (docs/controllers.md). ``terminated`` once every
robot is depleted; ``truncated`` after ``max_steps`` control steps. Seeding follows Gymnasium:
``reset(seed=s)`` runs the simulation with seed ``s``; ``reset()`` draws the next seed from the
environment's ``np_random``.
"""

from __future__ import annotations

import numpy as np

from .core import Core, EnvOptions, extra_hint

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover - the [rl] extra is in the test extra
    raise ImportError(extra_hint("gymnasium")) from e


class PfarenaEnv(gym.Env):
    """The whole team as one agent. ``level``: a level file path, a Level, or ``"paper"``; the
    other keyword arguments are :class:`~pfarena.envs.core.EnvOptions`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, level="paper", render_mode: str | None = None, **options):
        self.core = Core(level, EnvOptions(render_mode=render_mode, **options))
        self.render_mode = render_mode
        c = self.core
        self.metadata = {**self.metadata, "render_fps": round(1.0 / c.level.run.dt, 6)}
        low, high = c.obs_bounds()
        self.observation_space = spaces.Box(np.broadcast_to(low, (c.n, c.obs_dim)),
                                            np.broadcast_to(high, (c.n, c.obs_dim)), dtype=np.float32)
        b = c.action_bound()
        self.action_space = spaces.Box(-b, b, shape=(c.n, 2), dtype=np.float64)

    @property
    def level(self):
        return self.core.level

    def team_state(self):
        """The simulation's :class:`~pfarena.controllers.base.TeamState` now (for controllers such
        as :class:`pfarena.controllers.FieldController`, which need more than the observation)."""
        return self.core.state

    @property
    def simulation(self):
        return self.core.sim

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        sim_seed = seed if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        obs = self.core.reset(sim_seed)
        return obs, {**self.core.team_info(), "seed": self.core.seed}

    def step(self, action):
        obs, reward, depleted, truncated = self.core.step(action)
        terminated = bool(depleted.all())
        return obs, float(reward.sum()), terminated, bool(truncated) and not terminated, self.core.team_info()

    def render(self):
        return self.core.render()

    def metrics(self) -> dict:
        """The run's metrics so far, exactly as ``pfarena play --metrics`` writes them."""
        return self.core.sim.metrics()
