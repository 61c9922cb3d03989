"""The Rust simulator from Python: gymnasium's env checker, seeded determinism, the vector
env against N single envs, same-step autoreset, typed errors.

Needs the ``omnidrive_sim`` extension (scripts/setup-python builds it from sim-python/).
"""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import omnidrive_sim
import omnidrive.sim
from omnidrive.sim import ENV_ID, OmniRobotEnv, OmniRobotVectorEnv


@pytest.mark.parametrize("observation", ["image", "state"])
@pytest.mark.parametrize("task", ["TR", "TC", "TE"])
def test_passes_gymnasiums_env_checker_in_full(task, observation):
    # made by id so that the checker also tests the other render modes through the spec
    env = gym.make(ENV_ID, task=task, size=32, observation=observation, randomize=True, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=False)
    assert [str(w.message) for w in caught] == []


def test_registered_and_made_by_id():
    env = gym.make(ENV_ID, task="TE", size=48)
    obs, info = env.reset(seed=3)
    assert obs.shape == (48, 48, 3) and obs.dtype == np.uint8
    assert info["state"].shape == (6,) and info["state"].dtype == np.float32
    assert omnidrive_sim.STATE_LAYOUT == "omnidrive-state-v1" and len(omnidrive_sim.STATE_FIELDS) == 6
    assert env.unwrapped.sim.task == "TE" and env.unwrapped.sim.look == "procedural"


def rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    frames, rewards, states = [obs.copy()], [], [info["state"].copy()]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        frames.append(obs.copy())
        rewards.append(r)
        states.append(info["state"].copy())
        if term or trunc:
            break
    return np.stack(frames), np.array(rewards), np.stack(states)


def test_seeded_episodes_repeat_bit_for_bit_and_seeds_differ():
    actions = np.random.default_rng(0).integers(0, 4, 60)
    a = OmniRobotEnv(task="TE", size=32, randomize=True)
    b = OmniRobotEnv(task="TE", size=32, randomize=True)
    first = rollout(a, 7, actions)
    rollout(a, 8, actions)
    for x, y in zip(first, rollout(b, 7, actions)):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(first, rollout(a, 7, actions)):
        np.testing.assert_array_equal(x, y)
    other = rollout(b, 9, actions)
    assert not np.array_equal(first[0], other[0])
    assert not np.array_equal(first[2], other[2])


def test_truncates_after_251_steps_and_rewards_follow_the_task():
    env = OmniRobotEnv(task="TC", size=16, observation="state")
    obs, _ = env.reset(seed=1)
    steps, total, bumps = 0, 0.0, 0
    while True:
        obs, r, term, trunc, info = env.step(steps % 4)
        steps += 1
        total += r
        bumps += info["bumped"]
        assert not term
        if trunc:
            break
    assert steps == 251 and env.sim.steps == 251
    # TC: 10*(1-(|p|-0.6125)^2) per step near the circle, -100 per bump: a bounded sum
    assert -100 * bumps - 1.0 <= total <= 10 * 251
    with pytest.raises(omnidrive_sim.SimulatorError, match="call reset"):
        env.sim.step(0)


def test_short_episodes_terminate_tc_after_76_steps():
    env = OmniRobotEnv(task="TC", size=16, short_episodes=True)
    env.reset(seed=2)
    for i in range(76):
        _, _, term, trunc, _ = env.step(i % 4)
    assert term and not trunc


def test_vector_env_equals_single_envs_with_its_seed_sequence_and_autoresets_same_step():
    n, s, base = 3, 24, 1234
    envs = gym.make_vec(ENV_ID, num_envs=n, task="TR", size=s, randomize=True)
    assert isinstance(envs.unwrapped, OmniRobotVectorEnv)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs, info = envs.reset(seed=base)
    assert obs.shape == (n, s, s, 3)
    singles = [omnidrive_sim.Env(task="TR", size=s, randomize=True) for _ in range(n)]
    for i, e in enumerate(singles):
        o, st = e.reset(omnidrive_sim.episode_seed(base, i))
        np.testing.assert_array_equal(obs[i], o)
        np.testing.assert_array_equal(info["state"][i], st)
    rng = np.random.default_rng(5)
    ended = 0
    for t in range(260):
        acts = rng.integers(0, 4, n)
        obs, rew, term, trunc, info = envs.step(acts)
        for i, e in enumerate(singles):
            o, st, r, te, tr, _ = e.step(int(acts[i]))
            assert rew[i] == r and term[i] == te and trunc[i] == tr
            if te or tr:
                ended += 1
                assert info["_final_obs"][i]
                np.testing.assert_array_equal(info["final_obs"][i], o)
                np.testing.assert_array_equal(info["final_info"]["state"][i], st)
                o, st = e.reset(omnidrive_sim.episode_seed(base, i + n))
            np.testing.assert_array_equal(obs[i], o)
            np.testing.assert_array_equal(info["state"][i], st)
        if t == 250:
            assert trunc.all(), "every sub-env truncates at step 251"
    assert ended == n
    assert envs.unwrapped.sim.episode_seed_of(2) == omnidrive_sim.episode_seed(base, 2 + n)


def test_vector_env_copies_by_default_and_shares_buffers_when_asked():
    copying = OmniRobotVectorEnv(num_envs=2, size=16)
    a, _ = copying.reset(seed=1)
    b, _, _, _, _ = copying.step([0, 1])
    assert not np.shares_memory(a, b)
    sharing = OmniRobotVectorEnv(num_envs=2, size=16, copy=False)
    a, _ = sharing.reset(seed=1)
    b, _, _, _, _ = sharing.step([0, 1])
    assert np.shares_memory(a, b)


def test_bad_input_is_a_typed_error_that_says_what_to_do():
    with pytest.raises(omnidrive_sim.SimulatorError, match="unknown task `TX`"):
        omnidrive_sim.Env(task="TX")
    with pytest.raises(omnidrive_sim.SimulatorError, match="out of range"):
        omnidrive_sim.Env(size=4)
    with pytest.raises(omnidrive_sim.SimulatorError, match="back_ground.jpg"):
        omnidrive_sim.Env(assets="/nonexistent")
    e = omnidrive_sim.Env(size=16)
    e.reset(0)
    with pytest.raises(omnidrive_sim.SimulatorError, match="not one of the 4 discrete actions"):
        e.step(4)
    with pytest.raises(ValueError, match="not one of the 4 discrete actions"):
        env = OmniRobotEnv(size=16)
        env.reset(seed=0)
        env.step(7)
    with pytest.raises(ValueError, match="observation='pixels'"):
        OmniRobotEnv(observation="pixels")
    v = omnidrive_sim.VecEnv(2, size=16)
    with pytest.raises(omnidrive_sim.SimulatorError, match="holds 768 values, expected 1536"):
        v.reset_into(0, np.zeros((1, 16, 16, 3), np.uint8), np.zeros((2, 6), np.float32))
    bufs = [np.zeros((2, 16, 16, 3), np.uint8), np.zeros((2, 6), np.float32), np.zeros(2), np.zeros(2, np.uint8),
            np.zeros(2, np.uint8), np.zeros((2, 16, 16, 3), np.uint8), np.zeros((2, 6), np.float32)]
    v.reset_into(0, bufs[0], bufs[1])
    before = bufs[1].copy()
    with pytest.raises(omnidrive_sim.SimulatorError, match="action 9 is not one of the 4"):
        v.step_into(np.array([0, 9]), *bufs)
    np.testing.assert_array_equal(bufs[1], before)  # a bad action in the batch moves no env
    v.step_into(np.array([0, 1]), *bufs)
    assert np.abs(bufs[1][:, 0] - before[:, 0]).max() > 0.05  # the +x / -x moves happened
    with pytest.raises(omnidrive_sim.SimulatorError, match="num_envs = 0"):
        omnidrive_sim.VecEnv(0)
    with pytest.raises(TypeError):
        v.reset_into(0, np.zeros((2, 16, 16, 3), np.float32), np.zeros((2, 6), np.float32))
