"""A foreign node on the bus: sends one CANSimple Estop (cmd 0x002) to a motor node.

    python tests/hil/foreign_estop.py vcan0 0

Run by `omnidrive hil --can vcan0 --tools` between two lockstep ticks, so the virtual
stop latency it measures does not depend on how long Python takes to start.
"""
import sys

import can


def main() -> int:
    if len(sys.argv) != 3:
        print("usage: foreign_estop.py IFACE NODE", file=sys.stderr)
        return 2
    iface, node = sys.argv[1], int(sys.argv[2])
    if not 0 <= node <= 0x3F:
        print(f"foreign_estop: node {node} out of range 0..63", file=sys.stderr)
        return 2
    with can.Bus(interface="socketcan", channel=iface) as bus:
        bus.send(can.Message(arbitration_id=(node << 5) | 0x002, is_extended_id=False, data=b""))
    print(f"foreign_estop: python-can {can.__version__} sent Estop to node {node} on {iface}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
