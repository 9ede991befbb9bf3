"""One replay campaign end to end: load datasets, skip finished cells, run, write, summarise.

This is the library behind ``qpbench-husky replay``; it logs, never prints (progress goes to a tqdm
bar on stderr when asked).

Layer: bench.
"""

from __future__ import annotations

import dataclasses
import logging
import time
import uuid
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..envinfo import environment_metadata
from ..errors import DatasetError, InputError, OutputError
from ..execution import check_scheduler, check_workers, child_environment
from ..outcomes import ANSWERED_OUTCOMES
from ..threads import THREAD_ENV_VARS
from .execute import run_local
from .plan import CampaignConfig, Chunk, all_cells, plan_chunks
from .results import KEY_COLUMNS, ResultsStore
from .sources import Source, load_source
from .summary import SGM_SHIFT_S, summarize
from .timing import harness_overhead_s, timer_resolution_s
from .worker import close_prestarted, local_children, prestart_workers

__all__ = ["ReplayReport", "replay", "FLUSH_INTERVAL_S"]

log = logging.getLogger(__name__)

#: Rows are written as a new part file at least this often (seconds); a SIGKILL loses at most this much.
FLUSH_INTERVAL_S = 2.0


@dataclass
class ReplayReport:
    """What a campaign did. ``summary`` is :func:`~qpbench_husky.bench.summary.summarize` of the whole
    results file (this session's rows and earlier ones)."""

    out: str
    session: dict[str, Any]
    n_cells_planned: int
    n_cells_skipped: int
    n_rows_written: int
    wall_time_s: float
    summary: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """JSON-serialisable form (the ``--json`` output)."""
        return {"out": self.out, "n_cells_planned": self.n_cells_planned, "n_cells_skipped": self.n_cells_skipped,
                "n_rows_written": self.n_rows_written, "wall_time_s": self.wall_time_s,
                "execution": self.session["execution"], "timer": self.session["timer"],
                "sgm_shift_s": SGM_SHIFT_S, "solvers": self.summary}


class _Writer:
    """Buffers rows and writes a part file every :data:`FLUSH_INTERVAL_S` seconds."""

    def __init__(self, store: ResultsStore, session: dict[str, Any], progress: Any) -> None:
        self.store = store
        self.session = session
        self.progress = progress
        self.buffer: list[dict[str, Any]] = []
        self.last_flush = time.monotonic()
        self.written = 0
        #: the write failure that stopped the run; nothing more is written after one
        self.error: OutputError | None = None

    def __call__(self, rows: list[dict[str, Any]]) -> None:
        self.buffer.extend(rows)
        if self.progress is not None:
            self.progress.update(len(rows))
        if time.monotonic() - self.last_flush >= FLUSH_INTERVAL_S:
            self.flush()

    def flush(self) -> None:
        if self.error is not None:
            return
        try:
            self.written += self.store.append(self.buffer, self.session)
        except OutputError as exc:
            self.error = exc
            raise
        self.buffer = []
        self.last_flush = time.monotonic()


def _check_config(config: CampaignConfig) -> None:
    """Solver names, modes and paths of ``config``, checked before any cell runs (InputError)."""
    from ..solvers import check_solver
    from ..vocabulary import MODES, TARGET_PATH_PREFIX, check_choice
    from .paths import check_paths, is_extra_path, path_module
    from .worker_child import SOLVE_PATHS

    solvers, paths = config.solvers, config.paths
    check_choice("modes", "mode", config.modes, MODES)
    paths = check_paths("paths", paths)
    # Solvers with only a C build here (qoco) are valid names when a path that runs them is asked for.
    extra = {name for path in paths if is_extra_path(path)
             for name in path_module(path).supported_solvers(path, solvers)}
    for name in solvers:
        if name not in extra:
            check_solver(name, allow_test_solvers=True)
    for path in paths:
        if path not in SOLVE_PATHS and not is_extra_path(path):
            raise InputError(f"--paths: path {path!r} is not available here (available: {', '.join(SOLVE_PATHS)})")
        if path.startswith(TARGET_PATH_PREFIX) and not path_module(path).supported_solvers(path, solvers):
            raise InputError(f"--paths {path}: none of the solvers ({', '.join(solvers)}) has a target build "
                             "(daqp, osqp, qoco)")


def _prepare_extra_paths(config: CampaignConfig, loaded: Sequence[Source]) -> CampaignConfig:
    """Limit the cells of registered extra paths to the solvers they support, and let each path
    prepare (e.g. build its C code) for the formulations present, before any worker starts."""
    from .paths import is_extra_path, path_module

    limited = list(config.path_solvers)  # limits the caller set (e.g. qpsolvers only where no native path)
    shapes = sorted({(str(inst.meta.get("formulation")), int(inst.meta.get("horizon") or 0))
                     for source in loaded for inst in source.instances})
    for path in config.paths:
        if not is_extra_path(path):
            continue
        module = path_module(path)
        supported = tuple(module.supported_solvers(path, config.solvers))
        limited.append((path, supported))
        if supported:
            module.prepare(path, config, shapes)
        missing = sorted(set(config.solvers) - set(supported))
        if missing:
            log.info("no %s path for %s: no %s cells for them", path, ", ".join(missing), path)
    if limited:
        # Solvers known only to an extra path (e.g. qoco's C build) get no qpsolvers/native cells.
        import qpsolvers

        plain = tuple(s for s in config.solvers if ":" in s or s in qpsolvers.available_solvers)
        if len(plain) < len(config.solvers):
            given = dict(limited)
            limited = [entry for entry in limited if entry[0] not in ("qpsolvers", "native")]
            limited += [(p, tuple(s for s in plain if s in given.get(p, plain)))
                        for p in ("qpsolvers", "native") if p in config.paths]
    return dataclasses.replace(config, path_solvers=tuple(limited)) if limited else config


def _stored_warm_solutions(table: Any) -> dict[tuple[str, ...], np.ndarray]:
    """Recorded x of every warm cell that returned an answer, by cell key (seeds of a resumed sequence)."""
    out: dict[tuple[str, ...], np.ndarray] = {}
    if not table.num_rows:
        return out
    keys = zip(*(table.column(k).to_pylist() for k in KEY_COLUMNS))
    for key, outcome, x in zip(keys, table.column("outcome").to_pylist(), table.column("x").to_pylist()):
        if key[4] == "warm" and x is not None and outcome in ANSWERED_OUTCOMES:
            out[key] = np.asarray(x, dtype=float)
    return out


def _load_all(datasets: Sequence[str | Path], limit: int | None, every: int = 1) -> tuple[list[Source], list[str]]:
    """Readable datasets, and one message per unreadable one (or unreadable chunk of one); raises if
    none is readable. Warns about each incomplete dataset (its writer was killed or still runs)."""
    loaded: list[Source] = []
    unreadable: list[str] = []
    for path in datasets:
        try:
            source = load_source(path, limit, every)
        except DatasetError as exc:
            log.info("skipping unreadable dataset: %s", exc)
            unreadable.append(str(exc))
            continue
        if any(s.label == source.label for s in loaded):
            # Its cells would run twice under one key: two answers to one question in one file.
            log.warning("%s: the same dataset is given more than once; replayed once", path)
            continue
        loaded.append(source)
        if source.errors:  # replayed only in part
            unreadable.append(f"{path}: {len(source.errors)} chunks unreadable ({'; '.join(source.errors)})")
        if not source.complete:
            log.warning("%s: incomplete dataset (its writer did not close: killed or still running); "
                        "replaying the %d instances it holds", path, source.n_instances)
    if not loaded:
        raise DatasetError(unreadable[0] if len(unreadable) == 1 else "no dataset readable: " + "; ".join(unreadable))
    return loaded, unreadable


def replay(datasets: Sequence[str | Path], config: CampaignConfig, out: str | Path, n_workers: int = 1,
           scheduler: str | None = None, progress: bool = False, limit: int | None = None,
           options: dict[str, Any] | None = None, every: int = 1) -> ReplayReport:
    """Run (or resume) the replay campaign that writes ``out``.

    Cells already in ``out`` are skipped; new rows are written incrementally (see
    :mod:`~qpbench_husky.bench.results`) and compacted at the end.

    Parameters
    ----------
    datasets : sequence of str or Path
        Instance logs (``problems/`` datasets) or directories of qpsolvers ``.npz`` problems.
    config : CampaignConfig
        Solvers, profiles, modes, paths, timing policy and per-call timeout.
    out : str or Path
        The results Parquet file (created or resumed).
    n_workers : int
        Worker processes on this machine (each runs solvers in its own child process).
    scheduler : str or None
        Address of a dask scheduler to run chunks on instead of local workers.
    progress : bool
        Show a progress bar on stderr.
    limit : int or None
        Keep only the first ``limit`` instances of each dataset (after ``every``).
    every : int
        Keep every ``every``-th instance of each dataset, the first included (a long log thinned).
    options : dict or None
        Stored verbatim in the session record (the CLI passes its arguments).

    Returns
    -------
    ReplayReport
        Counts of cells run and skipped, wall time, and the per-group summary.

    Raises
    ------
    InputError
        For a bad solver name, path, worker count or limit, before any cell runs.
    DatasetError
        After the readable datasets were replayed and saved, naming the unreadable ones.
    """
    started = time.monotonic()
    check_workers(n_workers)
    if not (isinstance(config.seed, int) and 0 <= config.seed < 2**32):
        raise InputError(f"--seed must be a non-negative integer below 2**32, got {config.seed!r}")
    if not scheduler:
        # The children import their solvers while this process checks and loads the data.
        prestart_workers(local_children(n_workers))
    try:
        return _replay(datasets, config, out, n_workers, scheduler, progress, limit, options, started, every)
    finally:
        close_prestarted()  # those not taken: the run stopped early, or had nothing to run


def _replay(datasets: Sequence[str | Path], config: CampaignConfig, out: str | Path, n_workers: int,
            scheduler: str | None, progress: bool, limit: int | None, options: dict[str, Any] | None,
            started: float, every: int = 1) -> ReplayReport:
    _check_config(config)
    if scheduler:
        check_scheduler(scheduler)
    store = ResultsStore(out)
    if limit is not None and limit < 1:
        raise InputError(f"--limit must be >= 1, got {limit}")
    if not (isinstance(every, int) and not isinstance(every, bool) and every >= 1):
        raise InputError(f"--every must be an integer >= 1, got {every!r}")
    loaded, unreadable = _load_all(datasets, limit, every)
    with store.exclusive():  # a second identical campaign waits, then skips what this one finished
        return _run(store, loaded, unreadable, datasets, config, out, n_workers, scheduler, progress, options,
                    started)


def _run(store: ResultsStore, loaded: list[Source], unreadable: list[str], datasets: Sequence[str | Path],
         config: CampaignConfig, out: str | Path, n_workers: int, scheduler: str | None, progress: bool,
         options: dict[str, Any] | None, started: float) -> ReplayReport:
    if "native" in config.paths:
        from .native import NATIVE_BACKENDS

        config = dataclasses.replace(config, native_solvers=tuple(s for s in config.solvers if s in NATIVE_BACKENDS))
        missing = sorted(set(config.solvers) - set(config.native_solvers or ()))
        if missing:
            log.info("no native backend for %s: no native cells for them", ", ".join(missing))
    config = _prepare_extra_paths(config, loaded)
    table, _ = store.load()
    finished = set(zip(*(table.column(k).to_pylist() for k in KEY_COLUMNS))) if table.num_rows else set()
    stored_x = _stored_warm_solutions(table) if "warm" in config.modes else {}
    chunks: list[Chunk] = plan_chunks([(s.label, s.instances) for s in loaded], config, finished, stored_x)
    n_planned = sum(c.n_cells for c in chunks)
    n_total = sum(len(s.instances) for s in loaded) * len(all_cells(config))
    backend = "dask" if scheduler else "local"
    session: dict[str, Any] = {
        "session_id": uuid.uuid4().hex[:12], "started_unix_s": time.time(), "options": options or {},
        "config": asdict(config),
        "execution": {"backend": backend, "n_workers": n_workers if not scheduler else None,
                      "scheduler": scheduler, "timing": config.timing},
        # what every worker process runs with, whatever this process's environment says
        "worker_thread_env": {var: child_environment()[var] for var in THREAD_ENV_VARS},
        "timer": {**timer_resolution_s(), "harness_overhead_s": harness_overhead_s()},
        "environment": environment_metadata(),
        # what was read: an incomplete dataset (writer killed) or invalid instances stay visible here
        "datasets": [{"dataset": s.label, "n_instances": s.n_instances, "n_replayed": len(s.instances),
                      "complete": s.complete, "n_invalid": sum(1 for i in s.instances if i.invalid),
                      "unreadable": s.errors} for s in loaded],
    }
    execution = {"session_id": session["session_id"], "backend": backend,
                 "n_workers": n_workers if not scheduler else None}
    log.info("%d cells planned, %d already done", n_planned, n_total - n_planned)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_planned, unit="cell", desc="replay", leave=False)
    writer = _Writer(store, session, bar)
    try:
        _execute(chunks, config, n_workers, scheduler, writer, execution, session)
    except OutputError as exc:
        raise OutputError(f"{exc}; the {writer.written} cells saved before it (and all earlier results) are kept: "
                          "rerun the same command to resume") from None
    finally:
        if bar is not None:
            bar.close()
    session["finished_unix_s"] = time.time()
    try:
        store.compact(session)
    except OutputError as exc:  # every row is in its part file: nothing lost, the next run compacts
        raise OutputError(f"{exc}; all {writer.written} cells of this run are saved in {store.parts_dir}") from None
    if unreadable:
        # The readable data was replayed and is saved; now report the bad parts (exit 2).
        raise DatasetError(f"{len(unreadable)} of {len(datasets)} datasets not replayed (or only in part): "
                           + "; ".join(unreadable))
    df, _ = store.load()
    return ReplayReport(out=str(out), session=session, n_cells_planned=n_planned,
                        n_cells_skipped=n_total - n_planned, n_rows_written=writer.written,
                        wall_time_s=time.monotonic() - started, summary=summarize(df.to_pandas()))


def _execute(chunks: list[Chunk], config: CampaignConfig, n_workers: int, scheduler: str | None, writer: _Writer,
             execution: dict[str, Any], session: dict[str, Any]) -> None:
    """Run the chunks, handing rows to ``writer``; whatever finished is flushed even if the run stops."""
    try:
        if chunks:
            if scheduler:
                from .dask_backend import run_dask

                session["execution"].update(run_dask(chunks, config, scheduler, writer, execution))
            else:
                if config.timing and n_workers > 1:
                    log.warning("timing with %d workers: solver processes share cores, runtimes are "
                                "contended (use --no-timing, or one worker)", n_workers)
                run_local(chunks, config, n_workers, writer, execution)
    finally:
        writer.flush()  # a no-op after a write failure
