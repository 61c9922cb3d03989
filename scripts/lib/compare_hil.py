"""The aarch64 CLI's in-process HIL results must equal the x86 CLI's (lockstep, virtual time):

    compare_hil.py ARM_SCENARIOS.json X86_SCENARIOS.json ARM_DEMO.json X86_DEMO.json

Every fault scenario's verdict, stop / still latencies, final state and fault, and the
demo's rewards and control ticks; wall-clock fields (`wall_stop_ms`, the machine) are not
compared. Exit 1 with the differences.
"""
import json
import sys

SCENARIO_KEYS = ("verdict", "stop_ms", "robot_still_ms", "bound_ms", "final_state", "final_fault",
                 "latched", "ticks_answered", "since_last_heartbeat_ms", "rearm_ms")


def main(arm_s, x86_s, arm_d, x86_d):
    a, b = json.load(open(arm_s))["scenarios"], json.load(open(x86_s))["scenarios"]
    diffs = []
    if [s["scenario"] for s in a] != [s["scenario"] for s in b]:
        diffs.append(f"scenarios differ: {[s['scenario'] for s in a]} vs {[s['scenario'] for s in b]}")
    for sa, sb in zip(a, b):
        for k in SCENARIO_KEYS:
            if sa.get(k) != sb.get(k):
                diffs.append(f"{sa['scenario']}.{k}: aarch64 {sa.get(k)!r}, x86_64 {sb.get(k)!r}")
        if sa.get("verdict") != "PASS":
            diffs.append(f"{sa['scenario']}: verdict {sa.get('verdict')} on aarch64")
    da, db = json.load(open(arm_d)), json.load(open(x86_d))
    if da["control_ticks"] != db["control_ticks"]:
        diffs.append(f"demo control ticks: aarch64 {da['control_ticks']}, x86_64 {db['control_ticks']}")
    for t in db["tasks"]:
        ra, rb = da["tasks"].get(t, {}).get("rewards"), db["tasks"][t]["rewards"]
        if ra != rb:
            diffs.append(f"demo {t} rewards: aarch64 {ra}, x86_64 {rb}")
    summary = ", ".join(f"{s['scenario']} stop {s['stop_ms']} ms {s['verdict']}" for s in a)
    rewards = ", ".join(f"{t} {da['tasks'][t]['rewards']}" for t in da["tasks"])
    if diffs:
        print("compare_hil: aarch64 and x86_64 differ:\n  " + "\n  ".join(diffs))
        return 1
    print(f"compare_hil: aarch64 == x86_64: {summary}; demo {rewards}, {da['control_ticks']} control ticks")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:5]))
