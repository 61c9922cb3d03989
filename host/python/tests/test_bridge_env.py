"""OmniRobotCanEnv over the fake firmware, and the Unix-socket frame source."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from bridge_support import rig
from omnidrive.bridge import RobotError
from omnidrive.bridge.env import OmniRobotCanEnv, target_reaching_reward
from omnidrive.bridge.frames import (FrameError, FrameHeader, UnixFrameSocket, decode_header,
                                     encode_frame)


def pose_image(state) -> np.ndarray:
    """16×16 image with one white pixel where the robot is (a deterministic stand-in
    for the camera, so observations can be checked against odometry)."""
    img = np.zeros((16, 16, 3), np.uint8)
    o = state.odometry
    u = int(round((o.x + 0.8) / 1.6 * 15))
    v = int(round((o.y + 0.8) / 1.6 * 15))
    img[v, u] = 255
    return img


def test_env_steps_move_0_1_m_and_give_tr_rewards():
    with rig() as (robot, fake):
        env = OmniRobotCanEnv(robot, pose_image, target_reaching_reward((0.35, 0.0)), obs_shape=(16, 16, 3),
                              max_steps=5)
        assert env.action_space.n == 4 and env.observation_space.shape == (16, 16, 3)
        obs, info = env.reset(seed=1)
        assert env.observation_space.contains(obs)
        assert info["state"] == "RUNNING" and (info["x"], info["y"]) == (0.0, 0.0)
        rewards, xs = [], []
        for a in (0, 0, 0, 1, 2):
            obs, r, term, trunc, info = env.step(a)
            rewards.append(r)
            xs.append((round(info["x"], 3), round(info["y"], 3)))
            assert abs(info["moved"] - 0.1) < 0.005 and not info["bumped"] and not term
            assert np.array_equal(obs, pose_image(robot.state))
        assert xs == [(0.1, 0.0), (0.2, 0.0), (0.3, 0.0), (0.2, 0.0), (0.2, 0.1)]
        # Distance to (0.35, 0): 0.25 (0), then 0.15, 0.05, 0.15, 0.18 (< 0.2: +1).
        assert rewards == [0.0, 1.0, 1.0, 1.0, 1.0]
        assert trunc  # max_steps = 5
        assert env.render() is obs
        env.close()


def test_env_reports_a_bump_at_the_arena_edge_with_reward_minus_one():
    with rig() as (robot, fake):
        env = OmniRobotCanEnv(robot, pose_image, target_reaching_reward((-0.7, -0.7)), obs_shape=(16, 16, 3))
        env.reset()
        fake.x = 0.8
        robot.wait_for(lambda s: abs(s.odometry.x - 0.8) < 1e-3, 1.0, "pose 0.8")
        _, r, term, trunc, info = env.step(0)
        assert info["bumped"] and info["moved"] < 0.005 and r == -1.0 and not term and not trunc


def test_env_terminates_on_a_latched_fault_and_reset_refuses_to_clear_it():
    with rig() as (robot, fake):
        env = OmniRobotCanEnv(robot, pose_image, obs_shape=(16, 16, 3), step_timeout=1.0)
        env.reset()
        fake.inject_axis_error(2, 0x1)
        robot.wait_for(lambda s: s.status.state.name == "FAULT", 1.0, "FAULT")
        _, _, term, _, info = env.step(0)
        assert term and info["state"] == "FAULT" and info["fault"] == "AXIS_ERROR"
        with pytest.raises(RobotError, match="clear_fault"):
            env.reset()


def test_env_rejects_bad_actions_and_wrong_frame_shapes():
    with rig() as (robot, fake):
        env = OmniRobotCanEnv(robot, pose_image, obs_shape=(224, 224, 3))
        with pytest.raises(ValueError, match="obs_shape"):
            env.reset()
        env = OmniRobotCanEnv(robot, pose_image, obs_shape=(16, 16, 3))
        env.reset()
        with pytest.raises(ValueError, match="0..3"):
            env.step(4)


def test_frame_header_matches_the_firmware_layout():
    h = FrameHeader(64, 48, 7, 1_000)
    b = h.encode()
    assert len(b) == 40 and b[:4] == b"ODFM" and b[4:6] == b"\x01\x00" and b[6:8] == b"\x28\x00"
    assert int.from_bytes(b[8:12], "little") == 64 * 48 * 3 and b[16] == 1 and b[17:24] == bytes(7)
    assert decode_header(b) == h
    for bad, msg in ((b"XDFM" + b[4:], "magic"), (b[:4] + b"\x02\x00" + b[6:], "version"),
                     (b[:8] + (1).to_bytes(4, "little") + b[12:], "payload_len"), (b[:20], "40"),
                     (b[:12] + (0).to_bytes(2, "little") + b[14:], "size")):
        with pytest.raises(FrameError, match=msg):
            decode_header(bad)


def test_unix_frame_socket_serves_the_newest_frame_and_drops_bad_producers(tmp_path):
    path = tmp_path / "frames.sock"
    with UnixFrameSocket(path, timeout=2.0) as src:
        imgs = [np.full((4, 5, 3), i, np.uint8) for i in range(3)]
        c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        c.connect(str(path))
        c.sendall(encode_frame(imgs[0], 1, 100))
        assert np.array_equal(src(None), imgs[0])
        # Split across writes, two frames at once: the newest wins.
        blob = encode_frame(imgs[1], 2, 200) + encode_frame(imgs[2], 3, 300)
        for i in range(0, len(blob), 7):
            c.sendall(blob[i:i + 7])
        deadline = time.monotonic() + 2
        while src.frames < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert np.array_equal(src(None), imgs[2])
        src.timeout = 0.2
        with pytest.raises(TimeoutError, match="no new camera frame"):
            src(None)  # nothing newer than sequence 3
        c.sendall(b"garbage!" * 5)
        deadline = time.monotonic() + 2
        while src.bad_headers < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert src.bad_headers == 1
        c.close()
        # A new producer is accepted after the bad one was dropped.
        c2 = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        c2.connect(str(path))
        c2.sendall(encode_frame(imgs[1], 4, 400))
        src.timeout = 2.0
        assert np.array_equal(src(None), imgs[1])
        c2.close()
    assert not path.exists()
