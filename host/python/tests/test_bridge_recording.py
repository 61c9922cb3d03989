"""Recording (candump -L through python-can's Logger) and conversion to ASC/BLF."""

from __future__ import annotations

import re
import shutil
import subprocess
import time

import can
import pytest

from bridge_support import rig
from omnidrive.bridge import RecordingError, convert_log, read_log, write_log

CANDUMP_L = re.compile(r"^\(\d+\.\d{6}\) vcan0 [0-9A-F]{3}#[0-9A-F]{0,16} [TR]$")


def key(m: can.Message):
    return (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data))


@pytest.fixture
def session_log(tmp_path):
    """A real session recorded: sent (T) and received (R) frames."""
    path = tmp_path / "session.log"
    with rig() as (robot, fake):
        rec = robot.record(path)
        robot.arm()
        robot.set_mode("teleop")
        robot.step_action(0)
        robot.estop(wait=True)
        time.sleep(0.05)
        robot.stop_recording(rec)
        sent = list(robot.sent)
    return path, rec.count, sent


def test_session_log_is_candump_l_with_both_directions(session_log):
    path, count, sent = session_log
    lines = path.read_text().splitlines()
    assert len(lines) == count and count > 50
    assert all(CANDUMP_L.match(ln) for ln in lines), [ln for ln in lines if not CANDUMP_L.match(ln)][:3]
    msgs = list(read_log(path))
    assert len(msgs) == count
    tx = [m for m in msgs if not m.is_rx]
    assert [key(m) for m in tx] == [key(m) for m in sent]
    rx_ids = {m.arbitration_id for m in msgs if m.is_rx}
    assert {0x110, 0x112, 0x001, 0x021, 0x041, 0x009, 0x02D} <= rx_ids  # status, odometry, heartbeats, ...
    ts = [m.timestamp for m in msgs]
    assert ts == sorted(ts)


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".csv"])
def test_convert_keeps_every_frame(session_log, tmp_path, suffix):
    path, count, _ = session_log
    other = tmp_path / f"session{suffix}"
    back = tmp_path / f"back{suffix}.log"
    assert convert_log(path, other) == count
    assert convert_log(other, back) == count
    a, b = list(read_log(path)), list(read_log(back))
    assert [key(m) for m in a] == [key(m) for m in b]
    da = [y.timestamp - x.timestamp for x, y in zip(a, a[1:])]
    db = [y.timestamp - x.timestamp for x, y in zip(b, b[1:])]
    assert max(abs(x - y) for x, y in zip(da, db)) < 2e-5


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils log2asc not installed")
def test_can_utils_reads_the_log(session_log, tmp_path):
    path, count, _ = session_log
    asc = tmp_path / "cu.asc"
    subprocess.run(["log2asc", "-I", str(path), "-O", str(asc), "vcan0"], check=True, timeout=30)
    frames = [m for m in can.ASCReader(str(asc)) if not m.is_error_frame]
    assert [key(m) for m in frames] == [key(m) for m in read_log(path)]
    back = tmp_path / "cu.log"
    subprocess.run(["asc2log", "-I", str(asc), "-O", str(back)], check=True, timeout=30)
    assert [key(m) for m in read_log(back)] == [key(m) for m in read_log(path)]


def test_write_log_and_remote_frames_round_trip(tmp_path):
    msgs = [can.Message(arbitration_id=0x029, is_remote_frame=True, dlc=0, is_extended_id=False, timestamp=1.0),
            can.Message(arbitration_id=0x02D, data=bytes.fromhex("000020C00000803E"), is_extended_id=False,
                        timestamp=1.5)]
    p = tmp_path / "x.log"
    assert write_log(p, msgs) == 2
    assert p.read_text().splitlines()[1].startswith("(1.500000) vcan0 02D#000020C00000803E")
    assert [key(m) for m in read_log(p)] == [key(m) for m in msgs]


def test_recording_errors_say_what_to_do(tmp_path):
    with pytest.raises(RecordingError, match="unknown log suffix"):
        write_log(tmp_path / "x.pcap", [])
    with pytest.raises(RecordingError, match="does not exist"):
        list(read_log(tmp_path / "missing.log"))
    p = tmp_path / "a.log"
    write_log(p, [])
    with pytest.raises(RecordingError, match="same file"):
        convert_log(p, p)
    bad = tmp_path / "bad.log"
    bad.write_text("this is not candump\n")
    with pytest.raises(RecordingError, match="not a valid"):
        list(read_log(bad))
