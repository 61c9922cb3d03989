"""One OmniRobot episode as a gymnasium env (the Rust simulator through ``omnidrive_sim``)."""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import omnidrive_sim

#: Bound of every ground-truth entry (m): positions lie in the arena, [-0.85, 0.85]^2 plus
#: the reported position's centimetre noise, differences within twice that, so 2.5 m holds
#: every state with margin.
STATE_HIGH = 2.5

OBSERVATIONS = ("image", "state")


def observation_space(observation: str, size: int) -> spaces.Space:
    """The space of one observation of kind ``observation`` ("image" or "state")."""
    if observation == "image":
        return spaces.Box(0, 255, shape=(size, size, 3), dtype=np.uint8)
    if observation == "state":
        return spaces.Box(-STATE_HIGH, STATE_HIGH, shape=(omnidrive_sim.STATE_LEN,), dtype=np.float32)
    raise ValueError(f"observation={observation!r}: use one of {', '.join(OBSERVATIONS)}")


def sim_kwargs(
    task: str = "TR",
    size: int = 64,
    assets: Optional[str] = None,
    randomize: bool = False,
    short_episodes: bool = False,
    max_steps: int = 251,
) -> dict[str, Any]:
    """The simulator options both envs take, normalised for ``omnidrive_sim`` (an unknown
    option is a TypeError naming it)."""
    return {
        "task": str(task), "size": int(size), "assets": None if assets is None else str(assets),
        "randomize": bool(randomize), "short_episodes": bool(short_episodes), "max_steps": int(max_steps),
    }


class OmniRobotEnv(gym.Env):
    """DisCoRL's OmniRobot: 4 discrete moves of 0.1 m (0=+x, 1=-x, 2=+y, 3=-y) in
    robotics-rl-srl's arena (x, y in [-0.85, 0.85] m).

    ``observation``: "image" (the camera, uint8 ``size x size x 3``) or "state" (ground truth,
    float32, layout ``omnidrive_sim.STATE_LAYOUT`` = omnidrive-state-v1: robot x, y, object
    x, y, robot - object x, y — the input of the pipeline's ``onnx:`` teachers, so a policy
    trained on it plugs in there); ``info["state"]`` always holds the latter.

    Simulator options (:func:`sim_kwargs`): ``task`` TR (target reaching), TC (circling), TE
    (escape) or TE-late; ``size`` (64); ``assets``: a folder with
    robotics-rl-srl's arena images for the original look (default: the procedural look);
    ``randomize``: the bundled student's training randomisation; ``short_episodes``;
    ``max_steps`` (251, as the original). Episodes end by truncation after ``max_steps``, or
    are terminated by the task itself with ``short_episodes``.

    Seeding: ``reset(seed=s)`` seeds ``np_random``, from which every episode draws its
    simulator seed, so a seeded env repeats its episodes exactly.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, observation: str = "image", render_mode: Optional[str] = None, **options: Any) -> None:
        super().__init__()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: use None or 'rgb_array'")
        kwargs = sim_kwargs(**options)
        self.observation_space = observation_space(observation, kwargs["size"])
        self.action_space = spaces.Discrete(4)
        self.observation = observation
        self.render_mode = render_mode
        self.sim = omnidrive_sim.Env(**kwargs)
        self._image: Optional[np.ndarray] = None
        self.episode_seed: Optional[int] = None

    def _obs(self, image: np.ndarray, state: np.ndarray) -> np.ndarray:
        self._image = image
        return image if self.observation == "image" else state

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None):
        super().reset(seed=seed)
        self.episode_seed = int(self.np_random.integers(0, 2**63))
        image, state = self.sim.reset(self.episode_seed)
        return self._obs(image, state), {"state": state, "episode_seed": self.episode_seed}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not one of the 4 discrete actions (0=+x, 1=-x, 2=+y, 3=-y)")
        image, state, reward, terminated, truncated, bumped = self.sim.step(int(action))
        return self._obs(image, state), float(reward), terminated, truncated, {"state": state, "bumped": bumped}

    def render(self):
        if self.render_mode == "rgb_array":
            return self.sim.frame() if self._image is None else self._image
        return None
