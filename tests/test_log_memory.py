"""Lazy reading: iterating a dataset holds one row group, not the dataset, in memory."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qpbench_husky.log.synthetic import mpc_shaped_problem, mpc_step_meta, solved_outcome
from qpbench_husky.log.writer import InstanceLogger

N_INSTANCES = 1500
# Dense MPC-sized instance: P 80x80 + G 140x80 + vectors, about 141 kB of float64.
BYTES_PER_INSTANCE = (80 * 80 + 140 * 80 + 80 * 4 + 140) * 8
#: Peak memory allowed while iterating: a few row groups' worth (one row group of 100 instances
#: is ~14 MB of matrices, held as Arrow buffers plus the decoded copies).
RSS_BOUND_BYTES = 64 * 2**20

# The RSS baseline is taken after the first instance: the first read also loads libraries and
# starts Arrow's thread pools (~100 MB here), a one-off cost unrelated to the dataset's size.
READER = r"""
import json, sys
import psutil
import pyarrow as pa
from qpbench_husky.log.reader import open_dataset
proc = psutil.Process()
instances = open_dataset(sys.argv[1]).iter_instances()
first = next(instances)
baseline = peak = proc.memory_info().rss
n = 1
checksum = float(first.problem.q[0])
for inst in instances:
    n += 1
    checksum += float(inst.problem.q[0])
    if n % 10 == 0:
        peak = max(peak, proc.memory_info().rss)
print(json.dumps({"n": n, "growth": peak - baseline, "checksum": checksum,
                  "arrow_peak": pa.default_memory_pool().max_memory()}))
"""


@pytest.mark.slow
def test_iterating_stays_within_memory_bound(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    # A handful of distinct problems, logged over and over: the data volume is what matters here.
    pool = [mpc_shaped_problem(rng, "dense") for _ in range(10)]
    expected_checksum = 0.0
    with InstanceLogger(tmp_path / "big", {"purpose": "memory test"}, fsync=False) as logger:
        for k in range(N_INSTANCES):
            problem = pool[k % len(pool)]
            logger(problem, solved_outcome(problem, rng), mpc_step_meta(rng, k))
            expected_checksum += float(problem.q[0])
    total = N_INSTANCES * BYTES_PER_INSTANCE
    assert total > 3 * RSS_BOUND_BYTES  # the bound would not hold if the reader loaded everything
    result = subprocess.run([sys.executable, "-c", READER, str(tmp_path / "big")], capture_output=True, text=True,
                            timeout=300, env=dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1"),
                            check=True)
    report = json.loads(result.stdout)
    assert report["n"] == N_INSTANCES
    assert report["checksum"] == pytest.approx(expected_checksum, rel=1e-12)
    assert report["growth"] < RSS_BOUND_BYTES, f"RSS grew {report['growth'] / 2**20:.0f} MiB"
    assert report["arrow_peak"] < RSS_BOUND_BYTES, f"Arrow held {report['arrow_peak'] / 2**20:.0f} MiB"
