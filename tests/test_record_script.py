"""scripts/record.py: a benchmark's JSON output kept as a record, also when the benchmark missed its
target (exit 1: the miss is a figure); nothing written when it printed no JSON."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _record(tmp_path: Path, code: str) -> tuple[subprocess.CompletedProcess[str], Path]:
    out = tmp_path / "r.json"
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "record.py"), str(out), "--", sys.executable, "-c", code],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    return proc, out


def test_a_missed_target_is_recorded_with_its_exit_status(tmp_path: Path) -> None:
    proc, out = _record(tmp_path, "import json, sys; print(json.dumps({'replay_s': 130.0})); sys.exit(1)")
    assert proc.returncode == 1 and "exited with 1" in proc.stdout
    record = json.loads(out.read_text())
    assert record["exit_status"] == 1 and record["result"] == {"replay_s": 130.0}
    assert record["command"][-1].endswith("sys.exit(1)") and "environment" in record


def test_a_met_target_is_recorded_and_no_json_writes_nothing(tmp_path: Path) -> None:
    proc, out = _record(tmp_path, "import json; print(json.dumps({'ratio': 1.2}))")
    assert proc.returncode == 0 and json.loads(out.read_text())["exit_status"] == 0
    out.unlink()
    proc, out = _record(tmp_path, "import sys; print('not json'); sys.exit(1)")
    assert proc.returncode == 1 and "nothing written" in proc.stderr and not out.exists()
    proc, out = _record(tmp_path, "print('not json')")
    assert proc.returncode == 2 and "printed no JSON document" in proc.stderr and not out.exists()
