"""``OmniRobotCanEnv``: a gymnasium environment whose actions go over CAN.

The agent's side of DisCoRL's real-robot experiments: the same 4 discrete actions
as robotics-rl-srl's OmniRobot (0 = +x, 1 = −x, 2 = +y, 3 = −y; 0.1 m each in the
ground frame), sent as ``Fw_Teleop_Action`` to the firmware, which drives the robot
(real, or the simulator's virtual ODrives on ``vcan0``) through the same CAN path.

``step(action)``: send the action, wait until the step is over (judged from the
firmware's odometry, see :meth:`~.robot.Robot.wait_step_done`), take the newest
camera frame from the frame source, compute the reward with the injected reward
function, and return ``(obs, reward, terminated, truncated, info)`` with
``info = {"x", "y", "yaw", "moved", "bumped", "step", "state", "fault"}``.
An episode ends (``terminated``) when the firmware latches Fault/EStop; it is
truncated after ``max_steps`` (251, robotics-rl-srl's episode length).

The env never clears a latched fault or e-stop by itself: ``reset()`` raises
instead, so a person decides when a stopped robot may move again.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .robot import STEP_DISTANCE, Robot, RobotError
from .state import FwState, Mode, RobotState, enum_name

FrameSource = Callable[[RobotState], np.ndarray]
# reward(previous info, action, info) -> (reward, terminated)
RewardFn = Callable[[dict, int, dict], "float | tuple[float, bool]"]

EPISODE_STEPS = 251


def zero_reward(prev: dict, action: int, info: dict) -> float:
    """Reward 0 always (when an agent only collects data)."""
    return 0.0


def target_reaching_reward(target: tuple[float, float], radius: float = 0.2) -> RewardFn:
    """Task TR of robotics-rl-srl: +1 within `radius` of `target`, else −1 on a bump,
    else 0."""
    tx, ty = float(target[0]), float(target[1])

    def reward(prev: dict, action: int, info: dict) -> float:
        if math.hypot(info["x"] - tx, info["y"] - ty) < radius:
            return 1.0
        return -1.0 if info["bumped"] else 0.0

    return reward


class OmniRobotCanEnv(gym.Env):
    """Gymnasium env over a :class:`~.robot.Robot`.

    ``frame_source(state) -> H×W×3 uint8`` gives observations (e.g.
    :class:`~.frames.UnixFrameSocket`, or any callable); ``obs_shape`` must match it.
    ``reward_fn(prev_info, action, info)`` returns a reward or ``(reward, terminated)``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        robot: Robot,
        frame_source: FrameSource,
        reward_fn: RewardFn = zero_reward,
        obs_shape: tuple[int, int, int] = (224, 224, 3),
        max_steps: int = EPISODE_STEPS,
        step_timeout: float = 3.0,
        arm_timeout: float = 3.0,
        render_mode: Optional[str] = None,
    ) -> None:
        super().__init__()
        self.robot = robot
        self.frame_source = frame_source
        self.reward_fn = reward_fn
        self.max_steps = int(max_steps)
        self.step_timeout = step_timeout
        self.arm_timeout = arm_timeout
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(4)
        self.observation_space = spaces.Box(0, 255, shape=tuple(obs_shape), dtype=np.uint8)
        self._steps = 0
        self._obs: Optional[np.ndarray] = None
        self._info: dict = {}

    def _observe(self, state: RobotState) -> np.ndarray:
        img = np.asarray(self.frame_source(state), dtype=np.uint8)
        if img.shape != self.observation_space.shape:
            raise ValueError(f"frame source gave shape {img.shape}, the env declares "
                             f"{self.observation_space.shape}; pass obs_shape= to match")
        return img

    def _info_of(self, state: RobotState, moved: float = 0.0, bumped: bool = False) -> dict:
        o, st = state.odometry, state.status
        return {
            "x": o.x if o else math.nan, "y": o.y if o else math.nan, "yaw": o.yaw if o else math.nan,
            "moved": moved, "bumped": bumped, "step": self._steps,
            "state": st.state.name if st else None,
            "fault": enum_name(st.fault_kind) if st else None,
            "action_probs": state.action_probs.probs if state.action_probs else None,
        }

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        s = self.robot.state
        if s.status is not None and s.status.state.latched:
            raise RobotError(f"robot is latched in {s.status.state.name} ({enum_name(s.status.fault_kind)}); "
                             "clear it deliberately (robot.clear_fault()) before reset()")
        if s.status is None or s.status.state != FwState.RUNNING:
            s = self.robot.arm(timeout=self.arm_timeout)
        if s.status.mode != Mode.TELEOP:
            s = self.robot.set_mode("teleop")
        s = self.robot.wait_for(lambda st: st.odometry is not None, self.arm_timeout, "odometry")
        self._steps = 0
        self._obs = self._observe(s)
        self._info = self._info_of(s)
        return self._obs, dict(self._info)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = int(action)
        if not self.action_space.contains(a):
            raise ValueError(f"action {action!r}: use 0..3 (+x, -x, +y, -y)")
        before = self.robot.state
        start = (before.odometry.x, before.odometry.y) if before.odometry else (0.0, 0.0)
        try:
            s = self.robot.step_action(a, timeout=self.step_timeout)
        except RobotError:
            s = self.robot.state
            if not (s.status is not None and s.status.state.latched):
                raise
        self._steps += 1
        latched = s.status is not None and s.status.state.latched
        o = s.odometry
        moved = math.hypot(o.x - start[0], o.y - start[1]) if o else 0.0
        bumped = (not latched) and moved < STEP_DISTANCE / 2
        info = self._info_of(s, moved, bumped)
        obs = self._observe(s)
        r = self.reward_fn(self._info, a, info)
        reward, term = (r if isinstance(r, tuple) else (r, False))
        terminated = bool(term) or latched
        truncated = self._steps >= self.max_steps
        self._obs, self._info = obs, info
        return obs, float(reward), terminated, truncated, dict(info)

    def render(self) -> Optional[np.ndarray]:
        return self._obs

    def close(self) -> None:
        """Zeroes motion (the Robot itself is closed by its owner)."""
        try:
            self.robot.stop_motion()
        except RobotError:
            pass
