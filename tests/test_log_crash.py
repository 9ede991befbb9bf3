"""A writer killed with SIGKILL leaves every completed chunk readable and nothing partial."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from qpbench_husky.log.reader import open_dataset
from qpbench_husky.log.synthetic import mpc_shaped_problem

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")

CHUNK = 10

# Logs instance k built from default_rng(k), prints k once the hook returned, sleeps 1 ms (the
# "simulation"). With STALL_MID_WRITE set, the first chunk write stops half-way through the
# temporary file and announces it, so the parent can kill it exactly there.
CHILD = r"""
import os, sys, time
import numpy as np
import pyarrow.parquet as pq
from qpbench_husky.log import writer
from qpbench_husky.log.synthetic import mpc_shaped_problem, mpc_step_meta, solved_outcome

if os.environ.get("STALL_MID_WRITE"):
    real_write = pq.write_table
    def stalled_write(table, where, **kwargs):
        real_write(table, where, **kwargs)
        if not isinstance(where, (str, os.PathLike)):
            return  # the logger's in-memory warm-up write at open
        size = os.path.getsize(where)
        with open(where, "r+b") as handle:
            handle.truncate(size // 2)
        print("MIDWRITE", flush=True)
        time.sleep(60)
    writer.pq.write_table = stalled_write

logger = writer.InstanceLogger(sys.argv[1], {"seed": 0}, chunk_instances=int(sys.argv[2]))
for k in range(100000):
    rng = np.random.default_rng(k)
    problem = mpc_shaped_problem(rng, "dense" if k % 2 else "sparse")
    logger(problem, solved_outcome(problem, rng), mpc_step_meta(rng, k))
    print(k, flush=True)
    time.sleep(0.001)
"""


def run_and_kill(out: Path, kill_after_s: float | None, stall: bool = False) -> int:
    """Start the child, SIGKILL it after ``kill_after_s`` (or when it announces a stalled write);
    return the last step it reported as logged (-1 if none)."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    if stall:
        env["STALL_MID_WRITE"] = "1"
    # Unbuffered binary pipe: a buffered text reader would deliver lines late, in 8 KiB batches.
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(out), str(CHUNK)], stdout=subprocess.PIPE,
                            bufsize=0, env=env)
    last = -1
    assert proc.stdout is not None
    try:
        start = None
        for line in iter(proc.stdout.readline, b""):
            if line.startswith(b"MIDWRITE"):
                break
            last = int(line)
            start = start or time.monotonic()
            if kill_after_s is not None and time.monotonic() - start >= kill_after_s:
                break
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    # The pipe still holds what the child printed before it died: the true last logged step.
    for line in proc.stdout.read().split():
        if line.isdigit():
            last = int(line)
    proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    return last


def check_read_back(out: Path, last_reported: int) -> int:
    dataset = open_dataset(out)
    assert not dataset.complete  # no manifest: the run did not end cleanly
    n = len(dataset)
    assert n % CHUNK == 0, "only whole chunks may be visible"
    assert n >= last_reported + 1 - CHUNK, "lost more than one chunk"
    for k, inst in enumerate(dataset.iter_instances()):
        want = mpc_shaped_problem(np.random.default_rng(k), "dense" if k % 2 else "sparse")
        assert inst.meta["step_index"] == k
        assert np.asarray(inst.problem.q).tobytes() == want.q.tobytes()
        got_p = inst.problem.P.toarray() if hasattr(inst.problem.P, "toarray") else inst.problem.P
        want_p = want.P.toarray() if hasattr(want.P, "toarray") else want.P
        assert got_p.tobytes() == want_p.tobytes()
    # Plain pandas sees exactly the same rows (temporaries start with '.' and are skipped).
    if n:
        assert list(pd.read_parquet(out, columns=["step_index"])["step_index"]) == list(range(n))
    return n


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sigkill_at_random_moment(tmp_path: Path, seed: int) -> None:
    kill_after_s = float(np.random.default_rng(seed).uniform(0.05, 0.6))
    last = run_and_kill(tmp_path / "ds", kill_after_s)
    assert last >= 0
    check_read_back(tmp_path / "ds", last)


def test_sigkill_in_the_middle_of_a_chunk_write(tmp_path: Path) -> None:
    last = run_and_kill(tmp_path / "ds", None, stall=True)
    assert last == CHUNK - 2  # the write of chunk 0 starts inside the hook call of step CHUNK - 1
    leftovers = [p.name for p in (tmp_path / "ds").iterdir() if p.name.endswith(".tmp")]
    assert len(leftovers) == 1 and leftovers[0].startswith(".")  # the half-written temporary
    assert check_read_back(tmp_path / "ds", last) == 0
