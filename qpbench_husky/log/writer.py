"""Crash-safe streaming writer of QP instances: the controller's per-step hook.

Instances are buffered in memory and written as one Parquet file per chunk (``chunk_instances``
rows, 100 = 1 s of sim time at 100 Hz; a chunk is also closed once it spans ``max_chunk_sim_s``
of sim time). Each chunk is written to a hidden temporary file and renamed into place, so a
SIGKILL at any moment leaves every earlier chunk intact and loses at most the chunk in memory
(fewer than ``chunk_instances`` instances, < 1 s of sim time by default).
The dataset-level metadata is written (atomically) when the logger opens; ``close()`` adds a
manifest, whose absence tells a reader the run did not end cleanly.

Layer: log.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import qpsolvers
import scipy.sparse as spa

from ..atomic import atomic_write, atomic_write_text
from ..controller.types import SolveOutcome, StepMeta
from ..envinfo import environment_metadata
from ..errors import DatasetError, InputError, QpbenchError
from .encode import RowBuffer
from .format import (
    CHECKSUM_KEY,
    DATASET_META_FILE,
    FORMAT_NAME,
    MANIFEST_FILE,
    PARQUET_METADATA_KEY,
    SCHEMA_VERSION,
    chunk_checksum,
    chunk_file_name,
    to_jsonable,
)

__all__ = ["InstanceLogger", "prepare_log_directory", "DEFAULT_CHUNK_INSTANCES"]

_log = logging.getLogger(__name__)

#: 100 MPC steps = 1 s of sim time at the MPC's 100 Hz: what a crash may lose at most.
DEFAULT_CHUNK_INSTANCES = 100


class InstanceLogger:
    """Append every MPC QP of one closed-loop run to the dataset directory ``out_dir``.

    Use as a ``StepHook`` (``logger(problem, outcome, meta)``), then ``close()`` it, or use it as
    a context manager. ``dataset_meta`` (robot and controller parameters, seed, scenario...) must
    be JSON-serialisable after :func:`~qpbench_husky.log.format.to_jsonable`; the logger adds the
    schema version and :func:`~qpbench_husky.envinfo.environment_metadata`.

    ``out_dir`` must not exist or be empty: one dataset per directory. ``compression`` is a
    Parquet codec name. None by default: on the condensed MPC's QPs snappy doubled the cost of
    writing a chunk (54 vs 28 us of CPU per instance) and zstd quadrupled it, which would break
    the 10 % budget of the closed loop; ``compact.compact_dataset`` recompresses a finished log
    (zstd: ~3x smaller).
    A SIGKILL cannot tear a renamed file (the kernel holds its pages); ``fsync=True`` also
    flushes each chunk to the disk before the rename, against power loss, at ~1-3 ms a chunk.

    Writes are synchronous by default, so a crash loses only the instances not yet in a chunk
    file: fewer than ``chunk_instances``. ``background=True`` writes each chunk in a worker thread
    (at most one in flight; a write error is raised at the next chunk or at ``close``). That
    moves the Parquet encoding off the caller's thread when a core is free, but then a crash
    during a write also loses the instances logged while it runs: up to one chunk plus those.
    ``warm_up=False`` skips encoding a throw-away row at setup (done so that a control loop's first
    chunk flush does not pay pyarrow's first-use cost): for writers outside a loop, e.g. ``import``.
    """

    def __init__(self, out_dir: str | Path, dataset_meta: dict[str, Any],
                 chunk_instances: int = DEFAULT_CHUNK_INSTANCES, *, max_chunk_sim_s: float | None = 1.0,
                 compression: str = "none", fsync: bool = False, background: bool = False,
                 warm_up: bool = True) -> None:
        if chunk_instances < 1:
            raise InputError(f"chunk_instances must be at least 1, got {chunk_instances}")
        self.out_dir = Path(out_dir)
        self.chunk_instances = int(chunk_instances)
        self.max_chunk_sim_s = max_chunk_sim_s
        self.compression = compression
        self.fsync = fsync
        self._buffer = RowBuffer()
        self._chunks: list[dict[str, Any]] = []
        self._chunk_t0_s: float | None = None
        self._n_written = 0
        self._n_chunks_started = 0
        self._closed = False
        self._write_time_s = 0.0
        self._background_time_s = 0.0
        self._pending: Future[None] | None = None
        self._prepare_directory()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="instance-log") if background else None
        try:
            meta_json = to_jsonable(dataset_meta)
        except TypeError as exc:
            raise InputError(f"dataset metadata: {exc}") from None
        self.metadata: dict[str, Any] = {
            "format": FORMAT_NAME,
            "schema_version": SCHEMA_VERSION,
            "created_unix_s": time.time(),
            "chunk_instances": self.chunk_instances,
            "dataset": meta_json,
            "environment": environment_metadata(),
        }
        atomic_write_text(self.out_dir / DATASET_META_FILE,
                          json.dumps(self.metadata, indent=1, sort_keys=True), fsync=fsync)
        # Each chunk carries the schema version and the dataset block too, so one chunk file is a
        # readable dataset on its own (e.g. when copied elsewhere).
        self._parquet_kv = {PARQUET_METADATA_KEY: json.dumps(
            {"format": FORMAT_NAME, "schema_version": SCHEMA_VERSION, "dataset": meta_json},
            sort_keys=True).encode()}
        if warm_up:  # a writer outside a control loop (import) has no first flush to protect
            self._warm_up()

    def _warm_up(self) -> None:
        """Encode and write one throw-away row in memory now, at setup: pyarrow imports pandas and
        initialises its codec on first use (~0.15 s here), which would otherwise stall the first
        chunk flush in the middle of the closed loop."""
        rng = np.random.default_rng(0)
        probe = RowBuffer()
        probe.append("warm-up", qpsolvers.Problem(np.eye(2), rng.standard_normal(2), G=spa.eye(1, 2, format="csc"),
                                                  h=np.ones(1)))
        self._write_parquet(probe.to_table(), pa.BufferOutputStream())

    def _prepare_directory(self) -> None:
        prepare_log_directory(self.out_dir)

    # -- the hook -------------------------------------------------------------------------------

    def __call__(self, problem: qpsolvers.Problem, outcome: SolveOutcome, meta: StepMeta) -> None:
        """Log one MPC step (the ``StepHook`` signature). The id is ``<run_id>-<step:06d>``."""
        self.append(problem, outcome, meta, instance_id=f"{meta.run_id}-{meta.step_index:06d}")

    def append(self, problem: qpsolvers.Problem, outcome: SolveOutcome | None = None,
               meta: StepMeta | None = None, *, instance_id: str, source_name: str | None = None,
               labels: Mapping[str, Any] | None = None) -> None:
        """Log one instance; ``outcome`` and ``meta`` may be None (e.g. imported foreign problems),
        ``labels`` sets metadata columns directly (e.g. ``{"scenario": "lipm"}`` for an import)."""
        if self._closed:
            raise QpbenchError(f"{self.out_dir}: instance logger is closed")
        t_s = meta.t_s if meta is not None else None
        # The buffer never spans max_chunk_sim_s of sim time: close the chunk before this instance
        # if it would (e.g. at 50 Hz, 50 instances per chunk rather than 100).
        if (self.max_chunk_sim_s is not None and t_s is not None and self._chunk_t0_s is not None
                and t_s - self._chunk_t0_s >= self.max_chunk_sim_s - 1e-9):
            self.flush()
        try:
            self._buffer.append(instance_id, problem, outcome, meta, source_name, labels)
        except (TypeError, ValueError) as exc:
            raise InputError(f"instance {instance_id}: cannot log problem ({exc})") from None
        if t_s is not None and self._chunk_t0_s is None:
            self._chunk_t0_s = t_s
        if len(self._buffer) >= self.chunk_instances:
            self.flush()

    def flush(self) -> None:
        """Close the current chunk: encode the buffered instances and write them as one chunk file
        (in the background writer thread if there is one). Nothing if the buffer is empty."""
        if len(self._buffer) == 0:
            return
        start = time.perf_counter()
        table = self._buffer.to_table()  # copies: the buffer can be reused at once
        self._buffer.clear()
        self._chunk_t0_s = None
        name = chunk_file_name(self._n_chunks_started)
        self._n_chunks_started += 1
        if self._executor is None:
            self._write_chunk(table, name)
        else:
            self._wait_for_writer()  # at most one chunk in flight
            self._pending = self._executor.submit(self._write_chunk, table, name)
        self._write_time_s += time.perf_counter() - start

    def _write_chunk(self, table: pa.Table, name: str) -> None:
        start = time.perf_counter()
        try:
            atomic_write(self.out_dir / name, lambda tmp: self._write_parquet(table, tmp), fsync=self.fsync)
        except OSError as exc:
            raise DatasetError(f"{self.out_dir / name}: cannot write chunk ({exc})") from exc
        steps = table.column("step_index").drop_null()
        self._chunks.append({"file": name, "n_instances": table.num_rows,
                             "first_step": steps[0].as_py() if len(steps) else None,
                             "last_step": steps[-1].as_py() if len(steps) else None})
        self._n_written += table.num_rows
        if self._executor is not None:
            self._background_time_s += time.perf_counter() - start
        _log.debug("%s: wrote %s (%d instances)", self.out_dir, name, table.num_rows)

    def _wait_for_writer(self) -> None:
        """Wait for the chunk in flight; re-raise its write error here, in the caller's thread."""
        if self._pending is not None:
            pending, self._pending = self._pending, None
            pending.result()

    def _write_parquet(self, table: pa.Table, where: Path | pa.NativeFile) -> None:
        # One row group per chunk: the reader's unit of lazy loading. No dictionary encoding:
        # measured slower and larger on MPC matrices. Statistics only where the reader uses them
        # (skipping row groups by step range).
        pq.write_table(table.replace_schema_metadata(self._parquet_kv), where, row_group_size=max(1, table.num_rows),
                       compression=self.compression, use_dictionary=False, write_statistics=["step_index", "t_s"])

    def close(self, error: str | None = None) -> None:
        """Flush, wait for the writer, write the manifest. Idempotent. ``error`` records why a run
        ended early."""
        if self._closed:
            return
        self._closed = True
        try:
            self.flush()
            self._wait_for_writer()
        finally:
            if self._executor is not None:
                self._executor.shutdown(wait=True)
        # Checksums of the files as they are on disk, taken at close rather than per chunk: hashing
        # costs ~10 % of the logging time, which the closed loop's budget has no room for, and a
        # killed run has no manifest to hold them anyway.
        for chunk in self._chunks:
            try:
                chunk[CHECKSUM_KEY] = chunk_checksum(self.out_dir / chunk["file"])
            except OSError as exc:
                raise DatasetError(f"{self.out_dir / chunk['file']}: cannot read back chunk ({exc})") from exc
        manifest = {"format": FORMAT_NAME, "schema_version": SCHEMA_VERSION, "complete": True,
                    "n_instances": self._n_written, "chunks": self._chunks, "closed_unix_s": time.time(),
                    "ended_with_error": error, "write_time_s": self._write_time_s,
                    "background_write_time_s": self._background_time_s}
        atomic_write_text(self.out_dir / MANIFEST_FILE, json.dumps(manifest, indent=1), fsync=self.fsync)
        _log.info("%s: %d instances in %d chunks, %.3f s spent writing", self.out_dir, self._n_written,
                  len(self._chunks), self._write_time_s)

    # -- bookkeeping ----------------------------------------------------------------------------

    @property
    def write_time_s(self) -> float:
        """Wall time the caller's thread spent closing chunks (encoding, and writing unless in the
        background), seconds; excludes the per-step copying."""
        return self._write_time_s

    def __enter__(self) -> InstanceLogger:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        # The instances logged before an exception are valid data: keep them.
        self.close(error=None if exc is None else f"{exc_type.__name__ if exc_type else ''}: {exc}")


def prepare_log_directory(out_dir: Path) -> None:
    """Create ``out_dir`` for a new dataset; :class:`InputError` if that cannot be done or it is not
    empty (one dataset per directory)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out_dir}: cannot create log directory ({exc.strerror})") from None
    if not out_dir.is_dir():
        raise InputError(f"{out_dir}: not a directory")
    if any(out_dir.iterdir()):
        raise InputError(f"{out_dir}: log directory is not empty (one dataset per directory)")
