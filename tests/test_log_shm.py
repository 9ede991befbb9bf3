"""The shared-memory logger (the default of `simulate --log`): same bytes as the in-process logger,
crash-safe when the simulating process is killed, errors surface in the producer."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from qpbench_husky.errors import InputError
from qpbench_husky.log.reader import open_dataset
from qpbench_husky.log.shm_writer import SharedMemoryInstanceLogger
from qpbench_husky.log.synthetic import mpc_shaped_problem, mpc_step_meta, solved_outcome
from qpbench_husky.log.writer import InstanceLogger


def _steps(n: int, formulation: str):
    rng = np.random.default_rng(7)
    for k in range(n):
        problem = mpc_shaped_problem(rng, formulation)
        yield problem, solved_outcome(problem, rng), mpc_step_meta(rng, k, formulation=formulation)


@pytest.mark.parametrize("formulation", ["dense", "sparse"])
def test_shared_memory_logger_writes_what_the_in_process_logger_writes(tmp_path: Path, formulation: str) -> None:
    steps = list(_steps(230, formulation))
    # A small ring forces many wrap-arounds and waits for the writer.
    with SharedMemoryInstanceLogger(tmp_path / "shm", {"seed": 1}, ring_bytes=1 << 20, chunk_instances=64) as shm:
        for step in steps:
            shm(*step)
    with InstanceLogger(tmp_path / "ref", {"seed": 1}, chunk_instances=64) as ref:
        for step in steps:
            ref(*step)
    a = pq.read_table(tmp_path / "shm").sort_by("instance_id")
    b = pq.read_table(tmp_path / "ref").sort_by("instance_id")
    assert a.num_rows == b.num_rows == 230
    for name in a.column_names:
        assert a.column(name).equals(b.column(name)), name
    assert len(open_dataset(tmp_path / "shm")) == 230


def test_unusable_directory_fails_before_any_step(tmp_path: Path) -> None:
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "other.txt").write_text("x")
    with pytest.raises(InputError, match="not empty"):
        SharedMemoryInstanceLogger(tmp_path / "full", {})


def test_killing_the_producer_keeps_every_published_instance(tmp_path: Path) -> None:
    script = textwrap.dedent(f"""
        import sys, time, numpy as np
        sys.path.insert(0, {str(Path(__file__).resolve().parent.parent)!r})
        from qpbench_husky.log.shm_writer import SharedMemoryInstanceLogger
        from qpbench_husky.log.synthetic import mpc_shaped_problem, mpc_step_meta, solved_outcome
        if __name__ == "__main__":
            rng = np.random.default_rng(3)
            logger = SharedMemoryInstanceLogger(sys.argv[1], {{"seed": 3}}, chunk_instances=40)
            for k in range(100000):
                p = mpc_shaped_problem(rng)
                logger(p, solved_outcome(p, rng), mpc_step_meta(rng, k))
                print(k, flush=True)
                time.sleep(0.002)
    """)
    path = tmp_path / "producer.py"
    path.write_text(script)
    proc = subprocess.Popen([sys.executable, str(path), str(tmp_path / "ds")], stdout=subprocess.PIPE, text=True)
    published = -1
    deadline = time.monotonic() + 60
    while published < 150 and time.monotonic() < deadline:
        published = int(proc.stdout.readline())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    # The orphaned writer drains the ring, writes a last chunk and exits (no manifest).
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any((tmp_path / "ds").glob("chunk-*.parquet")):
        time.sleep(0.1)
    time.sleep(2.0)
    ds = open_dataset(tmp_path / "ds")
    steps = sorted(inst.meta["step_index"] for inst in ds.iter_instances())
    assert steps == list(range(len(steps)))      # nothing out of order or duplicated
    assert len(steps) >= published + 1           # every instance reported as logged was kept
    assert not (tmp_path / "ds" / "_manifest.json").exists()


def test_a_producer_that_never_closes_does_not_hang_and_loses_nothing(tmp_path: Path) -> None:
    script = textwrap.dedent(f"""
        import sys, numpy as np
        sys.path.insert(0, {str(Path(__file__).resolve().parent.parent)!r})
        from qpbench_husky.log.shm_writer import SharedMemoryInstanceLogger
        from qpbench_husky.log.synthetic import mpc_shaped_problem, mpc_step_meta, solved_outcome
        if __name__ == "__main__":
            rng = np.random.default_rng(0)
            logger = SharedMemoryInstanceLogger(sys.argv[1], {{}})
            for k in range(30):
                p = mpc_shaped_problem(rng)
                logger(p, solved_outcome(p, rng), mpc_step_meta(rng, k))
    """)
    path = tmp_path / "forgetful.py"
    path.write_text(script)
    subprocess.run([sys.executable, str(path), str(tmp_path / "ds")], check=True, timeout=60)
    assert len(open_dataset(tmp_path / "ds")) == 30
    assert (tmp_path / "ds" / "_manifest.json").exists()  # closed at interpreter exit


def test_wait_ready_returns_once_the_writer_consumes_and_reports_a_dead_writer(tmp_path: Path) -> None:
    from qpbench_husky.errors import DatasetError

    logger = SharedMemoryInstanceLogger(tmp_path / "ok", {"seed": 1})
    assert logger.wait_ready(timeout_s=60.0)
    assert logger._control[1] == 3  # ready: the writer has opened the dataset
    logger(*next(_steps(1, "dense")))
    logger.close()
    assert len(open_dataset(tmp_path / "ok")) == 1
    # a writer killed while it starts: the producer's wait says so instead of waiting forever
    dead = SharedMemoryInstanceLogger(tmp_path / "dead", {"seed": 1})
    dead._proc.kill()
    dead._proc.join()
    with pytest.raises(DatasetError, match="log writer died"):
        dead.wait_ready(timeout_s=60.0)
