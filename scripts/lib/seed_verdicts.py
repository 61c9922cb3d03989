#!/usr/bin/env python3
"""One line per `omnidrive eval --robustness` JSON: which of its targeted cells (the
conditions with a `target_fraction_of_teacher`) the student met, for the model card's note.

    seed_verdicts.py ROOT FILE...   ->  "seed S: every target met (PATH); seed T: missed: ..."

PATH is the file's robustness.md relative to ROOT.
"""
import json
import sys
from pathlib import Path


def verdict(run: dict) -> str:
    missed = []
    for c in run["conditions"]:
        want = c.get("target_fraction_of_teacher")
        if want is None:
            continue
        student = next(x for x in c["matrix"]["rows"] if not x["is_teacher"])
        for task, res in sorted(student["results"].items()):
            if res["fraction_of_teacher"] < want:
                missed.append(f"{c['label']} {task} {100 * res['fraction_of_teacher']:.1f} % (target {100 * want:.0f} %)")
    return "every target met" if not missed else "missed: " + "; ".join(missed)


def main() -> None:
    root = Path(sys.argv[1]).resolve()
    parts = []
    for path in map(Path, sys.argv[2:]):
        run = json.loads(path.read_text())
        md = path.resolve().with_suffix(".md").relative_to(root)
        parts.append(f"seed {run['meta']['seed']}: {verdict(run)} ({md})")
    print("; ".join(parts))


if __name__ == "__main__":
    main()
