"""An instance logger that keeps only a memory copy in the control loop.

Measured here, the in-process :class:`~qpbench_husky.log.writer.InstanceLogger` costs ~180 us per MPC
step in the closed loop (encoding rows, building Arrow tables, writing Parquet): 12-14 % of the beam
walk's wall time. A thread does not help (PyBullet holds the GIL while it steps), and a pipe to a
writer process costs more than it saves (a pipe write is ~90 us on this VM). So
:class:`SharedMemoryInstanceLogger` copies each step's arrays into a ring buffer in shared memory
(no system call, no pickling of arrays) and a writer process on the other core turns them back into
``(problem, outcome, meta)`` and feeds an ordinary ``InstanceLogger``.

Ring protocol: records ``[total_len u64][head_len u64][head: pickled skeleton][arrays, 8-aligned]``
at increasing byte positions; a record never straddles the ring's end (a ``total_len`` of 0 means
"continue at offset 0"). The producer publishes a record by releasing the ``ready`` semaphore after
writing it; the consumer publishes the space it freed in the control block and releases ``freed``.
Semaphore operations are the memory barriers; uncontended, they make no system call.

Crash safety: chunks are written by the writer's ``InstanceLogger`` (temp file + rename). If the
simulating process dies, even by SIGKILL, the writer drains every record already published, writes
them as a final chunk and exits without a manifest, so the dataset reads as incomplete with every
instance that reached shared memory. If the writer dies, the producer raises at its next call.

Leftovers: a SIGKILL of the whole process group (producer, writer and multiprocessing's resource
tracker at once) leaves the ring file ``/dev/shm/qpbench-log-<pid>-*`` (32 MiB) and the two
semaphores behind. The control block records both process ids and the semaphores' names, so the
next logger to start reaps every ring whose processes are all gone, with its semaphores
(:func:`~.shm_segments.reap_stale_segments`).

Layer: log.
"""

from __future__ import annotations

import atexit
import logging
import mmap
import multiprocessing
import os
import pickle
import struct
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as spa

from ..errors import DatasetError, InputError, QpbenchError
from .shm_segments import CONTROL_BYTES as _CONTROL_BYTES
from .shm_segments import NAMES_OFFSET as _NAMES_OFFSET
from .shm_segments import SEGMENT_PREFIX, reap_stale_segments
from .shm_segments import SLOT_PRODUCER_PID as _SLOT_PRODUCER_PID
from .shm_segments import SLOT_WRITER_PID as _SLOT_WRITER_PID

__all__ = ["SharedMemoryInstanceLogger", "RING_BYTES"]

_log = logging.getLogger(__name__)

#: Ring size: ~2000 dense horizon-5 MPC steps, 20 s of sim time of slack for the writer.
RING_BYTES = 32 * 1024 * 1024
#: Slot 1 of the control block: started (by the producer), failed, ready (the writer has imported
#: its modules and opened the dataset: it consumes records from now on).
_STATE_RUNNING, _STATE_FAILED, _STATE_READY = 1, 2, 3
_ERRORS: dict[str, type[QpbenchError]] = {"InputError": InputError, "DatasetError": DatasetError}
_POLL_S = 0.0005


# -- record encoding ------------------------------------------------------------------------------
def _encode(problem: Any, outcome: Any, meta: Any) -> tuple[bytes, list[np.ndarray]]:
    """A small pickled skeleton (scalars, shapes, array slots) and the arrays it refers to."""
    arrays: list[np.ndarray] = []

    def arr(a: Any) -> int | None:
        if a is None:
            return None
        arrays.append(np.ascontiguousarray(a))
        return len(arrays) - 1

    def mat(m: Any) -> tuple | None:
        if m is None:
            return None
        if spa.issparse(m):
            c = m if m.format == "csc" else spa.csc_matrix(m)
            return ("csc", c.shape, arr(c.data), arr(c.indices), arr(c.indptr))
        return ("dense", arr(m))

    qp = (mat(problem.P), arr(problem.q), mat(problem.G), arr(problem.h), mat(problem.A), arr(problem.b),
          arr(problem.lb), arr(problem.ub))
    out = None
    if outcome is not None:
        s = outcome.solution
        sol = None if s is None else (arr(s.x), arr(s.y), arr(s.z), arr(s.z_box), s.found, s.obj,
                                      s.build_time, s.solve_time)
        out = (outcome.status, outcome.solve_time_s, outcome.used_fallback, outcome.error, sol)
    step = None
    if meta is not None:
        step = (meta.run_id, meta.scenario, meta.formulation, meta.horizon, meta.dt_s, meta.step_index, meta.t_s,
                arr(meta.contact_schedule), meta.gait_phase, arr(meta.x0), arr(meta.x_ref), meta.solver,
                meta.solver_settings, arr(meta.first_input_index))
    head = pickle.dumps((qp, out, step, [(a.dtype.str, a.shape) for a in arrays]), protocol=pickle.HIGHEST_PROTOCOL)
    return head, arrays


def _decode(head: bytes, raw: list[np.ndarray]) -> tuple[Any, Any, Any]:
    import qpsolvers

    from ..controller.types import SolveOutcome, StepMeta

    qp, out, step, specs = pickle.loads(head)
    arrays = [r.view(np.dtype(d)).reshape(shape) for r, (d, shape) in zip(raw, specs, strict=True)]

    def get(i: int | None) -> np.ndarray | None:
        return None if i is None else arrays[i]

    def need(i: int) -> np.ndarray:  # a StepMeta array: always recorded (never None)
        return arrays[i]

    def mat(m: tuple | None) -> Any:
        if m is None:
            return None
        if m[0] == "csc":
            return spa.csc_matrix((get(m[2]), get(m[3]), get(m[4])), shape=m[1])
        return get(m[1])

    P, q, G, h, A, b, lb, ub = qp
    problem = qpsolvers.Problem(mat(P), get(q), mat(G), get(h), mat(A), get(b), get(lb), get(ub))
    outcome = None
    if out is not None:
        status, solve_time_s, used_fallback, error, sol = out
        solution = None
        if sol is not None:
            solution = qpsolvers.Solution(problem)
            solution.x, solution.y, solution.z, solution.z_box = (get(i) for i in sol[:4])
            solution.found, solution.obj, solution.build_time, solution.solve_time = sol[4:]
        outcome = SolveOutcome(solution, status, solve_time_s, used_fallback, error)
    meta = None
    if step is not None:
        (run_id, scenario, formulation, horizon, dt_s, step_index, t_s, schedule, gait_phase, x0, x_ref, solver,
         settings, first) = step
        meta = StepMeta(run_id=run_id, scenario=scenario, formulation=formulation, horizon=horizon, dt_s=dt_s,
                        step_index=step_index, t_s=t_s, contact_schedule=need(schedule), gait_phase=gait_phase,
                        x0=need(x0), x_ref=need(x_ref), solver=solver, solver_settings=settings,
                        first_input_index=need(first))
    return problem, outcome, meta


#: A record's first 16 bytes: its total size and its pickled head's size (native uint64s, as the
#: writer reads them through a numpy uint64 view).
_RECORD_HEADER = struct.Struct("=QQ")


def _aligned(n: int) -> int:
    return (n + 7) & ~7


# -- the writer process ---------------------------------------------------------------------------
def _writer_main(ring_path: str, ring_bytes: int, ready: Any, freed: Any, conn: Any, out_dir: str,
                 dataset_meta: dict[str, Any], kwargs: dict[str, Any], parent_pid: int) -> None:
    from ..threads import pin_threads_env

    pin_threads_env()
    from .writer import InstanceLogger

    with open(ring_path, "r+b") as f:
        mm = mmap.mmap(f.fileno(), _CONTROL_BYTES + ring_bytes)
    control = np.ndarray((_CONTROL_BYTES // 8,), dtype=np.int64, buffer=mm)
    ring = np.ndarray((ring_bytes,), dtype=np.uint8, buffer=mm, offset=_CONTROL_BYTES)
    control[_SLOT_WRITER_PID] = os.getpid()
    try:
        logger = InstanceLogger(out_dir, dataset_meta, **kwargs)
    except QpbenchError as exc:
        control[1] = _STATE_FAILED
        conn.send(("error", type(exc).__name__, str(exc)))
        return
    control[1] = _STATE_READY
    pos = 0
    while True:
        if not ready.acquire(False):
            if os.getppid() != parent_pid:  # the producer died: whatever it published is in
                while ready.acquire(False):
                    pos = _consume(ring, ring_bytes, pos, logger, control, freed)
                logger.flush()  # whole chunks; no manifest: the run did not end cleanly
                try:
                    os.unlink(ring_path)  # the producer cannot remove it any more
                except FileNotFoundError:
                    pass  # already gone
                return
            time.sleep(_POLL_S)
            continue
        try:
            pos = _consume(ring, ring_bytes, pos, logger, control, freed)
        except _Close as close:
            try:
                logger.close(error=close.error)
                conn.send(("closed",))
            except QpbenchError as exc:
                conn.send(("error", type(exc).__name__, str(exc)))
            return
        except QpbenchError as exc:
            control[1] = _STATE_FAILED
            conn.send(("error", type(exc).__name__, str(exc)))
            return


class _Close(QpbenchError):
    def __init__(self, error: str | None) -> None:
        super().__init__(error)
        self.error = error


def _consume(ring: np.ndarray, ring_bytes: int, pos: int, logger: Any, control: np.ndarray, freed: Any) -> int:
    """Read the record at ``pos`` (following a wrap marker), hand it to ``logger``; new position."""
    off = pos % ring_bytes
    total = int(ring[off:off + 8].view(np.uint64)[0]) if off + 8 <= ring_bytes else 0
    if total == 0:  # wrap marker (or too little room left for one): the record is at offset 0
        pos += ring_bytes - off
        off = 0
        total = int(ring[0:8].view(np.uint64)[0])
    head_len = int(ring[off + 8:off + 16].view(np.uint64)[0])
    cursor = off + 16
    head = ring[cursor:cursor + head_len].tobytes()
    cursor += _aligned(head_len)
    skeleton = pickle.loads(head)
    if skeleton[0] == "close":
        raise _Close(skeleton[1])
    raw = []
    for dtype, shape in skeleton[3]:
        n = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
        raw.append(ring[cursor:cursor + n].copy())  # out of the ring before its space is freed
        cursor += _aligned(n)
    pos += total
    control[0] = pos
    freed.release()
    logger(*_decode(head, raw))
    return pos


# -- the producer side --------------------------------------------------------------------------
class SharedMemoryInstanceLogger:
    """A :class:`~qpbench_husky.controller.types.StepHook` that logs through a writer process fed
    from shared memory. Constructor arguments as :class:`~qpbench_husky.log.writer.InstanceLogger`.
    The directory and the metadata are checked here, so bad input fails before the run; the writer
    process starts in the background (its imports take ~0.5 s) and records wait in the ring."""

    def __init__(self, out_dir: str | Path, dataset_meta: dict[str, Any], ring_bytes: int = RING_BYTES,
                 **kwargs: Any) -> None:
        from .format import to_jsonable
        from .writer import prepare_log_directory

        self.out_dir = Path(out_dir)
        try:
            to_jsonable(dataset_meta)
        except TypeError as exc:
            raise InputError(f"dataset metadata: {exc}") from None
        prepare_log_directory(self.out_dir)
        self._ring_bytes = int(ring_bytes)
        shm_dir = "/dev/shm" if os.path.isdir("/dev/shm") else None
        reap_stale_segments(Path(shm_dir or tempfile.gettempdir()))
        fd, self._ring_path = tempfile.mkstemp(prefix=f"{SEGMENT_PREFIX}{os.getpid()}-", dir=shm_dir)
        try:
            os.ftruncate(fd, _CONTROL_BYTES + self._ring_bytes)
            self._mm = mmap.mmap(fd, _CONTROL_BYTES + self._ring_bytes)
        finally:
            os.close(fd)
        self._control = np.ndarray((_CONTROL_BYTES // 8,), dtype=np.int64, buffer=self._mm)
        self._ring = np.ndarray((self._ring_bytes,), dtype=np.uint8, buffer=self._mm, offset=_CONTROL_BYTES)
        self._ring_view = self._ring.data  # the array's memoryview
        # Touch every page now: a first-touch page fault costs microseconds on this VM, and in the
        # loop they made each step's copy 5x slower.
        self._ring.fill(0)
        self._control[:] = 0
        self._control[1] = _STATE_RUNNING
        self._pos = 0
        ctx = multiprocessing.get_context("spawn")  # never fork a process that holds PyBullet
        self._ready, self._freed = ctx.Semaphore(0), ctx.Semaphore(0)
        self._control[_SLOT_PRODUCER_PID] = os.getpid()
        names = "\n".join(str(getattr(sem._semlock, "name", None) or "")  # type: ignore[attr-defined]
                           for sem in (self._ready, self._freed))
        raw = (names.encode() + b"\0")[:_CONTROL_BYTES - _NAMES_OFFSET]
        self._mm[_NAMES_OFFSET:_NAMES_OFFSET + len(raw)] = raw
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_writer_main, name="instance-log-writer", args=(
            self._ring_path, self._ring_bytes, self._ready, self._freed, child, str(out_dir), dataset_meta,
            kwargs, os.getpid()))
        self._proc.start()
        child.close()
        self._closed = False
        # A producer that never calls close() must not leave the interpreter waiting for the writer
        # at exit (it would wait for records forever): close it first. Runs before multiprocessing's
        # own exit handler, which joins the children.
        atexit.register(self.close)

    def wait_ready(self, timeout_s: float = 60.0) -> bool:
        """Wait until the writer process has imported its modules and opened the dataset (~1 s
        after this logger started), so that its start-up does not run beside the control loop on
        a small machine. True once ready; False after ``timeout_s`` seconds (records then wait in
        the ring, as before it is ready); the writer's error if it failed or died."""
        deadline = time.monotonic() + timeout_s
        while self._control[1] != _STATE_READY:
            if self._control[1] == _STATE_FAILED or not self._proc.is_alive():
                self._writer_failed()
            if time.monotonic() > deadline:
                return False
            time.sleep(_POLL_S)
        return True

    def _writer_failed(self) -> None:
        self._shutdown()
        try:
            reply = self._conn.recv() if self._conn.poll(5.0) else None
        except EOFError:
            reply = None
        message = reply[2] if reply and reply[0] == "error" else f"{self.out_dir}: log writer died"
        raise _ERRORS.get(reply[1] if reply else "", DatasetError)(message)

    def _put(self, head: bytes, arrays: list[np.ndarray]) -> None:
        ring, size = self._ring, self._ring_bytes
        sizes = [a.nbytes for a in arrays]
        total = 16 + _aligned(len(head)) + sum((n + 7) & ~7 for n in sizes)
        if total > size:
            raise InputError(f"instance of {total} bytes exceeds the {size}-byte log ring")
        off = self._pos % size
        pad = size - off if off + total > size else 0
        while True:  # wait for room (the writer is behind)
            self._freed.acquire(False)  # a barrier before reading the consumer's position
            if self._pos + pad + total - int(self._control[0]) <= size:
                break
            if self._control[1] == _STATE_FAILED or not self._proc.is_alive():
                self._writer_failed()
            time.sleep(_POLL_S)
        if pad:
            if size - off >= 8:
                ring[off:off + 8].view(np.uint64)[0] = 0  # wrap marker
            self._pos += pad
            off = 0
        # Byte copies through a memoryview: half the cost of numpy slice assignment per array, and
        # a record has ~15 arrays (this runs in the control loop, once per MPC step).
        view = self._ring_view
        _RECORD_HEADER.pack_into(view, off, total, len(head))
        cursor = off + 16
        view[cursor:cursor + len(head)] = head
        cursor += _aligned(len(head))
        for a, n in zip(arrays, sizes):
            if n:  # (a memoryview of an empty 2-D array cannot be cast to bytes)
                view[cursor:cursor + n] = a.data.cast("B")  # the array's memoryview, as bytes
            cursor += (n + 7) & ~7  # _aligned(n), inline: this loop runs ~15 times per MPC step
        self._pos += total
        self._ready.release()  # publishes the record (and is the barrier after writing it)

    def __call__(self, problem: Any, outcome: Any, meta: Any) -> None:
        """Copy one MPC step into shared memory for the writer."""
        if self._closed:
            raise QpbenchError(f"{self.out_dir}: instance logger is closed")
        if self._control[1] == _STATE_FAILED:
            self._writer_failed()
        self._put(*_encode(problem, outcome, meta))

    def close(self, error: str | None = None) -> None:
        """Hand over the rest, let the writer write the manifest, wait for it. Idempotent."""
        if self._closed:
            return
        try:
            if self._proc.is_alive() and self._control[1] != _STATE_FAILED:
                self._put(pickle.dumps(("close", error)), [])
                reply = self._conn.recv() if self._conn.poll(120.0) else ("error", "DatasetError",
                                                                         f"{self.out_dir}: log writer timed out")
            else:
                reply = self._conn.recv() if self._conn.poll(1.0) else (
                    "error", "DatasetError", f"{self.out_dir}: log writer died")
        except EOFError:
            reply = ("error", "DatasetError", f"{self.out_dir}: log writer died before closing")
        finally:
            self._shutdown()
        if reply[0] == "error":
            raise _ERRORS.get(reply[1], DatasetError)(reply[2])

    def _shutdown(self) -> None:
        self._closed = True
        atexit.unregister(self.close)
        self._proc.join(timeout=120)
        if self._proc.is_alive():
            self._proc.terminate()
        try:
            os.unlink(self._ring_path)
        except FileNotFoundError:
            pass  # already gone

    def __enter__(self) -> SharedMemoryInstanceLogger:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: Any) -> None:
        self.close(error=None if exc is None else f"{exc_type.__name__ if exc_type else ''}: {exc}")
