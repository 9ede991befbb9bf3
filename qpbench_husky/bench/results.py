"""Replay results: one Parquet file per campaign, schema-versioned, written incrementally and atomically.

Layout for ``--out results.parquet``:

* ``results.parquet``: the compacted table (one row per finished cell);
* ``results.parquet.parts/part-<session>-<n>.parquet``: rows written since the last compaction.

Every file is written with :func:`qpbench_husky.atomic.atomic_write` (a temporary name in the same
directory moved into place with ``os.replace``), so a reader (or a process killed at any instant)
sees either the old file or the new one, never half of one. A campaign killed with SIGKILL therefore
loses at most the rows of its last unwritten part; rerunning the same command reads the main file
plus all parts, skips the cells it finds (by :data:`KEY_COLUMNS`) and runs the rest. Compaction
merges the parts into the main file (the later row wins for a duplicated key) and then deletes
exactly the parts it merged. Appending and compacting hold a file lock (``filelock``) so that two
processes never interleave them; a whole campaign holds :meth:`ResultsStore.exclusive`, so a second
identical run waits and then skips what the first one finished.

Layer: bench.

Each file's Parquet key-value metadata holds ``qpbench_husky.schema_version`` (files of another
version are refused), ``qpbench_husky.kind`` and ``qpbench_husky.sessions``: a JSON list, one entry
per run of the command (options, environment metadata, timer resolution, harness overhead, how it was
executed).

Layer: bench.
"""

from __future__ import annotations

import contextlib
import json
import logging
import re
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
from filelock import FileLock, Timeout

from ..atomic import atomic_write
from ..errors import DatasetError, InputError, OutputError, SchemaVersionError
from ..output import check_output_file, special_file
from .results_check import REPLAY_RULES, ValueRules, check_values, sessions_of

__all__ = ["SCHEMA_VERSION", "RESULTS_SCHEMA", "KEY_COLUMNS", "ResultsStore", "read_results", "check_results_output",
           "META_VERSION_KEY", "META_SESSIONS_KEY"]

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
META_VERSION_KEY = b"qpbench_husky.schema_version"
META_KIND_KEY = b"qpbench_husky.kind"
META_SESSIONS_KEY = b"qpbench_husky.sessions"
KIND = "replay-results"

#: The columns that identify a cell; a rerun skips every key already present.
KEY_COLUMNS: tuple[str, ...] = ("dataset", "instance_id", "solver", "profile", "mode", "path")

_F64 = pa.float64()
_STR = pa.string()
_I64 = pa.int64()
_BOOL = pa.bool_()

#: Column, type. Times in seconds, residuals in the problem's units (``*_scaled``: dimensionless),
#: ``first_input_error_n`` in newtons.
RESULTS_SCHEMA = pa.schema([
    # cell key
    ("dataset", _STR), ("instance_id", _STR), ("solver", _STR), ("profile", _STR),
    ("mode", _STR),  # "cold" or "warm" (sequence replay, initvals = previous solution shifted)
    ("path", _STR),  # "qpsolvers" (solve_problem) or "native" (set up once, update per step)
    # instance
    ("run_id", _STR), ("scenario", _STR), ("formulation", _STR), ("horizon", _I64),
    ("block_size", _I64),  # MPC steps condensed per block (dense H, sparse 1, partial:B B)
    ("step_index", _I64), ("t_s", _F64), ("contact_mask", _STR),
    ("n_var", _I64), ("n_eq", _I64), ("n_ineq", _I64), ("has_box", _BOOL),
    # outcome
    ("outcome", _STR), ("found", _BOOL), ("reported_infeasible", _BOOL), ("status_text", _STR),
    ("error", _STR), ("validation_errors", _STR), ("tolerance", _F64),
    # timing
    ("timed", _BOOL), ("repeats", _I64), ("runtime_min_s", _F64), ("runtime_median_s", _F64),
    ("first_call_s", _F64), ("build_time_s", _F64), ("solve_time_s", _F64), ("setup_time_s", _F64),
    ("native_setup", _BOOL), ("native_update_kind", _STR),
    # adaptive repeats: the median's 95 % confidence half-width reached, relative; for a solver whose
    # settings are the same under several profiles, or that ignores warm starts, the profile and the
    # mode of the cell whose timed run this row shares
    ("runtime_ci_rel", _F64), ("timing_shared_with", _STR), ("timing_shared_mode", _STR),
    # accuracy (our KKT check on the symmetrised problem)
    ("primal_residual", _F64), ("dual_residual", _F64), ("duality_gap", _F64),
    ("dual_infeasibility", _F64), ("primal_residual_scaled", _F64), ("dual_residual_scaled", _F64),
    ("duality_gap_scaled", _F64), ("duals_estimated", _BOOL), ("cost", _F64),
    ("cost_error", _F64), ("first_input_error_n", _F64),
    ("reference_status", _STR), ("reference_cost", _F64), ("reference_solvers", _STR),
    ("reference_disagreement", _BOOL),
    # warm start
    ("warm_start", _STR), ("warm_from_instance", _STR),
    # execution
    ("session_id", _STR), ("backend", _STR), ("n_workers", _I64), ("worker_pid", _I64),
    ("order_in_instance", _I64), ("seed", _I64), ("finished_unix_s", _F64),
    # solution, for later analysis and for warm starts of a resumed sequence
    ("x", pa.list_(_F64)),
    # C paths (codegen, codegen-float32): solve time measured inside C, footprint of the compiled
    # solver (bytes of code and of static data, ``size``), heap use after setup (allocation shim)
    ("c_solve_time_s", _F64), ("code_size_bytes", _I64), ("data_size_bytes", _I64),
    ("allocates_after_setup", _BOOL),
    # target paths (target:NAME): exact instructions of the solver call on the emulated core, the
    # cycle model's low/high estimate and the time at the part's clock, the instruction-class mix
    # (JSON: class -> count), footprint from the link map and the firmware's heap/stack high-water
    # marks (bytes), the QP's data as the solver takes it, and for a float32 build whether any
    # double-precision code is linked in; the count and cycles up to the driver's phase mark (its
    # set-up: factorisation, transformation, data update); what the solver puts in flash (bytes)
    ("target_precision", _STR), ("target_clock_hz", _F64), ("target_instructions", _I64),
    ("target_cycles_low", _F64), ("target_cycles_high", _F64), ("target_time_low_s", _F64),
    ("target_time_high_s", _F64), ("target_instruction_mix", _STR), ("target_iterations", _I64),
    ("target_systick_instructions", _I64), ("target_code_bytes", _I64), ("target_const_bytes", _I64),
    ("target_static_ram_bytes", _I64), ("target_heap_peak_bytes", _I64), ("target_stack_peak_bytes", _I64),
    ("target_qp_data_bytes", _I64), ("target_double_routines", _BOOL), ("target_setup_instructions", _I64),
    ("target_setup_cycles_low", _F64), ("target_setup_cycles_high", _F64), ("target_flash_bytes", _I64),
])
#: How long an append or a compaction waits for another process's (seconds): compacting a large
#: results file takes a few seconds; much longer means a process is stuck holding the lock.
LOCK_TIMEOUT_S = 600.0
#: Nullable columns added after schema version 1 was first written: files without them are read
#: with the column null.
_LATER_COLUMNS = frozenset({"runtime_ci_rel", "timing_shared_with", "timing_shared_mode", "c_solve_time_s", "code_size_bytes",
                            "data_size_bytes", "allocates_after_setup", "block_size",
                            "planned_duration_s"}  # closed-loop results: a run's planned length
                           | {name for name in RESULTS_SCHEMA.names if name.startswith("target_")})
_PART_RE = re.compile(r"^part-[A-Za-z0-9_-]+-\d+\.parquet$")


def _file_metadata(path: Path, kind: str, schema_version: int) -> dict[bytes, bytes]:
    special = special_file(path)
    if special is not None:
        raise DatasetError(f"{path}: not a results file: it is {special}")
    try:
        meta = pq.read_metadata(path)
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"{path}: unreadable results file ({str(exc).splitlines()[0]})") from None
    kv = meta.metadata or {}
    if META_VERSION_KEY not in kv:
        raise DatasetError(f"{path}: not a qpbench-husky results file (no schema version)")
    try:
        version = int(kv[META_VERSION_KEY])
    except ValueError:
        raise SchemaVersionError(f"{path}: unreadable schema version {kv[META_VERSION_KEY]!r}") from None
    if version != schema_version:
        raise SchemaVersionError(f"{path}: results schema version {version} is not supported "
                                 f"(this code reads version {schema_version})")
    if kv.get(META_KIND_KEY, kind.encode()) != kind.encode():
        raise DatasetError(f"{path}: not a {kind} file ({kv[META_KIND_KEY].decode(errors='replace')!r})")
    return kv


def _merge_sessions(*lists: list[dict[str, Any]]) -> list[dict[str, Any]]:
    seen: dict[str, dict[str, Any]] = {}
    for sessions in lists:
        for s in sessions:
            seen.setdefault(str(s.get("session_id")), s)
    return list(seen.values())


def _lock_paths(path: Path) -> tuple[Path, Path]:
    """The append/compaction lock and the whole-campaign lock of the results at ``path``."""
    return path.with_name(f".{path.name}.lock"), path.with_name(f".{path.name}.campaign.lock")


def check_results_output(path: str | Path, kind: str = KIND, schema_version: int = SCHEMA_VERSION) -> None:
    """The output policy (:mod:`qpbench_husky.output`) for a results file about to be written or
    resumed, before anything exists: its folder exists or can be created and is no dataset; the
    file, its locks (opened with O_TRUNC: never through a link) and its parts folder are no links or
    special files; an existing file is results of ``kind`` and ``schema_version`` (anything else is
    never replaced). :class:`InputError` naming ``--out``; creates nothing."""
    path = Path(path)
    what = f"--out {path}"
    for file in (path, *_lock_paths(path)):
        check_output_file(file, what)
    parts = path.with_name(path.name + ".parts")
    if parts.is_symlink() or (parts.exists() and not parts.is_dir()):
        raise InputError(f"{what}: {parts} is not a directory of result parts")
    if path.exists():
        try:
            _file_metadata(path, kind, schema_version)
        except DatasetError as exc:  # never replaced, never appended to
            raise type(exc)(f"{what}: {exc}; it is left as it is") from None


class ResultsStore:
    """The results of one campaign at ``path`` (see the module docstring).

    ``schema``, ``kind``, ``key_columns`` and ``schema_version`` describe the table; the defaults
    are the replay's (:data:`RESULTS_SCHEMA`, ``replay-results``, :data:`KEY_COLUMNS`,
    :data:`SCHEMA_VERSION`); other results (e.g. closed-loop runs) pass their own, and their
    ``rules`` (:mod:`~qpbench_husky.bench.results_check`: every file read is checked against them).
    ``later_defaults`` names columns added to ``schema`` after files of it were written (key columns
    among them) with the value an older file's rows are read with. ``writable`` False opens for reading
    only (no writability check, no lock file created); a writable store needs its folder to exist and checks its files against the output policy
    (:func:`check_results_output`: an existing file not of its own kind is refused) before any lock
    exists.

    Appending a part and compacting hold a file lock (``.<name>.lock`` beside the file), so that
    several processes can share one store; :meth:`exclusive` serialises whole campaigns.
    """

    def __init__(self, path: str | Path, *, schema: pa.Schema = RESULTS_SCHEMA, kind: str = KIND,
                 key_columns: tuple[str, ...] = KEY_COLUMNS, schema_version: int = SCHEMA_VERSION,
                 writable: bool = True, rules: ValueRules = REPLAY_RULES,
                 later_columns: frozenset[str] = frozenset(),
                 later_defaults: Mapping[str, Any] | None = None) -> None:
        self.path = Path(path)
        self.parts_dir = self.path.with_name(self.path.name + ".parts")
        self.schema = schema
        self.kind = kind
        self.key_columns = tuple(key_columns)
        self.schema_version = int(schema_version)
        self.writable = writable
        self.rules = rules
        #: Nullable columns added to this schema after its version was first written (besides the
        #: replay's): a file without them reads them as null.
        self.later_columns = _LATER_COLUMNS | later_columns
        self.later_defaults = dict(later_defaults or {})
        missing = [k for k in self.key_columns if k not in schema.names]
        if missing:
            raise ValueError(f"key column {missing[0]!r} is not in the schema")
        if self.path.exists() and self.path.is_dir():
            where = f"--out {self.path}: is a directory, expected a .parquet file path" if writable else \
                f"{self.path}: is a directory, expected a results .parquet file"
            raise InputError(where)
        self._part_counter = 0
        if writable:
            if not self.path.absolute().parent.is_dir():
                raise InputError(f"--out {self.path}: directory {self.path.parent} does not exist")
            check_results_output(self.path, kind, schema_version)
        self._lock = FileLock(str(_lock_paths(self.path)[0]), timeout=LOCK_TIMEOUT_S)
        self._campaign_lock = FileLock(str(_lock_paths(self.path)[1]))

    def exists(self) -> bool:
        """True if the results file or any part of it is on disk."""
        return self.path.exists() or bool(self._part_files())

    # -- locking --------------------------------------------------------------------------------------

    def _locked(self) -> Any:
        """The append/compaction lock (nothing for a read-only store: it cannot create the lock file)."""
        return self._lock if self.writable else contextlib.nullcontext()

    @contextlib.contextmanager
    def exclusive(self) -> Iterator[None]:
        """Hold the store for one whole campaign: a second process running the same campaign on the
        same file waits here (with a warning) and then finds the first one's cells finished,
        instead of both running every cell."""
        try:
            self._campaign_lock.acquire(timeout=0)
        except Timeout:
            log.warning("%s: another process is writing these results; waiting for it to finish "
                        "(the cells it finishes will be skipped)", self.path)
            self._campaign_lock.acquire()
        try:
            yield
        finally:
            self._campaign_lock.release()

    # -- files ----------------------------------------------------------------------------------------

    def _part_files(self) -> list[Path]:
        if not self.parts_dir.is_dir():
            return []
        return sorted(p for p in self.parts_dir.iterdir() if _PART_RE.match(p.name))

    def _read_table(self, path: Path) -> tuple[pa.Table, list[dict[str, Any]]]:
        kv = _file_metadata(path, self.kind, self.schema_version)
        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowException) as exc:
            raise DatasetError(f"{path}: unreadable results file ({str(exc).splitlines()[0]})") from None
        missing = [f.name for f in self.schema if f.name not in table.column_names]
        required = [name for name in missing if name not in self.later_columns and name not in self.later_defaults]
        if required:
            raise DatasetError(f"{path}: results file lacks column {required[0]!r}")
        for name in missing:
            typ = self.schema.field(name).type
            fill = self.later_defaults.get(name)
            table = table.append_column(name, pa.nulls(table.num_rows, typ) if fill is None
                                        else pa.array([fill] * table.num_rows, type=typ))
        try:
            table = table.select(self.schema.names).cast(self.schema)
        except (pa.ArrowException, ValueError) as exc:
            raise DatasetError(f"{path}: a column has the wrong type ({str(exc).splitlines()[0]})") from None
        check_values(table, path, self.rules, self.key_columns)
        return table, sessions_of(kv, META_SESSIONS_KEY, path)

    def _write_table(self, table: pa.Table, path: Path, sessions: list[dict[str, Any]]) -> None:
        meta = {META_VERSION_KEY: str(self.schema_version).encode(), META_KIND_KEY: self.kind.encode(),
                META_SESSIONS_KEY: json.dumps(sessions, default=str).encode()}
        table = table.replace_schema_metadata(meta)
        try:
            atomic_write(path, lambda tmp: pq.write_table(table, tmp, compression="zstd"), fsync=False)
        except OSError as exc:
            raise OutputError(f"{path}: cannot write results ({exc.strerror or exc})") from None

    def _dedupe(self, table: pa.Table) -> pa.Table:
        """Keep the last row of every cell key."""
        if table.num_rows == 0:
            return table
        keys = list(zip(*(table.column(k).to_pylist() for k in self.key_columns)))
        last: dict[tuple[Any, ...], int] = {}
        for i, key in enumerate(keys):
            last[key] = i
        if len(last) == table.num_rows:
            return table
        return table.take(pa.array(sorted(last.values())))

    def _load_files(self, files: list[Path]) -> tuple[pa.Table, list[dict[str, Any]]]:
        tables: list[pa.Table] = []
        sessions: list[list[dict[str, Any]]] = []
        for f in files:
            table, sess = self._read_table(f)
            tables.append(table)
            sessions.append(sess)
        if not tables:
            return self.schema.empty_table(), []
        return self._dedupe(pa.concat_tables(tables)), _merge_sessions(*sessions)

    def _current_files(self) -> list[Path]:
        return ([self.path] if self.path.exists() else []) + self._part_files()

    # -- the API --------------------------------------------------------------------------------------

    def load(self) -> tuple[pa.Table, list[dict[str, Any]]]:
        """Every finished row (main file plus parts, deduplicated) and every session recorded."""
        with self._locked():
            return self._load_files(self._current_files())

    def finished_keys(self) -> set[tuple[str, ...]]:
        """Keys (``key_columns``) of every cell already recorded."""
        table, _ = self.load()
        return set(zip(*(table.column(k).to_pylist() for k in self.key_columns))) if table.num_rows else set()

    def append(self, rows: Iterable[Mapping[str, Any]], session: Mapping[str, Any]) -> int:
        """Write ``rows`` as a new part file (atomically); returns the number of rows written.
        :class:`~qpbench_husky.errors.OutputError` if the file system refuses the write."""
        names = frozenset(self.schema.names)
        clean = []
        for row in rows:
            unknown = set(row) - names
            if unknown:
                raise ValueError(f"unknown results column(s) {sorted(unknown)}")
            clean.append(dict(row))
        if not clean:
            return 0
        table = pa.Table.from_pylist(clean, schema=self.schema)
        with self._lock:
            try:
                self.parts_dir.mkdir(exist_ok=True)
            except OSError as exc:
                raise OutputError(f"{self.parts_dir}: cannot write results ({exc.strerror or exc})") from None
            self._part_counter += 1
            name = f"part-{session['session_id']}-{self._part_counter:06d}.parquet"
            self._write_table(table, self.parts_dir / name, [dict(session)])
        return len(clean)

    def compact(self, session: Mapping[str, Any] | None = None) -> int:
        """Merge the parts into the main file (atomically), then delete exactly the parts merged
        (one written meanwhile by another process stays for the next compaction); returns the row
        count of the main file."""
        with self._lock:
            files = self._current_files()
            table, sessions = self._load_files(files)
            if session is not None:
                sessions = _merge_sessions(sessions, [dict(session)])
            self._write_table(table, self.path, sessions)
            for p in files:
                if p != self.path:
                    p.unlink(missing_ok=True)
            if self.parts_dir.is_dir():
                # Under the lock no append is in progress: a temporary here was left by a writer killed
                # mid-write.
                for stale in self.parts_dir.glob(".*.tmp"):
                    stale.unlink(missing_ok=True)
                try:
                    self.parts_dir.rmdir()
                except OSError:
                    log.debug("%s not empty; left in place", self.parts_dir)  # pragma: no mutate (docs/MUTATION.md)
        return table.num_rows


def read_results(path: str | Path) -> tuple[Any, list[dict[str, Any]]]:
    """Results as a pandas DataFrame (main file plus any parts) and the recorded sessions."""
    path = Path(path)
    store = ResultsStore(path, writable=False)
    if not store.exists():
        raise DatasetError(f"{path}: no such results file")
    table, sessions = store.load()
    return table.to_pandas(), sessions
