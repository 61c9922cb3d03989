"""Round trips between the bridge and the Rust codec through candump -L logs.

* bridge → Rust: a scripted session sends every kind of frame the bridge sends; the
  Robot's recorder (python-can's Logger) writes them as candump -L; the Rust test
  ``tests/tests/python_roundtrip.rs`` decodes each with ``protocol::decode_bus`` and
  compares with the expectation written here from the *commands* (not the bytes),
  and re-encodes to the same bytes. The same frames are committed as a fixture in
  ``tests/bridge_data/`` so that ``cargo test`` alone checks a Python-made log; the
  first test here proves that fixture is what the bridge sends today
  (``OMNIDRIVE_REGEN_FIXTURES=1`` rewrites it).
* Rust → bridge: wheel-control's ``dbc_vectors`` example writes Rust-encoded frames
  of every message with the values they must decode to; python-can's LogReader reads
  the log and the bridge's Codec + StateTracker must give those values.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import uuid
from pathlib import Path

import can
import pytest

from omnidrive.bridge import Codec, Robot, StateTracker, read_log

ROOT = Path(__file__).resolve().parents[3]
FIXTURE = Path(__file__).resolve().parent / "bridge_data"
CARGO = shutil.which("cargo")
LINE = re.compile(r"^\((\d+)\.(\d{6})\) vcan0 ([0-9A-F]{3})#([0-9A-F]*) T$")


def session(robot: Robot) -> list[str]:
    """Sends one of everything the bridge sends; returns the expectation lines, one
    per frame, from the commands' arguments."""
    exp: list[str] = []
    robot.arm(wait=False); exp.append("Fw_Arm")
    robot.set_mode("teleop", wait=False); exp.append("Fw_Set_Mode mode=1")
    robot.set_mode("auto", wait=False); exp.append("Fw_Set_Mode mode=0")
    for a in range(5):
        robot.action(a); exp.append(f"Fw_Teleop_Action action={a}")
    for dx, dy in ((0.05, -0.1), (-0.1, 0.0731), (1e-7, 0.1), (0.0, -0.0)):
        robot.step(dx, dy); exp.append(f"Fw_Teleop_Step dx={dx!r} dy={dy!r}")
    for vx, vy, w in ((0.25, -0.1, 0.5), (-0.0014, 32.767, -32.767), (0.0005, -0.0005, 0.0)):
        robot.velocity(vx, vy, w, keepalive=False); exp.append(f"Fw_Teleop_Velocity vx={vx!r} vy={vy!r} omega={w!r}")
    robot.stop_motion()
    exp += ["Fw_Teleop_Velocity vx=0.0 vy=0.0 omega=0.0", "Fw_Teleop_Action action=4"]
    robot.estop()
    exp += ["Fw_Estop"] + [f"Axis{n}_Estop" for n in robot.nodes]
    robot.clear_fault(wait=False); exp.append("Fw_Clear_Fault")
    robot.disarm(wait=False)
    exp += ["Fw_Teleop_Velocity vx=0.0 vy=0.0 omega=0.0", "Fw_Teleop_Action action=4", "Fw_Disarm"]
    return exp


def make_log(tmp: Path) -> tuple[Path, Path, list[can.Message]]:
    bus = can.Bus(interface="virtual", channel=f"rt-{uuid.uuid4().hex}")
    log, expect = tmp / "bridge_sent.log", tmp / "bridge_sent.expect"
    robot = Robot(bus, own_bus=True, exit_policy="none")
    rec = robot.record(log, channel="vcan0")
    exp = session(robot)
    sent = list(robot.sent)
    robot.stop_recording(rec)
    robot.close()
    expect.write_text("# one line per frame of bridge_sent.log: DBC message, then the commanded values\n"
                      + "\n".join(exp) + "\n")
    assert len(sent) == len(exp)
    return log, expect, sent


def frames_of(path: Path) -> list[tuple[int, str]]:
    out = []
    for line in path.read_text().splitlines():
        m = LINE.match(line)
        assert m, f"{path.name}: {line!r} is not a python-can candump -L line"
        out.append((int(m.group(3), 16), m.group(4)))
    return out


def test_log_is_candump_format_and_matches_the_committed_fixture(tmp_path):
    log, expect, sent = make_log(tmp_path)
    got = frames_of(log)
    assert got == [(m.arbitration_id, bytes(m.data).hex().upper()) for m in sent]
    if os.environ.get("OMNIDRIVE_REGEN_FIXTURES") == "1":
        FIXTURE.mkdir(exist_ok=True)
        shutil.copy(log, FIXTURE / log.name)
        shutil.copy(expect, FIXTURE / expect.name)
    assert frames_of(FIXTURE / "bridge_sent.log") == got, \
        "the bridge sends other frames than the committed fixture; rerun with OMNIDRIVE_REGEN_FIXTURES=1"
    assert (FIXTURE / "bridge_sent.expect").read_text() == expect.read_text()


def _cargo(args: list[str], env: dict, timeout: int = 1500) -> subprocess.CompletedProcess:
    if CARGO is None:
        pytest.fail("cargo is not on PATH; the round trip needs the Rust codec (run scripts/setup)")
    return subprocess.run([CARGO, *args], cwd=ROOT, env={**os.environ, **env}, capture_output=True,
                          text=True, timeout=timeout)


def test_rust_codec_decodes_every_bridge_frame(tmp_path):
    log, expect, sent = make_log(tmp_path)
    r = _cargo(["test", "-q", "--locked", "-p", "omnidrive-tests", "--test", "python_roundtrip", "--",
                "--nocapture"], {"OMNIDRIVE_BRIDGE_LOG": str(log), "OMNIDRIVE_BRIDGE_EXPECT": str(expect)})
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    m = re.search(r"decoded (\d+) bridge frames from (\S+) \((\d+) with", r.stdout)
    assert m, r.stdout[-2000:]
    assert int(m.group(1)) == len(sent) and m.group(2) == str(log) and int(m.group(3)) == len(sent)


def _close(a: float, b: float) -> bool:
    # f32 signals: the JSON holds the shortest text of the f32, cantools the f32 itself.
    return a == b or math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-12)


def test_bridge_decodes_every_rust_encoded_frame(tmp_path):
    r = _cargo(["run", "-q", "--locked", "-p", "omnidrive-wheel-control", "--example", "dbc_vectors"], {})
    assert r.returncode == 0, r.stderr[-4000:]
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    assert len(lines) > 1000
    log = tmp_path / "rust.log"
    log.write_text("\n".join(ln.split("\t")[0] for ln in lines) + "\n")
    wants = [json.loads(ln.split("\t")[1]) for ln in lines]
    codec, tracker = Codec(), StateTracker()
    msgs = list(read_log(log))  # python-can reads the Rust-written candump log
    assert len(msgs) == len(wants)
    checked = {"status": 0, "odometry": 0, "heartbeat": 0, "probs": 0}
    for msg, want in zip(msgs, wants):
        assert msg.is_extended_id is False
        d = codec.decode(msg)
        assert d is not None, f"bridge could not decode {msg} ({want['name']})"
        assert d.name == want["name"]
        assert set(d.signals) == set(want["signals"])
        for k, v in want["signals"].items():
            assert _close(float(d.signals[k]), float(v)), (d.name, k, d.signals[k], v)
        s = tracker.update(d)
        sig = want["signals"]
        if d.name == "Fw_Status":
            st = s.status
            assert (int(st.state), int(st.mode), int(st.fault_kind), st.fault_node, st.frame_seq, st.inference_us) \
                == (sig["State"], sig["Mode"], sig["Fault_Kind"], sig["Fault_Node"], sig["Frame_Seq"],
                    sig["Inference_Time"])
            assert st.last_action == (None if sig["Last_Action"] == 255 else sig["Last_Action"])
            checked["status"] += 1
        elif d.name == "Fw_Odometry":
            o = s.odometry
            assert (_close(o.x, sig["X"]), _close(o.y, sig["Y"]), _close(o.yaw, sig["Yaw"]), o.seq) \
                == (True, True, True, sig["Seq"])
            checked["odometry"] += 1
        elif d.name.endswith("_Heartbeat"):
            w = s.wheels[d.node]
            assert (w.axis_error, w.axis_state, w.procedure_result) == \
                (sig["Axis_Error"], sig["Axis_State"], sig["Procedure_Result"])
            checked["heartbeat"] += 1
        elif d.name == "Fw_Action_Probs":
            assert all(_close(p, sig[f"P{i}"]) for i, p in enumerate(s.action_probs.probs))
            checked["probs"] += 1
    assert min(checked.values()) >= 20, checked
    assert tracker.state.undecoded == 0
