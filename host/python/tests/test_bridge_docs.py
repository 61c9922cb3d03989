"""docs/python-bridge.md's runnable example runs and prints what the doc shows."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

DOC = Path(__file__).resolve().parents[3] / "docs" / "python-bridge.md"


def test_doc_example_runs_and_matches_its_printed_output(tmp_path):
    text = DOC.read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    shown = re.search(r"```text\n(.*?)```", text, re.S).group(1)
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout == shown
    assert r.stderr == ""
    assert len((tmp_path / "square.log").read_text().splitlines()) > 100
