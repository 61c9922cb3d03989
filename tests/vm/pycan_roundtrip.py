"""python-can over SocketCAN, run by tests/vm/smoke.sh inside the VM (or on a CAN host).

Prints READY once both sockets are bound; then expects the frame the shell sends with
cansend (ODrive Set_Input_Vel for node 1: id 0x02D, -2.5 rev/s, 0.25 Nm), measures
python-to-python round trips on vcan0, and finally sends a heartbeat frame that the
shell's candump must log. Exits non-zero with a message on any mismatch.
"""

import statistics
import struct
import sys
import time

import can

CHANNEL = "vcan0"


def fail(msg: str) -> None:
    print(f"FAIL: {msg}", flush=True)
    sys.exit(1)


def main() -> None:
    rx = can.Bus(interface="socketcan", channel=CHANNEL,
                 can_filters=[{"can_id": 0x02D, "can_mask": 0x7FF, "extended": False}])
    tx = can.Bus(interface="socketcan", channel=CHANNEL)
    print("READY", flush=True)

    msg = rx.recv(timeout=30)
    if msg is None:
        fail("no frame from cansend within 30 s")
    vel, torque = struct.unpack("<ff", msg.data)
    if (msg.arbitration_id, msg.is_extended_id, msg.dlc, vel, torque) != (0x02D, False, 8, -2.5, 0.25):
        fail(f"cansend frame decoded wrong: {msg}")
    print(f"cansend -> python-can: id 0x02D vel {vel} torque {torque}")

    lat = []
    for i in range(100):
        data = struct.pack("<ff", float(i), -float(i))
        t0 = time.perf_counter()
        tx.send(can.Message(arbitration_id=0x02D, data=data, is_extended_id=False))
        got = rx.recv(timeout=5)
        lat.append(time.perf_counter() - t0)
        if got is None or bytes(got.data) != data:
            fail(f"python round trip {i}: sent {data.hex()}, got {got}")
    lat.sort()
    print(f"python-can -> python-can: 100/100 frames, latency p50 {statistics.median(lat) * 1e6:.0f} us, "
          f"max {lat[-1] * 1e6:.0f} us")

    tx.send(can.Message(arbitration_id=0x041, data=bytes.fromhex("0000000008000000"), is_extended_id=False))
    rx.shutdown()
    tx.shutdown()


if __name__ == "__main__":
    main()
