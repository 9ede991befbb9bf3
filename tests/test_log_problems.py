"""The problems/ datasets (committed: missing ones are a failure) are valid, and scripts/make_problems.py builds
them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from qpbench_husky.log.reader import open_dataset
from qpbench_husky.log.validate import validate_dataset

REPO = Path(__file__).resolve().parent.parent
SHIPPED = sorted(p for p in (REPO / "problems").glob("*-*") if p.is_dir())
#: The datasets the repository ships (problems/README.md): each one must be there.
EXPECTED = {f"{s}-{f}" for s in ("beam", "push", "trot") for f in ("dense", "sparse")}
#: "a few MiB in total"
SIZE_BUDGET_BYTES = 8 * 2**20


def test_shipped_datasets_are_valid_and_small() -> None:
    assert {p.name for p in SHIPPED} >= EXPECTED, "problems/ lacks committed datasets"
    total = 0
    for path in SHIPPED:
        report = validate_dataset(path)
        assert report.ok, (path, report.error, report.invalid[:3])
        assert report.complete and report.n_instances > 0
        total += sum(f.stat().st_size for f in path.iterdir())
        scenario, formulation = path.name.split("-", 1)
        meta = open_dataset(path).metadata
        assert meta["dataset"]["run_options"]["formulation"] == formulation
        assert meta["dataset"]["scenario"] == scenario
    assert total < SIZE_BUDGET_BYTES


@pytest.mark.slow
def test_make_problems_builds_valid_datasets(tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, str(REPO / "scripts" / "make_problems.py"), "--out", str(tmp_path),
                             "--scenarios", "trot", "--duration", "0.5", "--every", "5", "--json"],
                            capture_output=True, text=True, timeout=300,
                            env=dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1"))
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(result.stdout)
    assert summary["all_valid"] and [d["dataset"] for d in summary["datasets"]] == ["trot-dense", "trot-sparse"]
    for entry in summary["datasets"]:
        dataset = open_dataset(tmp_path / entry["dataset"])
        # 0.5 s at 100 Hz = 50 MPC steps, every 5th kept: steps 0, 5, ..., 45.
        assert [i.meta["step_index"] for i in dataset.iter_instances()] == list(range(0, 50, 5))
        assert dataset.metadata["compacted"]["every"] == 5
        assert all(i.meta["status"] == "solved" for i in dataset.iter_instances())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no leftover temporaries
