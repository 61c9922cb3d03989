"""omnidrive.sim: the Rust OmniRobot simulator as gymnasium environments.

The simulator itself is the ``omnidrive_sim`` extension (crate ``sim-python/``, built by
maturin; ``scripts/setup-python`` installs it): the same tasks, looks, training
randomisation, renderer and reward code as ``omnidrive sim dataset`` and ``omnidrive eval``.

    import gymnasium as gym
    import omnidrive.sim  # registers omnidrive/OmniRobot-v0

    env = gym.make("omnidrive/OmniRobot-v0", task="TE", size=64, randomize=True)
    obs, info = env.reset(seed=1)          # obs: uint8 64x64x3, info["state"]: omnidrive-state-v1
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    envs = gym.make_vec("omnidrive/OmniRobot-v0", num_envs=16, task="TR")  # stepped in Rust

See ``docs/pipeline/python-sim.md``.
"""

import gymnasium as gym

from .env import OmniRobotEnv, STATE_HIGH
from .vector import OmniRobotVectorEnv

ENV_ID = "omnidrive/OmniRobot-v0"

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="omnidrive.sim.env:OmniRobotEnv",
        vector_entry_point="omnidrive.sim.vector:OmniRobotVectorEnv",
    )

__all__ = ["ENV_ID", "OmniRobotEnv", "OmniRobotVectorEnv", "STATE_HIGH"]
