"""pfarena.envs: the libraries' own checkers, seeding, rewards, rendering, and the field through the env."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium", reason="the test extra installs pfarena[rl]")
pytest.importorskip("pettingzoo", reason="the test extra installs pfarena[rl]")

import pfarena.envs as E  # noqa: E402
from pfarena.controllers import CommandError, FieldController  # noqa: E402

LEVELS = Path(__file__).resolve().parent.parent / "levels"

PAPER = str(LEVELS / "paper.json")


def test_gymnasium_check_env_passes_without_warnings():
    from gymnasium.utils.env_checker import check_env

    for env in (gymnasium.make("pfarena/Paper-v0", max_steps=100), gymnasium.make("pfarena/Level-v0", level=PAPER,
                                                                                  action_scale="world")):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env.unwrapped)
        env.close()


def test_pettingzoo_parallel_api_test_passes_without_warnings():
    from pettingzoo.test import parallel_api_test

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(E.parallel_env(level=PAPER, max_steps=150), num_cycles=200)


def test_pettingzoo_api_test_with_agents_that_run_flat(make_level):
    """Robots that deplete are terminated and leave ``agents``; the checker follows them out."""
    from pettingzoo.test import parallel_api_test

    robots = [{"id": f"r{k}", "x": 4.0 + 2 * k, "y": 10.0, "radius": 0.2, "battery": 1.0 + k} for k in range(3)]
    lv = make_level({"battery.drain_per_second": 5.0}, robots=robots)
    env = E.parallel_env(level=lv, max_steps=200)
    obs, _ = env.reset(seed=0)
    gone = []
    while env.agents:
        before = list(env.agents)
        _, _, term, trunc, _ = env.step({a: np.zeros(2) for a in env.agents})
        gone += [a for a in before if a not in env.agents]
        assert all(term[a] for a in before if a not in env.agents)
    assert gone == ["r0", "r1", "r2"] and env.core.sim.step_count < 200
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(E.parallel_env(level=lv, max_steps=200), num_cycles=250)


def rollout(make, seed, steps=60):
    env = make()
    out = []
    obs, info = env.reset(seed=seed)
    space = env.action_space if not hasattr(env, "possible_agents") else None
    rng = np.random.default_rng(seed)
    out.append(obs if space else np.stack(list(obs.values())))
    for _ in range(steps):
        if space is not None:
            a = rng.uniform(-1, 1, space.shape)
            obs, r, term, trunc, _ = env.step(a)
            out += [obs, np.array([r])]
        else:
            obs, r, term, trunc, _ = env.step({ag: rng.uniform(-1, 1, 2) for ag in env.agents})
            out += [np.stack(list(obs.values())), np.array(list(r.values()))]
    return out


@pytest.mark.parametrize("env_id", [k for k in gymnasium.registry if k.startswith("pfarena/")] + ["parallel"])
def test_every_registered_env_twice_on_the_same_seed_is_identical(env_id):
    """Gymnasium's habit: every registered env, twice on one seed, gives the same run."""
    if env_id == "parallel":
        def make():
            return E.parallel_env(level=PAPER, k_robots=2)
    else:
        def make():
            return gymnasium.make(env_id, **({"level": PAPER} if env_id == "pfarena/Level-v0" else {}))
    a, b = rollout(make, 11), rollout(make, 11)
    assert len(a) == len(b) and all(x.tobytes() == y.tobytes() for x, y in zip(a, b))
    c = rollout(make, 12)
    assert any(x.tobytes() != y.tobytes() for x, y in zip(a, c))  # random actions differ with the seed


def test_ids_are_registered_and_level_v0_needs_a_level():
    assert set(E.ENV_IDS) <= set(gymnasium.registry)
    with pytest.raises(ValueError, match="level: give a level file path"):
        gymnasium.make("pfarena/Level-v0")
    with pytest.raises(ValueError, match="no such level file"):
        gymnasium.make("pfarena/Level-v0", level="nope.json")
    with pytest.raises(ValueError, match=r"rewards.trips: unknown reward \(did you mean 'trip'\?\)"):
        E.parallel_env(level=PAPER, rewards={"trips": 1.0})
    with pytest.raises(ValueError, match="action_scale"):
        E.gym_env(action_scale="force")


def test_seeding_follows_gymnasium():
    env = E.gym_env(max_steps=50)
    o1, i1 = env.reset(seed=5)
    o2, i2 = env.reset(seed=5)
    assert i1["seed"] == i2["seed"] == 5 and o1.tobytes() == o2.tobytes()
    s1 = env.reset()[1]["seed"]
    s2 = env.reset()[1]["seed"]
    assert s1 != s2  # unseeded resets continue the environment's generator ...
    env.reset(seed=5)
    assert env.reset()[1]["seed"] == s1  # ... which reset(seed=...) restarts


def test_observations_hold_own_state_target_and_neighbours():
    env = E.gym_env(k_obstacles=3, k_robots=2)
    obs, _ = env.reset(seed=0)
    st = env.team_state()
    assert obs.shape == (5, E.obs_size(3, 2)) and obs.dtype == np.float32
    assert np.allclose(obs[:, 0:2], st.positions) and np.allclose(obs[:, 4], st.batteries / 100)
    assert np.allclose(obs[:, 5:7], st.target_positions - st.positions, atol=1e-5)
    idx, off, dist = st.nearest_obstacles(3)
    o = obs[:, 9:21].reshape(5, 3, 4)
    assert np.allclose(o[..., :2], off, atol=1e-5) and np.allclose(o[..., 2], st.obstacle_disc_radii[idx])
    assert (o[..., 3] == 1).all()
    r = obs[:, 21:].reshape(5, 2, 5)
    assert np.allclose(r[..., :2], st.nearest_robots(2)[1], atol=1e-5) and (r[..., 4] == 1).all()
    assert env.observation_space.contains(obs)


def reference_observation(st, k_obs, k_rob, low, high):
    """The observation as docs/controllers.md defines it, from the TeamState's own neighbour
    queries, written the plain way (float64 arithmetic, one cast to float32, one clip)."""
    n = st.n
    out = np.zeros((n, E.obs_size(k_obs, k_rob)), dtype=np.float32)
    out[:, 0:2], out[:, 2:4], out[:, 4] = st.positions, st.velocities, st.batteries / 100.0
    out[:, 5:7], out[:, 7], out[:, 8] = st.target_positions - st.positions, st.busy, st.to_charger
    if k_obs:
        idx, off, _ = st.nearest_obstacles(k_obs)
        block = out[:, 9:9 + 4 * k_obs].reshape(n, k_obs, 4)
        block[..., 0:2] = off
        if len(st.obstacle_disc_radii):
            block[..., 2], block[..., 3] = st.obstacle_disc_radii[idx] * (idx >= 0), idx >= 0
    if k_rob:
        idx, off, _ = st.nearest_robots(k_rob)
        block = out[:, 9 + 4 * k_obs:].reshape(n, k_rob, 5)
        block[..., 0:2] = off
        if n > 1:
            have = idx >= 0
            block[..., 2:4] = (st.velocities[idx] - st.velocities[:, None, :]) * have[..., None]
            block[..., 4] = have
    return np.clip(out, low, high)


@pytest.mark.parametrize("scene, k_obs, k_rob", [("random", 4, 4), ("random", 7, 2), ("shaped", 5, 3),
                                                  ("paper", 9, 6)])
def test_observations_are_their_definition_bit_for_bit_along_a_run(make_level, scene, k_obs, k_rob):
    """The environment builds its observations by faster routes (a candidate grid over the
    obstacles, neighbours' rows gathered by index); every number must still be the definition's."""
    from pfarena.generate import random_level

    if scene == "random":
        lv = random_level(60, 30, 1)
    elif scene == "shaped":
        lv = make_level(obstacles=[{"id": "w", "shape": "segment", "points": [[2, 12], [18, 12]], "thickness": 0.4},
                                   {"id": "p", "shape": "polygon", "points": [[12, 3], [15, 3], [15, 6], [12, 6]]},
                                   {"id": "o", "x": 6.0, "y": 5.0, "radius": 1.0}])
    else:
        lv = PAPER
    env = E.gym_env(level=lv, k_obstacles=k_obs, k_robots=k_rob)
    obs, _ = env.reset(seed=3)
    low, high = env.core.obs_bounds()
    rng = np.random.default_rng(3)
    for _ in range(25):
        assert obs.tobytes() == reference_observation(env.team_state(), k_obs, k_rob, low, high).tobytes()
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape))


def test_rewards_count_trips_contacts_and_energy(make_level):
    """A robot driven at its goal then home earns the trip; one driven into a wall pays for the contact."""
    lv = make_level({"controller.safety": "none"}, chargers=[],
                    robots=[{"id": "r1", "x": 5.0, "y": 10.0, "radius": 0.2, "battery": 100},
                            {"id": "r2", "x": 10.0, "y": 18.0, "radius": 0.2, "battery": 100}])
    env = E.parallel_env(level=lv, rewards={"energy": -1.0}, max_steps=400)
    env.reset(seed=0)
    total = {"r1": 0.0, "r2": 0.0}
    for _ in range(400):
        st = env.team_state()
        to = st.target_positions[0] - st.positions[0]
        a1 = to / max(np.hypot(*to), 1e-9)
        _, r, term, trunc, info = env.step({"r1": a1, "r2": np.array([0.0, 1.0])})
        for k in r:
            total[k] += r[k]
        if not env.agents:
            break
    m = env.metrics()["robots"]
    assert m["r1"]["trips"] >= 1 and m["r2"]["contacts"]["wall"] >= 1
    drained = {k: 100.0 - env.core.sim.battery[i] for i, k in enumerate(("r1", "r2"))}
    assert total["r1"] == pytest.approx(m["r1"]["trips"] * 1.0 - 0.1 * sum(m["r1"]["contacts"].values())
                                        - drained["r1"], abs=1e-6)
    assert total["r2"] == pytest.approx(-0.1 * sum(m["r2"]["contacts"].values()) - drained["r2"], abs=1e-6)


def test_progress_pays_distance_gained_and_nothing_when_the_target_changes(make_level):
    """The progress term: the distance gained toward an unchanged target; the step in which a
    robot's target changes (it arrived and turned) earns nothing for progress."""
    lv = make_level({"controller.safety": "none"}, chargers=[],
                    robots=[{"id": "r1", "x": 5.0, "y": 10.0, "radius": 0.2, "battery": 100}])
    env = E.parallel_env(level=lv, rewards={"trip": 0.0, "contact": 0.0, "energy": 0.0, "depleted": 0.0,
                                            "progress": 1.0}, max_steps=400)
    env.reset(seed=0)
    switched = 0
    for _ in range(400):
        st = env.team_state()
        before_t, before_d = int(st.targets[0]), float(np.hypot(*(st.target_positions[0] - st.positions[0])))
        to = st.target_positions[0] - st.positions[0]
        _, r, _, _, _ = env.step({"r1": to / max(np.hypot(*to), 1e-9)})
        st = env.team_state()
        after_d = float(np.hypot(*(st.target_positions[0] - st.positions[0])))
        if int(st.targets[0]) != before_t:
            switched += 1
            assert r["r1"] == 0.0
        else:
            assert r["r1"] == pytest.approx(before_d - after_d, abs=1e-9)
        if not env.agents:
            break
    assert switched >= 2  # at the goal, then at home


def test_a_nan_action_is_a_clear_error():
    env = E.gym_env()
    env.reset(seed=0)
    a = np.zeros((5, 2))
    a[2, 1] = np.nan
    with pytest.raises(CommandError, match="robot 'r3' has a non-finite velocity"):
        env.step(a)


def test_rgb_array_goes_through_the_frame_renderer():
    env = E.gym_env(render_mode="rgb_array", render_scale=10)
    env.reset(seed=0)
    first = env.render()
    for _ in range(20):
        env.step(np.ones((5, 2)))
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and img.shape[1] == 200
    assert (img != first).any()
    assert E.gym_env().render() is None


def test_the_field_through_the_env_gives_play_metrics_exactly(tmp_path):
    from pfarena.cli import main

    assert main(["play", PAPER, "--steps", "3000", "--metrics", str(tmp_path / "m.json")]) == 0
    play = json.loads((tmp_path / "m.json").read_text())
    env = gymnasium.make("pfarena/Paper-v0", action_scale="world")
    env.reset(seed=0)
    u = env.unwrapped
    field = FieldController(u.level, np.random.default_rng(0))
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(field.command(u.team_state()))
        done = term or trunc
    m = u.metrics()
    assert m["steps"] == 3000 and m["totals"]["trips"] > 0
    assert m == {k: v for k, v in play.items() if k not in ("frames", "every", "seed", "level")}


def test_the_packaged_paper_level_is_levels_paper_json():
    from pfarena.envs.core import BUILTIN_LEVELS

    assert BUILTIN_LEVELS["paper"].read_bytes() == (LEVELS / "paper.json").read_bytes()


def test_a_missing_library_names_the_extra():
    code = ("import sys; sys.modules['pettingzoo'] = None; import pfarena.envs as E\n"
            "try:\n    E.parallel_env()\nexcept ImportError as e:\n    print(e)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "pip install 'pfarena[rl]'" in out.stdout, out.stderr


def test_force_actions_pass_the_libraries_checkers():
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for scale in ("normalized", "world"):
            env = gymnasium.make("pfarena/Paper-v0", max_steps=100, action="force", action_scale=scale)
            check_env(env.unwrapped)
            env.close()
        parallel_api_test(E.parallel_env(level=PAPER, max_steps=150, action="force"), num_cycles=200)


def test_a_force_action_changes_velocity_by_f_dt_over_m_and_is_bounded(make_level):
    """A free robot at rest pushed with F for one step moves off at F dt / m; a zero force lets it
    coast; a force beyond the limit is cut to it; the top speed still bounds the velocity."""
    lv = make_level({"physics.max_force": 2.0, "physics.robot_mass": 4.0, "controller.safety": "none",
                     "controller.max_step": 0.2}, chargers=[])
    env = E.gym_env(level=lv, action="force", action_scale="world", k_obstacles=0, k_robots=0)
    env.reset(seed=0)
    assert env.action_space.high.max() == 2.0 == env.core.max_force
    dt = lv.run.dt
    env.step(np.array([[1.0, 0.0]]))
    v = env.team_state().velocities[0]
    assert v == pytest.approx([1.0 * dt / 4.0, 0.0], abs=1e-12)
    env.step(np.zeros((1, 2)))  # coasts
    assert env.team_state().velocities[0] == pytest.approx(v, abs=1e-12)
    env.step(np.array([[0.0, 30.0]]))  # cut to |F| = 2
    assert env.team_state().velocities[0] == pytest.approx(v + [0.0, 2.0 * dt / 4.0], abs=1e-12)
    for _ in range(40):  # pushed on and on: the top speed max_step / dt = 2 units/s holds
        env.step(np.array([[2.0, 0.0]]))
    assert np.hypot(*env.team_state().velocities[0]) == pytest.approx(0.2 / dt, rel=1e-9)


def test_a_nan_force_is_a_clear_error_before_anything_moves():
    env = E.gym_env(action="force")
    env.reset(seed=0)
    before = env.team_state().positions.copy()
    a = np.zeros((5, 2))
    a[1, 0] = np.inf
    with pytest.raises(CommandError, match="action: robot 'r2' has a non-finite force"):
        env.step(a)
    with pytest.raises(CommandError, match=r"expected shape \(5, 2\) \(a force per robot"):
        env.step(np.zeros((5, 3)))
    assert (env.team_state().positions == before).all() and env.simulation.step_count == 0
    from pfarena.errors import InputError

    with pytest.raises(InputError, match="action: must be one of velocity, force, got 'forse' .did you mean 'force'"):
        E.gym_env(action="forse")
