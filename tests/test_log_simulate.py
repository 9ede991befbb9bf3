"""`qpbench-husky simulate ... --log DIR` logs every MPC QP of the run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qpbench_husky.log.reader import open_dataset
from qpbench_husky.log.validate import validate_problem


@pytest.mark.slow
def test_simulate_log_writes_every_mpc_qp(tmp_path: Path) -> None:
    exe = Path(sys.executable).parent / "qpbench-husky"
    result = subprocess.run([str(exe), "simulate", "trot", "--duration", "0.5", "--log", str(tmp_path / "log"),
                             "--json"], capture_output=True, text=True, timeout=300,
                            env=dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1"))
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(result.stdout)
    dataset = open_dataset(tmp_path / "log")
    assert dataset.complete
    # MPC at 100 Hz for 0.5 s: 50 steps, one QP each, numbered 0..49 at t = k * 10 ms.
    instances = list(dataset.iter_instances())
    assert [i.meta["step_index"] for i in instances] == list(range(50))
    assert np.allclose([i.meta["t_s"] for i in instances], 0.01 * np.arange(50))
    assert dataset.metadata["dataset"]["run_options"]["scenario"] == "trot"
    assert dataset.metadata["dataset"]["scenario"] == "trot"
    for inst in instances:
        assert validate_problem(inst.problem) == []
        assert inst.meta["scenario"] == "trot" and inst.meta["solver"] == summary["solver"]
        if inst.meta["status"] == "solved":
            # The stored in-loop solution is checked against the stored problem, not trusted.
            assert inst.solution.primal_residual() < 1e-6
