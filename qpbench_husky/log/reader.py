"""Lazy reader of QP-instance datasets: one row group in memory at a time.

Layer: log. ``open_dataset(path)`` reads only metadata (``_dataset.json``, the manifest and every
chunk's Parquet footer, which also detects truncated chunks). ``Dataset.iter_instances`` then loads,
per row group, the few filter columns first and the matrices only of the rows that pass.
``Dataset.iter_checked`` also verifies each chunk's checksum (from the manifest) and yields an error
in place of each bad row or chunk instead of raising, so a caller can go on with the rest. A chunk
file that cannot be opened at all (truncated, noise, not ours) does not stop ``open_dataset``: it is
yielded as an :class:`UnreadableChunkError` in its place. A second instance under an id already
seen is yielded as a :class:`DuplicateInstanceError`. Every reader (``validate``, ``export``,
``replay``) sees the same errors at the same places.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import qpsolvers

from ..errors import DatasetError, InputError, SchemaVersionError
from ..output import special_file
from .decode import batch_columns, decode_meta, decode_problem
from .format import (
    CHECKSUM_KEY,
    CHUNK_PREFIX,
    DATASET_META_FILE,
    FILTER_COLUMNS,
    FORMAT_NAME,
    INSTANCE_SCHEMA,
    MANIFEST_FILE,
    OPTIONAL_COLUMNS,
    PARQUET_METADATA_KEY,
    SCHEMA_VERSION,
    chunk_checksum,
    read_json_file,
)

__all__ = ["Instance", "Dataset", "open_dataset", "parse_contact_mask", "ContactMaskLike", "RowDecodeError",
           "ChunkChecksumError", "UnreadableChunkError", "DuplicateInstanceError"]

_log = logging.getLogger(__name__)

#: A contact mask given as 4 booleans (FL, FR, RL, RR) or a string such as ``"1001"``.
ContactMaskLike = Sequence[bool] | np.ndarray | str


@dataclass(frozen=True)
class Instance:
    """One logged QP: the problem, its metadata (see :func:`~.decode.decode_meta`) and a unique id."""

    problem: qpsolvers.Problem
    meta: dict[str, Any]
    instance_id: str
    #: Set (to the reason) when the instance comes from a chunk that fails its checksum: it decodes,
    #: but its numbers are not the ones written. Only :meth:`Dataset.iter_checked` sets it.
    integrity_error: str | None = None

    @property
    def solution(self) -> qpsolvers.Solution | None:
        """The in-loop solver's stored solution, or None if the solve returned nothing."""
        if self.meta.get("x") is None:
            return None
        return qpsolvers.Solution(problem=self.problem, found=self.meta.get("found"), obj=self.meta.get("obj"),
                                  x=self.meta["x"], y=self.meta.get("y"), z=self.meta.get("z"),
                                  z_box=self.meta.get("z_box"))


class RowDecodeError(DatasetError):
    """One stored row cannot be turned into a problem (inconsistent arrays). ``meta`` is the row's
    metadata when that part decoded (else None)."""

    def __init__(self, path: Path, instance_id: str, reason: str, meta: dict[str, Any] | None = None) -> None:
        super().__init__(f"{path}: instance {instance_id}: {reason}")
        self.path = path
        self.instance_id = instance_id
        self.reason = reason
        self.meta = meta


class DuplicateInstanceError(RowDecodeError):
    """A row whose instance id an earlier row of the dataset already has: two answers to one key.
    ``occurrence`` counts from 2 (the first one is an ordinary instance)."""

    def __init__(self, path: Path, instance_id: str, occurrence: int, meta: dict[str, Any] | None = None) -> None:
        super().__init__(path, instance_id, f"duplicate instance id (occurrence {occurrence})", meta)
        self.occurrence = occurrence


class UnreadableChunkError(DatasetError):
    """A chunk file (or a row group of one) that cannot be read: truncated, noise, not ours. ``label``
    names it in place of the instances it held (``n_expected`` of them per the manifest, if known)."""

    def __init__(self, path: Path, reason: str, label: str | None = None, n_expected: int | None = None) -> None:
        held = "" if n_expected is None else f" ({n_expected} instances per the manifest)"
        super().__init__(f"{path}: unreadable chunk{held}: {reason}")
        self.path = path
        self.label = label or path.name
        self.reason = reason
        self.n_expected = n_expected


class ChunkChecksumError(DatasetError):
    """A chunk file's bytes do not match the checksum its manifest recorded: the file was altered
    or damaged after it was written."""

    def __init__(self, path: Path, expected: str, actual: str) -> None:
        super().__init__(f"{path}: chunk fails its checksum (sha256 {actual[:12]}..., the manifest says "
                         f"{expected[:12]}...): the file is corrupt")
        self.path = path


@dataclass(frozen=True)
class _Chunk:
    path: Path
    n_rows: int
    #: per row group: (n_rows, min step_index or None, max step_index or None)
    row_groups: tuple[tuple[int, int | None, int | None], ...]
    #: SHA-256 from the manifest; None when the manifest gives none (no manifest, older writer)
    checksum: str | None = None
    #: Why the file could not be opened (then it holds no readable row); None for a good chunk
    error: str | None = None
    #: Instances the manifest says the file holds (None when it does not say)
    n_expected: int | None = None

    def checksum_error(self) -> ChunkChecksumError | None:
        """The mismatch, if the file's bytes differ from the recorded checksum."""
        if self.checksum is None:
            return None
        actual = chunk_checksum(self.path)
        return None if actual == self.checksum else ChunkChecksumError(self.path, self.checksum, actual)


def parse_contact_mask(mask: ContactMaskLike) -> np.ndarray:
    """(4,) bool from 4 booleans or a 4-character string of 0/1; ``InputError`` otherwise."""
    if isinstance(mask, str):
        if len(mask) != 4 or set(mask) - {"0", "1"}:
            raise InputError(f"contact mask {mask!r} must be 4 characters of 0/1 (legs FL FR RL RR)")
        return np.array([c == "1" for c in mask])
    arr = np.asarray(mask)
    if arr.shape != (4,):
        raise InputError(f"contact mask must have 4 entries (FL FR RL RR), got shape {arr.shape}")
    return arr.astype(bool)


def _check_header(header: dict[str, Any], where: Path) -> int:
    if header.get("format") != FORMAT_NAME:
        raise DatasetError(f"{where}: not a qpbench-husky instance dataset (format {header.get('format')!r})")
    version = header.get("schema_version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise SchemaVersionError(f"{where}: schema version {version!r} is not an integer")
    if version > SCHEMA_VERSION or version < 1:
        raise SchemaVersionError(f"{where}: schema version {version} is not supported "
                                 f"(this code reads versions 1 to {SCHEMA_VERSION})")
    return version


def _open_chunk(path: Path, expect_header: bool) -> tuple[_Chunk, dict[str, Any]]:
    """Read a chunk's footer; ``DatasetError`` naming the file if it is empty, truncated, corrupt,
    foreign or of another schema, or not a file at all (a FIFO would block the read)."""
    kind = special_file(path)
    if kind is not None:
        raise DatasetError(f"{path}: not a chunk file: it is {kind}")
    try:
        parquet = pq.ParquetFile(path)
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"{path}: unreadable Parquet file ({str(exc).splitlines()[0]})") from None
    with parquet:
        kv = parquet.metadata.metadata or {}
        if PARQUET_METADATA_KEY not in kv:
            raise DatasetError(f"{path}: not a qpbench-husky instance file (no {PARQUET_METADATA_KEY.decode()} "
                               "metadata)")
        try:
            header = json.loads(kv[PARQUET_METADATA_KEY])
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise DatasetError(f"{path}: corrupt {PARQUET_METADATA_KEY.decode()} metadata") from None
        if not isinstance(header, dict):
            raise DatasetError(f"{path}: corrupt {PARQUET_METADATA_KEY.decode()} metadata")
        if expect_header:
            _check_header(header, path)
        schema = parquet.schema_arrow
        for field in INSTANCE_SCHEMA:
            if field.name not in schema.names and field.name in OPTIONAL_COLUMNS:
                continue  # a chunk written before the column existed
            if field.name not in schema.names or not schema.field(field.name).type.equals(field.type):
                raise DatasetError(f"{path}: column {field.name!r} is missing or has the wrong type")
        step_col = schema.get_field_index("step_index")
        groups = []
        for g in range(parquet.metadata.num_row_groups):
            rg = parquet.metadata.row_group(g)
            stats = rg.column(step_col).statistics
            has = stats is not None and stats.has_min_max
            groups.append((rg.num_rows, stats.min if has else None, stats.max if has else None))
        return _Chunk(path, parquet.metadata.num_rows, tuple(groups)), header


class Dataset:
    """A dataset opened by :func:`open_dataset`. Iterating never holds more than one row group
    (one chunk of the writer, 100 instances by default) of matrices in memory."""

    def __init__(self, path: Path, metadata: dict[str, Any], chunks: list[_Chunk],
                 manifest: dict[str, Any] | None) -> None:
        self.path = path
        #: ``_dataset.json`` content: format, schema_version, dataset (run metadata), environment.
        self.metadata = metadata
        #: ``_manifest.json`` content, None if the writer never closed (killed or still running).
        self.manifest = manifest
        self._chunks = chunks

    @property
    def schema_version(self) -> int:
        return int(self.metadata["schema_version"])

    @property
    def complete(self) -> bool:
        """True if the writer closed cleanly (the manifest exists)."""
        return self.manifest is not None

    @property
    def files(self) -> list[Path]:
        """The chunk files, in write order."""
        return [chunk.path for chunk in self._chunks]

    def __len__(self) -> int:
        """Instances in the readable chunks."""
        return sum(chunk.n_rows for chunk in self._chunks)

    @property
    def unreadable_chunks(self) -> list[Path]:
        """Chunk files that could not be opened (each yielded as an :class:`UnreadableChunkError`)."""
        return [chunk.path for chunk in self._chunks if chunk.error is not None]

    def check_not_empty(self) -> None:
        """``DatasetError`` saying so if the dataset holds no instance (nothing to validate, replay
        or export)."""
        if len(self) == 0:
            why = (f"its {MANIFEST_FILE} lists no chunk" if self.complete
                   else "no chunk was written before its writer stopped")
            raise DatasetError(f"{self.path}: empty dataset: no instances ({why})")

    def __repr__(self) -> str:
        return f"Dataset({str(self.path)!r}, {len(self)} instances, complete={self.complete})"

    def __iter__(self) -> Iterator[Instance]:
        return self.iter_instances()

    def iter_instances(self, scenario: str | Collection[str] | None = None,
                       step_range: tuple[int | None, int | None] | None = None,
                       contact_mask: ContactMaskLike | None = None) -> Iterator[Instance]:
        """Yield the instances that match every given filter, in write order, lazily.

        ``scenario``: a name or a collection of names. ``step_range``: ``(start, stop)``, half-open
        ``start <= step_index < stop``, either end None for open. ``contact_mask``: the current
        step's stance legs must equal it. Rows lacking a filtered field (imported problems have no
        step index or mask) do not match. A row whose arrays are inconsistent raises
        ``DatasetError`` naming it.
        """
        for item in self.iter_checked(scenario, step_range, contact_mask, verify=False):
            if isinstance(item, DatasetError):
                raise item
            yield item

    def iter_checked(self, scenario: str | Collection[str] | None = None,
                     step_range: tuple[int | None, int | None] | None = None,
                     contact_mask: ContactMaskLike | None = None, *,
                     verify: bool = True) -> Iterator[Instance | DatasetError]:
        """Like :meth:`iter_instances` but never raises for bad data: yields a
        :class:`RowDecodeError` in place of each undecodable row, a :class:`DuplicateInstanceError`
        in place of each row whose id came before, an :class:`UnreadableChunkError` for a chunk or
        row group that cannot be read, and carries on. With ``verify`` each chunk's bytes are
        checked against the manifest's checksum first; a mismatch yields a
        :class:`ChunkChecksumError`, then the chunk's instances with ``integrity_error`` set."""
        scenarios = None if scenario is None else ({scenario} if isinstance(scenario, str) else set(scenario))
        start, stop = step_range if step_range is not None else (None, None)
        mask = None if contact_mask is None else parse_contact_mask(contact_mask)
        filtering = scenarios is not None or step_range is not None or mask is not None
        seen: dict[str, int] = {}
        for chunk in self._chunks:
            if chunk.error is not None:
                yield UnreadableChunkError(chunk.path, chunk.error, n_expected=chunk.n_expected)
                continue
            integrity_error = None
            if verify:
                try:
                    mismatch = chunk.checksum_error()
                except OSError as exc:
                    yield UnreadableChunkError(chunk.path, exc.strerror or str(exc), n_expected=chunk.n_expected)
                    continue
                if mismatch is not None:
                    yield mismatch
                    integrity_error = f"{chunk.path.name} fails its checksum (the file is corrupt)"
            try:
                parquet = pq.ParquetFile(chunk.path)
            except (OSError, pa.ArrowException) as exc:
                yield UnreadableChunkError(chunk.path, f"unreadable Parquet file ({str(exc).splitlines()[0]})",
                                           n_expected=chunk.n_expected)
                continue
            with parquet:
                for g, (_, lo, hi) in enumerate(chunk.row_groups):
                    if (start is not None and hi is not None and hi < start) or (
                            stop is not None and lo is not None and lo >= stop):
                        continue  # the footer statistics rule the whole row group out
                    try:
                        rows = self._select_rows(parquet, g, scenarios, start, stop, mask) if filtering else None
                        if rows is not None and len(rows) == 0:
                            continue
                        table = parquet.read_row_group(g)
                    except (OSError, pa.ArrowException) as exc:
                        yield UnreadableChunkError(chunk.path, f"row group {g} unreadable ({str(exc).splitlines()[0]})",
                                                   label=f"{chunk.path.name}#row-group-{g}")
                        continue
                    if rows is not None:
                        table = table.take(pa.array(rows))
                    for item in self._decode_table(table, chunk.path, integrity_error):
                        if isinstance(item, (Instance, RowDecodeError)) and item.instance_id is not None:
                            instance_id = item.instance_id
                            seen[instance_id] = seen.get(instance_id, 0) + 1
                            if seen[instance_id] > 1:
                                item = DuplicateInstanceError(chunk.path, instance_id, seen[instance_id], item.meta)
                        yield item
                    del table  # drop this row group before reading the next

    @staticmethod
    def _select_rows(parquet: pq.ParquetFile, group: int, scenarios: set[str] | None, start: int | None,
                     stop: int | None, mask: np.ndarray | None) -> np.ndarray:
        cols = parquet.read_row_group(group, columns=list(FILTER_COLUMNS))
        keep = np.ones(cols.num_rows, dtype=bool)
        if scenarios is not None:
            keep &= np.array([s in scenarios for s in cols.column("scenario").to_pylist()], dtype=bool)
        if start is not None or stop is not None:
            steps = cols.column("step_index").to_pylist()
            keep &= np.array([s is not None and (start is None or s >= start) and (stop is None or s < stop)
                              for s in steps], dtype=bool)
        if mask is not None:
            masks = cols.column("contact_mask").to_pylist()
            keep &= np.array([m is not None and len(m) == 4 and bool(np.array_equal(m, mask)) for m in masks],
                             dtype=bool)
        return np.flatnonzero(keep)

    @staticmethod
    def _decode_table(table: pa.Table, path: Path, integrity_error: str | None) -> Iterator[Instance | DatasetError]:
        try:
            batches = table.to_batches()
            decoded = [(batch, batch_columns(batch)) for batch in batches]
        except (ValueError, TypeError, pa.ArrowException) as exc:
            yield UnreadableChunkError(path, f"undecodable columns ({str(exc).splitlines()[0]})")
            return
        for batch, cols in decoded:
            ids = cols["instance_id"]
            for i in range(batch.num_rows):
                meta = None
                try:
                    meta = decode_meta(cols, i)
                    problem = decode_problem(cols, i)
                except (ValueError, TypeError) as exc:  # ours, scipy's or json's refusal of the data
                    yield RowDecodeError(path, ids[i], str(exc), meta)
                    continue
                yield Instance(problem=problem, meta=meta, instance_id=ids[i], integrity_error=integrity_error)


def open_dataset(path: str | Path) -> Dataset:
    """Open a dataset directory (``_dataset.json`` plus ``chunk-*.parquet``) or one chunk file.

    Raises ``DatasetError`` naming the file if anything is missing, empty, truncated, corrupt or
    not ours, and ``SchemaVersionError`` for a schema version this code cannot read.
    """
    path = Path(path)
    if path.is_dir():
        return _open_directory(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file or directory")
    chunk, header = _open_chunk(path, expect_header=True)
    metadata = {"format": header["format"], "schema_version": header["schema_version"],
                "dataset": header.get("dataset", {})}
    return Dataset(path, metadata, [chunk], manifest={"complete": True, "single_file": True})


def _open_directory(path: Path) -> Dataset:
    meta_path = path / DATASET_META_FILE
    if not meta_path.is_file():
        raise DatasetError(f"{path}: not a qpbench-husky dataset (no {DATASET_META_FILE})")
    metadata = read_json_file(meta_path)
    _check_header(metadata, meta_path)
    manifest = read_json_file(path / MANIFEST_FILE) if (path / MANIFEST_FILE).exists() else None
    files = sorted(p for p in path.iterdir() if p.name.startswith(CHUNK_PREFIX) and p.suffix == ".parquet")
    if manifest is not None:
        listed = [c.get("file") for c in manifest.get("chunks", []) if isinstance(c, dict)]
        names = [name for name in listed if isinstance(name, str)]
        if len(names) != len(listed):
            raise DatasetError(f"{path / MANIFEST_FILE}: a chunk entry names no file")
        missing = sorted(set(names) - {p.name for p in files})
        if missing:
            raise DatasetError(f"{path / missing[0]}: listed in {MANIFEST_FILE} but missing")
    listed_chunks = [c for c in (manifest or {}).get("chunks", []) if isinstance(c, dict)]
    checksums = {c.get("file"): c.get(CHECKSUM_KEY) for c in listed_chunks}
    expected = {c.get("file"): c.get("n_instances") for c in listed_chunks}
    chunks = []
    for p in files:
        n_expected = expected.get(p.name) if isinstance(expected.get(p.name), int) else None
        try:
            chunk = _open_chunk(p, expect_header=True)[0]
        except SchemaVersionError:
            raise  # a newer format: nothing of it can be read
        except DatasetError as exc:  # this file only: the other chunks are still read
            chunk = _Chunk(p, 0, (), error=str(exc).removeprefix(f"{p}: "))
        chunks.append(dataclasses.replace(chunk, checksum=checksums.get(p.name), n_expected=n_expected))
    bad = [c for c in chunks if c.error is not None]
    if bad and len(bad) == len(chunks):
        raise DatasetError(f"{path}: no chunk is readable ({bad[0].path.name}: {bad[0].error})")
    if not bad and manifest is not None and manifest.get("n_instances") not in (None, sum(c.n_rows for c in chunks)):
        raise DatasetError(f"{path / MANIFEST_FILE}: lists {manifest.get('n_instances')} instances, "
                           f"chunks hold {sum(c.n_rows for c in chunks)}")
    if manifest is None:
        _log.info("%s: no %s: the writer did not close (crashed or still running)", path, MANIFEST_FILE)
    return Dataset(path, metadata, chunks, manifest)
