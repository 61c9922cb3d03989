"""`python -m omnidrive.bridge` against the fake firmware on an in-process virtual bus."""

from __future__ import annotations

import re
import subprocess
import sys
import uuid

import can
import pytest

from omnidrive.bridge import read_log
from omnidrive.bridge.__main__ import main
from omnidrive.bridge.fake import FakeRobot


@pytest.fixture
def fake():
    ch = f"cli-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=ch)
    f = FakeRobot(bus).start()
    f.channel = ch
    yield f
    f.stop()
    bus.shutdown()


def cli(fake, *args):
    return main(["--interface", "virtual", "--channel", fake.channel, *args])


def test_help_shows_examples():
    r = subprocess.run([sys.executable, "-m", "omnidrive.bridge", "--help"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0
    assert "examples:" in r.stdout and "teleop --actions 0 2 1 3" in r.stdout and "convert bus.log bus.asc" in r.stdout


def test_teleop_square_then_disarm(fake, capsys):
    assert cli(fake, "teleop", "--actions", "0", "2", "1", "3") == 0
    out = capsys.readouterr().out.splitlines()
    got = [tuple(float(v) for v in re.findall(r"[xy]=([+-][0-9.]+)", ln)) for ln in out if ln.startswith("action")]
    assert got == [(0.1, 0.0), (0.1, 0.1), (0.0, 0.1), (0.0, 0.0)]
    assert fake.state == 0  # disarmed on exit


def test_estop_latches_and_teleop_then_refuses(fake, capsys):
    assert cli(fake, "estop", "--wait", "1") == 0
    assert "firmware reports ESTOP" in capsys.readouterr().out
    assert fake.state == 4
    assert cli(fake, "teleop", "--actions", "0") == 1
    assert "clear_fault" in capsys.readouterr().err
    assert cli(fake, "teleop", "--clear-fault", "--step", "0.05", "-0.02") == 0
    assert "step: odometry x=+0.050 m y=-0.020 m" in capsys.readouterr().out


def test_monitor_filters_by_message(fake, capsys):
    assert cli(fake, "monitor", "--duration", "0.4", "--only", "Fw_Status") == 0
    cap = capsys.readouterr()
    lines = cap.out.splitlines()
    assert len(lines) >= 5 and all(" 110 Fw_Status State=0 Mode=0 " in ln for ln in lines)
    assert re.search(r"# \d+ frames, 0 not in the DBC, %d shown" % len(lines), cap.err)


def test_record_then_convert(fake, tmp_path, capsys):
    log, asc = tmp_path / "bus.log", tmp_path / "bus.asc"
    assert cli(fake, "record", str(log), "--duration", "0.5") == 0
    n = len(list(read_log(log)))
    assert n > 20 and f"wrote {n} frames" in capsys.readouterr().out
    assert main(["convert", str(log), str(asc)]) == 0
    assert len(list(read_log(asc))) == n
    assert main(["convert", str(log), str(tmp_path / "x.pcap")]) == 1
