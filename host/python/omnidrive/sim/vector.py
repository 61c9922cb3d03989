"""N OmniRobot envs stepped together in Rust: one call per step for all of them."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

import omnidrive_sim

from .env import observation_space, sim_kwargs


class OmniRobotVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~omnidrive.sim.env.OmniRobotEnv` in one Rust object.

    ``observation`` and the simulator options as the single env (:func:`~.env.sim_kwargs`). Autoreset is gymnasium's *same-step* mode: a
    sub-env whose episode ends returns the first observation of its next episode, and
    ``info["final_obs"]`` / ``info["final_info"]["state"]`` hold the last one (rows flagged
    by ``info["_final_obs"]``). ``info["state"]`` is the ground truth of every row.
    ``copy=True`` (gymnasium's default) returns fresh arrays; ``copy=False`` returns the
    buffers the Rust side writes into, valid until the next call (no copy per step).

    Seeding: ``reset(seed=s)`` makes episode k of sub-env i use simulator seed
    ``omnidrive_sim.episode_seed(s, i + k * num_envs)``; without a seed, ``s`` is drawn from
    ``np_random``.
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int = 8,
        observation: str = "image",
        render_mode: Optional[str] = None,
        copy: bool = True,
        **options: Any,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: use None or 'rgb_array'")
        kwargs = sim_kwargs(**options)
        self.num_envs = int(num_envs)
        self.observation = observation
        self.render_mode = render_mode
        self.copy = bool(copy)
        self.single_observation_space = observation_space(observation, kwargs["size"])
        self.single_action_space = spaces.Discrete(4)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.sim = omnidrive_sim.VecEnv(self.num_envs, **kwargs)
        n, s = self.num_envs, kwargs["size"]
        self._images = np.zeros((n, s, s, 3), np.uint8)
        self._states = np.zeros((n, omnidrive_sim.STATE_LEN), np.float32)
        self._rewards = np.zeros(n, np.float64)
        self._terminated = np.zeros(n, np.uint8)
        self._truncated = np.zeros(n, np.uint8)
        self._final_images = np.zeros_like(self._images)
        self._final_states = np.zeros_like(self._states)

    def _out(self, a: np.ndarray) -> np.ndarray:
        return a.copy() if self.copy else a

    def _obs(self) -> np.ndarray:
        return self._out(self._images if self.observation == "image" else self._states)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None):
        if isinstance(seed, (list, tuple)):
            raise ValueError("seed: give one int; sub-env i's episodes follow from it (see the class doc)")
        super().reset(seed=seed)
        base = int(self.np_random.integers(0, 2**63)) if seed is None else int(seed)
        self.sim.reset_into(base, self._images, self._states)
        return self._obs(), {"state": self._out(self._states)}

    def step(self, actions):
        actions = np.ascontiguousarray(actions, dtype=np.int64).reshape(self.num_envs)
        self.sim.step_into(
            actions, self._images, self._states, self._rewards, self._terminated, self._truncated,
            self._final_images, self._final_states,
        )
        terminated = self._terminated.astype(bool)
        truncated = self._truncated.astype(bool)
        info: dict[str, Any] = {"state": self._out(self._states)}
        ended = terminated | truncated
        if ended.any():
            final_obs = self._final_images if self.observation == "image" else self._final_states
            info["final_obs"] = self._out(final_obs)
            info["_final_obs"] = ended
            info["final_info"] = {"state": self._out(self._final_states), "_state": ended}
            info["_final_info"] = ended
        return self._obs(), self._rewards.copy(), terminated, truncated, info

    def render(self):
        return self._images.copy() if self.render_mode == "rgb_array" else None
