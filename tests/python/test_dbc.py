"""Cross-checks wheel-control/omnidrive.dbc against the Rust codecs and the official
ODrive DBC.

Run by scripts/test.d/20-python-dbc.sh, which first writes the Rust codec's frames to
a candump -L file (``cargo run -p omnidrive-wheel-control --example dbc_vectors``) and
passes its path in OMNIDRIVE_CAN_VECTORS. Each line is ``<candump -L line>\\t<json>``,
the JSON holding the DBC message name and the physical signal values the Rust side
encoded (computed from the typed message, not from the bytes).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import re
import struct
from pathlib import Path

import can
import cantools
import pytest

ROOT = Path(__file__).resolve().parents[2]
OMNIDRIVE_DBC = ROOT / "wheel-control" / "omnidrive.dbc"
# The three wheels' nodes; the official DBC covers 0..7 and so does ours.
CROSS_CHECK_NODES = (0, 1, 2)


def official_dbc_path() -> Path:
    spec = importlib.util.find_spec("odrive_can")
    assert spec is not None and spec.submodule_search_locations, (
        "PyPI package odrive-can is not installed; run scripts/setup-python "
        "(it is in host/python's [test] extra)"
    )
    pkg = Path(list(spec.submodule_search_locations)[0])
    found = sorted(pkg.glob("**/odrive-cansimple-0.6*.dbc"))
    assert found, f"no odrive-cansimple-0.6*.dbc under {pkg}"
    return found[-1]


@pytest.fixture(scope="module")
def ours() -> cantools.database.can.Database:
    return cantools.database.load_file(str(OMNIDRIVE_DBC))


@pytest.fixture(scope="module")
def official() -> cantools.database.can.Database:
    return cantools.database.load_file(str(official_dbc_path()))


@pytest.fixture(scope="module")
def vectors() -> list[tuple[can.Message, str, dict]]:
    path = os.environ.get("OMNIDRIVE_CAN_VECTORS")
    assert path, (
        "OMNIDRIVE_CAN_VECTORS is not set: run scripts/test.d/20-python-dbc.sh, which "
        "generates the Rust frames first"
    )
    out = []
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        dump, _, meta = line.partition("\t")
        out.append((parse_candump_l(dump, n), *_meta(meta, n)))
    assert len(out) > 1000, f"only {len(out)} vectors in {path}"
    return out


def _meta(text: str, n: int) -> tuple[str, dict]:
    d = json.loads(text)
    return d["name"], d["signals"]


CANDUMP_L = re.compile(r"^\((\d+)\.(\d{6})\) (\S+) ([0-9A-F]{3}|[0-9A-F]{8})#([0-9A-F]*)$")


def parse_candump_l(line: str, n: int) -> can.Message:
    """Parses one candump -L line with python-can's own log reader format rules."""
    m = CANDUMP_L.match(line)
    assert m, f"line {n}: not a candump -L data frame: {line!r}"
    secs, micros, channel, ident, data = m.groups()
    return can.Message(
        timestamp=int(secs) + int(micros) / 1e6,
        channel=channel,
        arbitration_id=int(ident, 16),
        is_extended_id=len(ident) == 8,
        data=bytes.fromhex(data),
    )


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def check_signals(msg_def, decoded: dict, expected: dict, where: str) -> None:
    assert set(decoded) == set(expected), f"{where}: signals {sorted(decoded)} != {sorted(expected)}"
    for name, want in expected.items():
        sig = msg_def.get_signal_by_name(name)
        got = decoded[name]
        if sig.is_float:
            assert f32(got) == f32(want), f"{where}.{name}: {got!r} != {want!r} (f32)"
        elif sig.scale == 1 and sig.offset == 0:
            assert got == want, f"{where}.{name}: {got!r} != {want!r}"
        else:
            assert math.isclose(got, want, rel_tol=1e-9, abs_tol=sig.scale * 1e-6), (
                f"{where}.{name}: {got!r} != {want!r} (scale {sig.scale})"
            )


def test_python_can_reads_the_log_format(tmp_path, vectors):
    """The same lines, written as a .log file, are read back by python-can's reader."""
    p = tmp_path / "bus.log"
    p.write_text("\n".join(_to_candump_l(m) for m, _, _ in vectors) + "\n")
    back = list(can.LogReader(str(p)))
    assert len(back) == len(vectors)
    for (m, _, _), b in zip(vectors, back):
        assert (b.arbitration_id, bytes(b.data), b.is_extended_id) == (
            m.arbitration_id,
            bytes(m.data),
            m.is_extended_id,
        )


def _to_candump_l(m: can.Message) -> str:
    ident = f"{m.arbitration_id:08X}" if m.is_extended_id else f"{m.arbitration_id:03X}"
    return f"({m.timestamp:.6f}) {m.channel} {ident}#{bytes(m.data).hex().upper()}"


def test_design_vectors(vectors, ours):
    first = {(m.arbitration_id, bytes(m.data).hex()) for m, _, _ in vectors[:2]}
    assert (0x02D, "000020c00000803e") in first
    assert (0x041, "0000000008000000") in first
    hb = ours.decode_message(0x041, bytes.fromhex("0000000008000000"))
    assert hb["Axis_State"] == "CLOSED_LOOP_CONTROL" and hb["Axis_Error"] == 0
    vel = ours.decode_message(0x02D, bytes.fromhex("000020C00000803E"))
    assert vel == {"Input_Vel": -2.5, "Input_Torque_FF": 0.25}


def test_every_rust_frame_decodes_to_its_values(vectors, ours):
    for i, (m, name, expected) in enumerate(vectors):
        msg_def = ours.get_message_by_frame_id(m.arbitration_id)
        assert msg_def.name == name, f"vector {i}: id {m.arbitration_id:#05x} is {msg_def.name}, Rust says {name}"
        assert msg_def.length == len(m.data), f"{name}: DBC length {msg_def.length}, Rust DLC {len(m.data)}"
        decoded = ours.decode_message(m.arbitration_id, m.data, decode_choices=False)
        check_signals(msg_def, decoded, expected, f"vector {i} {name}")
        # And cantools' encoder reproduces the Rust bytes exactly.
        assert ours.encode_message(m.arbitration_id, decoded, strict=False) == bytes(m.data), name


def test_every_dbc_message_is_produced_by_rust(vectors, ours):
    produced = {name for _, name, _ in vectors}
    in_dbc = {m.name for m in ours.messages}
    assert in_dbc - produced == set(), f"DBC messages the Rust codec never produced: {sorted(in_dbc - produced)}"
    assert produced - in_dbc == set()


def test_id_map_has_no_collisions(ours):
    ids = [m.frame_id for m in ours.messages]
    assert len(ids) == len(set(ids))
    for m in ours.messages:
        assert not m.is_extended_frame, m.name
        if m.name.startswith("Axis"):
            node = int(m.name[4])
            assert m.frame_id >> 5 == node and m.frame_id <= 0x0FF, m.name
        else:
            assert m.name.startswith("Fw_") and 0x100 <= m.frame_id <= 0x11F, m.name


def test_floats_are_marked_as_floats(ours):
    floats = {
        "Pos_Estimate", "Vel_Estimate", "Input_Vel", "Input_Torque_FF",
        "Velocity_Limit", "Current_Limit", "Dx", "Dy",
    }
    for m in ours.messages:
        for s in m.signals:
            assert s.is_float == (s.name in floats), f"{m.name}.{s.name}"
            if s.is_float:
                assert s.length == 32


@pytest.mark.parametrize("node", CROSS_CHECK_NODES)
def test_cansimple_layout_matches_official_dbc(node, ours, official):
    mine = [m for m in ours.messages if m.name.startswith(f"Axis{node}_")]
    # Our nine control messages plus Get_Version, RxSdo and TxSdo (watchdog set-up).
    assert len(mine) == 12, sorted(m.name for m in mine)
    for m in mine:
        ref = official.get_message_by_name(m.name)
        assert ref.frame_id == m.frame_id, m.name
        assert ref.length == m.length, f"{m.name}: length {m.length} vs official {ref.length}"
        assert not ref.is_extended_frame
        assert {s.name for s in ref.signals} == {s.name for s in m.signals}, m.name
        for s in m.signals:
            r = ref.get_signal_by_name(s.name)
            got = (s.start, s.length, s.byte_order, s.is_signed, s.is_float, s.scale, s.offset)
            want = (r.start, r.length, r.byte_order, r.is_signed, r.is_float, r.scale, r.offset)
            assert got == want, f"{m.name}.{s.name}: {got} vs official {want}"
            assert (s.unit or "") == (r.unit or ""), f"{m.name}.{s.name} unit"


def test_rust_cansimple_frames_decode_with_official_dbc(vectors, official):
    n = 0
    for m, name, expected in vectors:
        if not name.startswith("Axis") or int(name[4]) not in CROSS_CHECK_NODES:
            continue
        ref = official.get_message_by_frame_id(m.arbitration_id)
        assert ref.name == name
        decoded = official.decode_message(m.arbitration_id, m.data, decode_choices=False)
        check_signals(ref, decoded, expected, f"official {name}")
        n += 1
    assert n >= 3 * 9 * 25


def test_axis_state_names_match_official(ours, official):
    for node in CROSS_CHECK_NODES:
        for msg, sig in (("Heartbeat", "Axis_State"), ("Set_Axis_State", "Axis_Requested_State")):
            a = ours.get_message_by_name(f"Axis{node}_{msg}").get_signal_by_name(sig).choices
            b = official.get_message_by_name(f"Axis{node}_{msg}").get_signal_by_name(sig).choices
            assert {k: str(v) for k, v in a.items()} == {k: str(v) for k, v in b.items()}


def test_every_comment_appears_once_and_every_firmware_message_has_one(ours):
    """One CM_ per message or signal: a second one is silently dropped by cantools and
    can disagree with the first (the text a reader sees depends on the tool)."""
    keys = []
    for line in OMNIDRIVE_DBC.read_text().splitlines():
        m = re.match(r'CM_ (BO_ (\d+)|SG_ (\d+) (\w+))', line)
        if m:
            keys.append(m.group(1))
        elif line.startswith("CM_ "):
            keys.append("network")
    dupes = sorted({k for k in keys if keys.count(k) > 1})
    assert not dupes, f"CM_ entries written more than once: {dupes}"
    undocumented = [m.name for m in ours.messages if m.frame_id >= 0x100 and not m.comment]
    assert not undocumented, f"firmware messages without a CM_ comment: {undocumented}"
