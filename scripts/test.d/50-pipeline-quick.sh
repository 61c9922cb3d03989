#!/usr/bin/env bash
# The DisCoRL pipeline end to end at CI size: datasets (sim) -> distillation (PyTorch) ->
# ONNX export -> compile (.odm) -> evaluation in the runtime inside the simulator ->
# forgetting matrix; `omnidrive pipeline --quick` asserts its outputs are there and sane.
# The workspace's one debug build (scripts/lib/artifact): its dependencies, the simulator
# and the runtime's kernels are optimised (Cargo.toml's dev profile), which is what the
# datasets and the 12 evaluations spend their time in; a release build of the CLI for this
# suite alone cost minutes of CI on two cores.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
export OMNIDRIVE_PYTHON="$root/.venv/bin/python"
"$OMNIDRIVE_PYTHON" -m pytest -q host/python/tests/test_distill.py
bin=$(scripts/lib/artifact bin:omnidrive)
out=$(mktemp -d "${TMPDIR:-/tmp}/omnidrive-pipeline.XXXXXX")
trap 'rm -rf "$out"' EXIT
start=$(date +%s)
# The bundled student's recipe at CI size: the original look (the arena photo) when
# ../shared/discorl is there (required under CI=true), domain randomisation, robustness.
discorl="${OMNIDRIVE_DISCORL:-$root/../shared/discorl}"
assets=()
if [ -f "$discorl/back_ground.jpg" ]; then
  assets=(--assets "$discorl")
elif [ "${CI:-}" = true ]; then
  echo "50-pipeline-quick: FAIL: CI=true but $discorl is missing (the original look needs it)"; exit 1
else
  echo "50-pipeline-quick: NOT RUN in the original look: $discorl absent (procedural look only)"
fi
"$bin" pipeline --quick --out "$out/pipeline" --walker-tasks TR --walker-episodes 1 \
  --dagger-tasks TE --dagger-episodes 1 --randomize --robustness --eval-seed 77 "${assets[@]}"
"$bin" eval --model "$out/pipeline/dagger/student.odm" --task TE --episodes 2 --seed 1 --json "$out/te.json"
"$OMNIDRIVE_PYTHON" - "$out" <<'PY'
import json, math, sys
from pathlib import Path
out = Path(sys.argv[1])
m = json.loads((out / "pipeline/forgetting.json").read_text())
assert m["tasks"] == ["TR", "TC", "TE"], m["tasks"]
# the off-policy TR grid-walker set (one episode, 251 frames) went into every stage
w = out / "pipeline/datasets/omnirobot_tr_walker"
import numpy as np
n = len(np.load(w / "preprocessed_data.npz")["actions"])
assert n == 251, n
assert m["meta"]["walker_episodes"] == 1 and m["meta"]["walker_tasks"] == "TR", m["meta"]
# stages 1-3, the DAgger-refined student, the teacher
names = [r["name"] for r in m["rows"]]
assert len(names) == 5 and m["rows"][-1]["is_teacher"] and names[3] == "student after stage 3 + DAgger (TE)", names
# the DAgger set: one TE episode driven by the stage-3 blob, labelled by the oracle
d = out / "pipeline/datasets/omnirobot_te_dagger"
conf = json.loads((d / "dataset_config.json").read_text())
assert conf["policy"] == "driven" and conf["teacher"] == "oracle-TE" and conf["driver"] == "final stage student", conf
assert len(np.load(d / "preprocessed_data.npz")["actions"]) == 251
assert m["meta"]["dagger"] == {"tasks": "TE", "episodes": 1, "epochs": 1}, m["meta"]["dagger"]
log = json.loads((out / "pipeline/dagger/train_log.json").read_text())
assert log["init"].endswith("stage3/student.pt") and "omnirobot_te_dagger" in log["sources"], (log["init"], log["sources"])
for r in m["rows"]:
    for t in m["tasks"]:
        c = r["results"][t]
        assert c["episodes"] == 2 and len(c["rewards"]) == 2 and math.isfinite(c["mean"]), (r["name"], t, c)
# domain randomisation was applied and recorded per episode
for name in ("omnirobot_tr", "omnirobot_tc", "omnirobot_te", "omnirobot_tr_walker", "omnirobot_te_dagger"):
    d = out / "pipeline/datasets" / name
    r = json.loads((d / "randomization.json").read_text())
    conf = json.loads((d / "dataset_config.json").read_text())
    assert conf["randomization"] == r["ranges"], name
    assert len(r["episodes"]) == conf["episodes"], (name, len(r["episodes"]))
assert m["meta"]["randomization"] is not None and m["meta"]["eval_seed"] == 77, m["meta"]
rb = json.loads((out / "pipeline/robustness.json").read_text())
looks = 1 if m["meta"]["look"] == "procedural" else 2
assert len(rb["conditions"]) == looks + 12, len(rb["conditions"])
for c in rb["conditions"]:
    rows = c["matrix"]["rows"]
    assert [r["name"] for r in rows] == ["student 3+dagger", "teacher (oracle)"], [r["name"] for r in rows]
    for r in rows:
        for t in ("TR", "TC", "TE"):
            assert r["results"][t]["episodes"] == 1 and math.isfinite(r["results"][t]["mean"]), (c["label"], r["name"], t)
e = json.loads((out / "te.json").read_text())
assert e["task"] == "TE" and e["episodes"] == 2 and math.isfinite(e["mean"]), e
print(f"pipeline quick: forgetting matrix, randomisation records, robustness table ({len(rb['conditions'])} conditions) and eval JSON are sane")
PY
echo "pipeline quick: $(( $(date +%s) - start )) s"
