"""Decodes candump -L logs with cantools and the project's DBC.

    python tests/hil/decode_logs.py wheel-control/omnidrive.dbc LOG...

Every line must parse as a candump -L line (python-can's reader). Every frame whose id
is in the DBC and whose length matches the DBC message must decode; frames with other
ids or lengths (the injected malformed/flood traffic) are counted, not decoded.
Exits 1 when a log is empty, a line does not parse, or a DBC frame fails to decode.
"""
import sys
from collections import Counter

import can
import cantools


def main() -> int:
    if len(sys.argv) < 3:
        print("usage: decode_logs.py DBC LOG...", file=sys.stderr)
        return 2
    db = cantools.database.load_file(sys.argv[1])
    by_id = {m.frame_id: m for m in db.messages}
    bad = 0
    for path in sys.argv[2:]:
        n = 0
        decoded = Counter()
        other = 0
        for msg in can.LogReader(path):
            n += 1
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                other += 1
                continue
            m = by_id.get(msg.arbitration_id)
            if m is None or m.length != msg.dlc:
                other += 1
                continue
            try:
                m.decode(bytes(msg.data))
                decoded[m.name] += 1
            except Exception as e:  # noqa: BLE001 - report and count every failure
                bad += 1
                print(f"decode_logs: FAIL {path}: {m.name} {bytes(msg.data).hex()}: {e}")
        top = ", ".join(f"{k} {v}" for k, v in decoded.most_common(6))
        print(f"decode_logs: {path}: {n} frames, {sum(decoded.values())} decoded with the DBC ({top}), {other} other")
        if n == 0 or not decoded:
            print(f"decode_logs: FAIL {path}: nothing decoded")
            bad += 1
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
