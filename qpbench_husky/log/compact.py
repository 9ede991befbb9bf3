"""Rewrite a dataset smaller: keep every k-th instance, recompress, re-chunk.

Rows are copied at the Arrow level (no decoding into problems and back), so every kept instance
is bit-identical to the original. Used to turn full closed-loop logs into the small canonical
datasets shipped in ``problems/`` (``scripts/make_problems.py``).

Layer: log.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ..atomic import UMASK, atomic_write, atomic_write_text
from ..errors import InputError
from .format import (
    CHECKSUM_KEY,
    DATASET_META_FILE,
    FORMAT_NAME,
    MANIFEST_FILE,
    PARQUET_METADATA_KEY,
    SCHEMA_VERSION,
    chunk_checksum,
    chunk_file_name,
)
from .reader import open_dataset

__all__ = ["compact_dataset"]

_log = logging.getLogger(__name__)


def compact_dataset(src: str | Path, dst: str | Path, *, every: int = 1, chunk_instances: int = 100,
                    compression: str = "zstd", compression_level: int | None = 9,
                    overwrite: bool = False) -> int:
    """Copy every ``every``-th instance of ``src`` (in write order, starting with the first) into a
    new dataset ``dst``; returns the number of instances kept.

    ``dst`` is built in a temporary sibling directory and renamed into place, so it either
    appears whole or not at all; with ``overwrite`` an existing ``dst`` is replaced.
    """
    if every < 1 or chunk_instances < 1:
        raise InputError(f"every and chunk_instances must be >= 1 (got {every}, {chunk_instances})")
    dataset = open_dataset(src)
    dst = Path(dst)
    if dst.exists() and not overwrite:
        raise InputError(f"{dst}: already exists")
    dst.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", dir=dst.parent))
    os.chmod(work, 0o777 & ~UMASK)  # mkdtemp makes 0700; the result is a data directory
    try:
        metadata = dict(dataset.metadata)
        metadata["compacted"] = {"from": str(Path(src)), "every": every, "source_instances": len(dataset),
                                 "source_complete": dataset.complete,
                                 "compression": compression, "unix_s": time.time()}
        atomic_write_text(work / DATASET_META_FILE, json.dumps(metadata, indent=1, sort_keys=True))
        kv = {PARQUET_METADATA_KEY: json.dumps({"format": FORMAT_NAME, "schema_version": SCHEMA_VERSION,
                                                "dataset": metadata.get("dataset", {})}, sort_keys=True).encode()}
        chunks: list[dict[str, Any]] = []
        pending: list[pa.Table] = []
        n_pending = 0
        index = 0  # position of the next source row in write order

        def flush() -> None:
            nonlocal pending, n_pending
            if not n_pending:
                return
            table = pa.concat_tables(pending).replace_schema_metadata(kv)
            name = chunk_file_name(len(chunks))
            atomic_write(work / name, lambda tmp: pq.write_table(
                table, tmp, row_group_size=table.num_rows, compression=compression,
                compression_level=compression_level, use_dictionary=False,
                write_statistics=["step_index", "t_s"]))
            steps = table.column("step_index").drop_null()
            chunks.append({"file": name, "n_instances": table.num_rows,
                           "first_step": steps[0].as_py() if len(steps) else None,
                           "last_step": steps[-1].as_py() if len(steps) else None,
                           CHECKSUM_KEY: chunk_checksum(work / name)})
            pending, n_pending = [], 0

        for path in dataset.files:
            with pq.ParquetFile(path) as parquet:
                for group in range(parquet.metadata.num_row_groups):
                    table = parquet.read_row_group(group)
                    keep = [i for i in range(table.num_rows) if (index + i) % every == 0]
                    index += table.num_rows
                    # Slices of at most what fits the current output chunk.
                    selected = table.take(pa.array(keep, type=pa.int64())) if keep else None
                    while selected is not None and selected.num_rows:
                        room = chunk_instances - n_pending
                        pending.append(selected.slice(0, room))
                        n_pending += min(room, selected.num_rows)
                        selected = selected.slice(room)
                        if n_pending >= chunk_instances:
                            flush()
        flush()
        n_kept = sum(c["n_instances"] for c in chunks)
        atomic_write_text(work / MANIFEST_FILE, json.dumps(
            {"format": FORMAT_NAME, "schema_version": SCHEMA_VERSION, "complete": True, "n_instances": n_kept,
             "chunks": chunks, "closed_unix_s": time.time(), "ended_with_error": None}, indent=1))
        if dst.exists():
            shutil.rmtree(dst)
        os.replace(work, dst)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    _log.info("%s: %d of %d instances kept in %s", src, n_kept, len(dataset), dst)
    return n_kept
