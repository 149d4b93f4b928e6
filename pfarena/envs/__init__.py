"""Reinforcement-learning environments on pfarena levels (needs ``pip install 'pfarena[rl]'``).

* :func:`parallel_env` -- a PettingZoo ``ParallelEnv``, one agent per robot
  (:mod:`pfarena.envs.pettingzoo`);
* ``gymnasium.make("pfarena/Paper-v0")`` and ``gymnasium.make("pfarena/Level-v0", level=PATH)`` --
  a Gymnasium ``Env`` that controls the whole team (:mod:`pfarena.envs.gymnasium`), registered
  when this package is imported (and Gymnasium is installed).

Observations, actions, rewards, termination and seeding: docs/controllers.md.
"""

from __future__ import annotations

from .core import BUILTIN_LEVELS, DEFAULT_REWARDS, EnvOptions, extra_hint, obs_size  # noqa: F401 (re-exported)

ENV_IDS = ("pfarena/Paper-v0", "pfarena/Level-v0")


def parallel_env(level="paper", **options):
    """The PettingZoo environment: ``level`` a path, a Level or ``"paper"``; ``options`` as
    :class:`~pfarena.envs.core.EnvOptions` (and ``render_mode``)."""
    from .pettingzoo import PfarenaParallelEnv

    return PfarenaParallelEnv(level=level, **options)


def gym_env(level="paper", **options):
    """The Gymnasium environment, without ``gymnasium.make``'s wrappers."""
    from .gymnasium import PfarenaEnv

    return PfarenaEnv(level=level, **options)


def _register() -> None:
    try:
        import gymnasium
    except ImportError:
        return
    known = gymnasium.registry
    if "pfarena/Paper-v0" not in known:
        gymnasium.register("pfarena/Paper-v0", entry_point="pfarena.envs.gymnasium:PfarenaEnv",
                           kwargs={"level": "paper"})
    if "pfarena/Level-v0" not in known:
        gymnasium.register("pfarena/Level-v0", entry_point="pfarena.envs.gymnasium:PfarenaEnv",
                           kwargs={"level": None})


_register()
