"""Solver calls in a child process, so that a segfault or a hang becomes an outcome, not our crash.

Parent side: :class:`SolverWorker` starts ``python -m qpbench_husky.bench.worker`` with BLAS/OpenMP
pinned to one thread in its environment (so the child's numpy starts single-threaded), sends one
:class:`SolveRequest` at a time and waits for the answer under a deadline. A dead child
(EOF on the pipe) is reported as ``crashed`` with its signal, one that misses its deadline is killed
and reported as ``timeout``; either way the next request starts a fresh child.

Deadlines: the first solver call of a request (the one whose answer is evaluated) must finish within
``timeout_s``; the child then reports how many timed repeats it plans, and the repeats get a deadline
sized from the first call (see :meth:`SolverWorker.solve`).

Protocol: length-prefixed pickles over the child's original stdin/stdout. The child moves its own
stdout onto stderr first, because some solvers (HiGHS) print banners from C code, and sends stderr to
a temporary file whose tail becomes the error text of a crash.

Solver names are ``qpsolvers`` names, or ``"module:function"`` for a test solver: a function
``f(problem, initvals=None, **kwargs) -> qpsolvers.Solution`` importable in the child.
"""

from __future__ import annotations

import functools
import importlib
import logging
import os
import pickle
import select
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import IO, Any, BinaryIO

from .paths import EXTRA_PATHS, path_handler

__all__ = ["SolveRequest", "SolveReply", "WorkerFailure", "ReferenceRequest", "SolverWorker",
           "resolve_solver", "child_environment"]

log = logging.getLogger(__name__)

_HEADER = struct.Struct("<Q")
#: Seconds a fresh child may take to import numpy, qpsolvers and every solver.
STARTUP_TIMEOUT_S = 120.0


@dataclass(frozen=True)
class SolveRequest:
    """One cell to run in the child.

    ``path`` is "qpsolvers" (``solve_problem`` per call) or "native" (stateful native API, set up
    once per ``chain`` and updated per instance). ``initvals`` (n,) is the warm start or None.
    ``timing`` False means a single call (accuracy-only replay). ``kwargs`` are the profile's solver
    settings for the qpsolvers path (the native path takes the ``profile`` name). ``policy`` is a :class:`~qpbench_husky.bench.timing.RepeatPolicy`.
    """

    solver: str
    profile: str
    path: str
    problem: Any
    initvals: Any
    kwargs: dict[str, Any]
    timing: bool
    policy: Any
    chain: str | None = None
    #: The instance's meta (contact schedule, x0, ...): the cvxpy and C paths need the layout.
    meta: Any = None


@dataclass(frozen=True)
class ReferenceRequest:
    """Compute ``bench.reference.reference_solution(problem)`` in the child."""

    problem: Any


@dataclass
class SolveReply:
    """What the child measured. Times in seconds; arrays are numpy or None.

    ``first_call_s``: wall time of the evaluated call; ``times_s``: the timed repeats (empty when
    timing is off); ``build_time_s``/``solve_time_s``: medians over repeats of qpsolvers' own split
    (qpsolvers path; for the native path "build" is the per-step update plus our layout conversion,
    "solve" the native solve call); ``setup_time_s``: native setup when this request performed one.
    """

    found: bool | None
    x: Any = None
    y: Any = None
    z: Any = None
    z_box: Any = None
    status_text: str = ""
    exception: str | None = None
    first_call_s: float = float("nan")
    times_s: tuple[float, ...] = ()
    build_time_s: float | None = None
    solve_time_s: float | None = None
    setup_time_s: float | None = None
    native_setup: bool = False
    worker_pid: int = 0
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class WorkerFailure:
    """The child died (``crashed``) or missed its deadline (``timeout``)."""

    outcome: str
    error: str
    elapsed_s: float


def child_environment() -> dict[str, str]:
    """Environment for a child: ours with every BLAS/OpenMP pool pinned to one thread."""
    from ..threads import THREAD_ENV_VARS

    env = dict(os.environ)
    for var in THREAD_ENV_VARS:
        env[var] = "1"
    env["PYTHONUNBUFFERED"] = "1"
    return env


# --------------------------------------------------------------------------------------- framing
def _send(stream: BinaryIO, obj: object) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def _recv_blocking(stream: BinaryIO) -> object:
    header = stream.read(_HEADER.size)
    if len(header) < _HEADER.size:
        raise EOFError("parent closed the pipe")
    (size,) = _HEADER.unpack(header)
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("truncated message")
    return pickle.loads(data)


class _Deadline(Exception):
    """No message before the deadline."""


def _read_exact(fd: int, size: int, deadline: float) -> bytes:
    chunks: list[bytes] = []
    remaining = size
    while remaining:
        wait = deadline - time.monotonic()
        if wait <= 0:
            raise _Deadline()
        ready, _, _ = select.select([fd], [], [], wait)
        if not ready:
            raise _Deadline()
        chunk = os.read(fd, min(remaining, 1 << 20))
        if not chunk:
            raise EOFError("child closed its pipe")
        chunks.append(chunk)
        remaining -= len(chunk)
    return b"".join(chunks)


def _recv_deadline(fd: int, deadline: float) -> object:
    (size,) = _HEADER.unpack(_read_exact(fd, _HEADER.size, deadline))
    # Once the header is here the body follows at pipe speed; allow a little extra for big replies.
    return pickle.loads(_read_exact(fd, size, max(deadline, time.monotonic() + 10.0)))


# ---------------------------------------------------------------------------------- parent side
class SolverWorker:
    """A restartable child process that runs solver calls. Not thread-safe: one per thread, used by the
    thread that created it (on Linux the child is killed when its creating thread exits)."""

    def __init__(self, timeout_s: float = 1.0) -> None:
        self.timeout_s = float(timeout_s)
        self._proc: subprocess.Popen[bytes] | None = None
        self._stderr: IO[bytes] | None = None
        self._stderr_mark = 0  # where the current request's stderr output starts
        self.restarts = 0

    # lifecycle -----------------------------------------------------------------------------
    def _start(self) -> None:
        self._stderr = tempfile.TemporaryFile(prefix="qpbench-worker-")
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "qpbench_husky.bench.worker"], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=self._stderr, env=child_environment(), close_fds=True)
        assert self._proc.stdout is not None
        try:
            hello = _recv_deadline(self._proc.stdout.fileno(), time.monotonic() + STARTUP_TIMEOUT_S)
        except (EOFError, _Deadline) as exc:
            tail = self._stderr_tail()
            self._kill()
            from ..errors import SolverError

            raise SolverError(f"replay worker did not start: {tail or type(exc).__name__}") from None
        log.debug("worker %s ready: %s", self._proc.pid, hello)

    @property
    def pid(self) -> int | None:
        """Process id of the running child, None when none runs."""
        return self._proc.pid if self._proc is not None else None

    def _ensure(self) -> subprocess.Popen[bytes]:
        if self._proc is None or self._proc.poll() is not None:
            if self._proc is not None:
                self.restarts += 1
                self._cleanup()
            self._start()
        assert self._proc is not None
        return self._proc

    def _stderr_tail(self, n_chars: int = 300) -> str:
        if self._stderr is None:
            return ""
        self._stderr.flush()
        self._stderr.seek(0, os.SEEK_END)
        size = self._stderr.tell()
        self._stderr.seek(max(self._stderr_mark, size - n_chars))
        lines = [ln for ln in self._stderr.read().decode(errors="replace").splitlines() if ln.strip()]
        return lines[-1].strip() if lines else ""

    def _mark_stderr(self) -> None:
        if self._stderr is not None:
            self._stderr.flush()
            self._stderr_mark = self._stderr.seek(0, os.SEEK_END)

    def _kill(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()

    def _cleanup(self) -> None:
        if self._proc is not None:
            for stream in (self._proc.stdin, self._proc.stdout):
                if stream is not None:
                    stream.close()
        if self._stderr is not None:
            self._stderr.close()
        self._proc = None
        self._stderr = None
        self._stderr_mark = 0

    def close(self) -> None:
        """Stop the child (politely, then by force)."""
        if self._proc is None:
            return
        if self._proc.poll() is None:
            try:
                assert self._proc.stdin is not None
                _send(self._proc.stdin, None)
                self._proc.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired):
                self._kill()
        self._cleanup()

    def __enter__(self) -> SolverWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # requests -------------------------------------------------------------------------------
    def _failure(self, started: float, timed_out: bool) -> WorkerFailure:
        elapsed = time.monotonic() - started
        proc = self._proc
        if timed_out:
            self._kill()
            outcome, error = "timeout", f"no answer within {elapsed:.3g} s; worker killed"
        else:
            assert proc is not None
            rc = proc.wait()
            if rc < 0:
                try:
                    name = signal.Signals(-rc).name
                except ValueError:
                    name = f"signal {-rc}"
                error = f"worker died of {name}"
            else:
                error = f"worker exited with status {rc}"
            tail = self._stderr_tail()
            if tail:
                error += f": {tail}"
            outcome = "crashed"
        self.restarts += 1
        self._cleanup()
        return WorkerFailure(outcome=outcome, error=error, elapsed_s=elapsed)

    def solve(self, request: SolveRequest) -> SolveReply | WorkerFailure:
        """Run one cell. The evaluated call must finish within ``timeout_s``; the timing phase then
        gets ``timeout_s`` per call of its minimum count plus ``min_total_s`` (a hang there is still
        caught, later)."""
        proc = self._ensure()
        assert proc.stdin is not None and proc.stdout is not None
        self._mark_stderr()
        started = time.monotonic()
        try:
            _send(proc.stdin, request)
        except (BrokenPipeError, OSError):
            return self._failure(started, timed_out=False)
        fd = proc.stdout.fileno()
        deadline = started + self.timeout_s
        try:
            while True:
                msg = _recv_deadline(fd, deadline)
                if isinstance(msg, tuple) and msg and msg[0] == "setup-started":
                    # A path with a slow one-time setup (CVXPY canonicalisation) announces it with its
                    # own bound; the evaluated call then gets timeout_s again from "setup-done".
                    deadline = time.monotonic() + float(msg[1])
                    continue
                if isinstance(msg, tuple) and msg and msg[0] == "setup-done":
                    deadline = time.monotonic() + self.timeout_s
                    continue
                if isinstance(msg, tuple) and msg and msg[0] == "first-call-done":
                    # Each further call (warm-up, repeats, one overrun) gets timeout_s too.
                    n_calls = request.policy.warmup + request.policy.min_repeats + 1
                    deadline = time.monotonic() + n_calls * self.timeout_s + request.policy.min_total_s
                    continue
                assert isinstance(msg, SolveReply), f"unexpected message {type(msg).__name__}"
                return msg
        except _Deadline:
            return self._failure(started, timed_out=True)
        except EOFError:
            return self._failure(started, timed_out=False)

    def reference(self, problem: Any, timeout_s: float) -> Any | WorkerFailure:
        """``reference_solution(problem)`` computed in the child (its solvers may crash too)."""
        proc = self._ensure()
        assert proc.stdin is not None and proc.stdout is not None
        self._mark_stderr()
        started = time.monotonic()
        try:
            _send(proc.stdin, ReferenceRequest(problem))
            return _recv_deadline(proc.stdout.fileno(), started + timeout_s)
        except _Deadline:
            return self._failure(started, timed_out=True)
        except (EOFError, BrokenPipeError):
            return self._failure(started, timed_out=False)


# ----------------------------------------------------------------------------------- child side
def resolve_solver(name: str) -> Callable[..., Any]:
    """A callable ``f(problem, initvals=None, **kwargs) -> qpsolvers.Solution`` for a solver name:
    ``qpsolvers.solve_problem`` bound to a qpsolvers name, or the function named by "module:function"."""
    if ":" in name:
        module_name, _, attr = name.partition(":")
        return getattr(importlib.import_module(module_name), attr)
    import qpsolvers

    if name not in qpsolvers.available_solvers:
        raise ValueError(f"solver {name!r} is not installed (available: {qpsolvers.available_solvers})")
    # A partial adds no Python frame of its own: the timed call is solve_problem itself.
    return functools.partial(qpsolvers.solve_problem, solver=name)


def _status_text(extras: dict[str, Any]) -> str:
    for key in ("status", "info"):
        value = extras.get(key)
        if value is None:
            continue
        status = getattr(value, "status", value)
        return str(status)[:80]
    return ""


def _median_or_none(values: list[float | None]) -> float | None:
    clean = [v for v in values if v is not None]
    return statistics.median(clean) if clean else None


def _qpsolvers_split(sol: Any) -> tuple[float | None, float | None]:
    return getattr(sol, "build_time", None), getattr(sol, "solve_time", None)


def _native_split(res: Any) -> tuple[float, float]:
    return res.update_time_s + res.convert_time_s, res.solve_time_s


def _solve_qpsolvers(req: SolveRequest, send: Callable[[object], None]) -> SolveReply:
    from .timing import time_call

    call = functools.partial(resolve_solver(req.solver), req.problem, initvals=req.initvals, **req.kwargs)
    t0 = time.perf_counter()
    try:
        sol = call()
    except Exception as exc:  # noqa: BLE001 - any solver error is an outcome to record, not a bug here
        return SolveReply(found=False, exception=f"{type(exc).__name__}: {exc}"[:300],
                          first_call_s=time.perf_counter() - t0)
    first = time.perf_counter() - t0
    if sol is None:
        return SolveReply(found=False, exception="solver returned None", first_call_s=first)
    times: tuple[float, ...] = ()
    splits: tuple[Any, ...] = (_qpsolvers_split(sol),)
    if req.timing:
        send(("first-call-done", first))
        timing = time_call(call, req.policy, record=_qpsolvers_split)
        times, splits = timing.times_s, timing.records
    builds = [b for b, _ in splits]
    solves = [s for _, s in splits]
    return SolveReply(found=bool(sol.found), x=sol.x, y=sol.y, z=sol.z, z_box=sol.z_box,
                      status_text=_status_text(sol.extras or {}), first_call_s=first, times_s=times,
                      build_time_s=_median_or_none(builds), solve_time_s=_median_or_none(solves))


def _solve_native(req: SolveRequest, chains: dict[str, Any], send: Callable[[object], None]) -> SolveReply:
    """Stateful path: one backend object per ``req.chain`` (set up on the chain's first instance or
    after a crash), then ``update(problem)`` + ``solve(initvals)`` per instance, the loop an embedded
    controller runs."""
    from .native import NATIVE_BACKENDS
    from .timing import time_call

    if req.solver not in NATIVE_BACKENDS:
        return SolveReply(found=False, exception=f"no native backend for {req.solver!r}")
    key = req.chain or req.solver
    backend = chains.get(key)
    t0 = time.perf_counter()
    try:
        if backend is None:
            backend = NATIVE_BACKENDS[req.solver]()
            backend.setup(req.problem, req.profile)
            chains[key] = backend
        else:
            backend.update(req.problem)
        res = backend.solve(req.initvals)
    except Exception as exc:  # noqa: BLE001 - a native solver error is an outcome to record
        chains.pop(key, None)
        return SolveReply(found=False, exception=f"{type(exc).__name__}: {exc}"[:300],
                          first_call_s=time.perf_counter() - t0)
    first = time.perf_counter() - t0
    times: tuple[float, ...] = ()
    splits: tuple[Any, ...] = (_native_split(res),)
    if req.timing:
        send(("first-call-done", first))

        def step() -> Any:
            # What an embedded loop pays per step: push the new data, solve.
            backend.update(req.problem)
            return backend.solve(req.initvals)

        timing = time_call(step, req.policy, record=_native_split)
        times, splits = timing.times_s, timing.records
    updates = [u for u, _ in splits]
    solves = [s for _, s in splits]
    return SolveReply(found=bool(res.found), x=res.x, y=res.y, z=res.z, z_box=res.z_box,
                      status_text=str(res.status)[:80], first_call_s=first, times_s=times,
                      build_time_s=_median_or_none(updates), solve_time_s=_median_or_none(solves),
                      setup_time_s=res.setup_time_s if res.update_kind in ("setup", "resetup") else None,
                      native_setup=res.update_kind in ("setup", "resetup"),
                      extras={"update_kind": res.update_kind, "warm_started": res.warm_started,
                              "iterations": res.iterations})


def _die_with_parent() -> None:
    """Linux: have the kernel SIGKILL this child when its parent dies (a replay killed while a solver
    hangs would otherwise leave the hung child behind). Elsewhere the closed pipe ends the child at
    its next request."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    try:
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)
    except (OSError, AttributeError) as exc:
        log.debug("prctl(PR_SET_PDEATHSIG) unavailable: %s", exc)
    if os.getppid() == 1:  # the parent died before prctl took effect
        os._exit(1)


def _child_main() -> None:
    """Serve requests until the parent sends None or closes the pipe."""
    _die_with_parent()
    # Ctrl-C reaches the whole process group: let the parent decide, or an interrupted solve would
    # be recorded as a crash.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    proto_in = os.fdopen(os.dup(0), "rb")
    proto_out = os.fdopen(os.dup(1), "wb")
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.dup2(2, 1)  # C-level prints from solvers must not corrupt the protocol
    sys.stdout = sys.stderr

    import warnings

    warnings.simplefilter("ignore")  # qpsolvers' per-call conversion warnings are noise here
    from ..threads import limit_threads

    _limits = limit_threads()  # noqa: F841 - keep the limit alive for the whole process
    import gc

    import qpsolvers  # noqa: F401 - import every solver now, not during the first timed call

    # Move everything imported so far out of the collector's sight: later collections then only
    # scan what the requests allocate.
    gc.collect()
    gc.freeze()

    def send(obj: object) -> None:
        _send(proto_out, obj)

    send(("ready", os.getpid()))
    chains: dict[str, Any] = {}
    while True:
        try:
            req = _recv_blocking(proto_in)
        except EOFError:
            return
        if req is None:
            return
        if isinstance(req, ReferenceRequest):
            from .reference import reference_solution

            try:
                send(reference_solution(req.problem))
            except Exception as exc:  # noqa: BLE001 - report, the parent records "no reference"
                send(WorkerFailure(outcome="failed", error=f"{type(exc).__name__}: {exc}"[:300], elapsed_s=0.0))
            continue
        if req.path == "native":
            reply = _solve_native(req, chains, send)
        elif req.path in EXTRA_PATHS:
            reply = path_handler(req.path)(req, chains, send)
        else:
            reply = _solve_qpsolvers(req, send)
        reply.worker_pid = os.getpid()
        send(reply)


if __name__ == "__main__":
    from qpbench_husky.threads import pin_threads_env

    pin_threads_env()  # before numpy is imported (the parent sets these too)
    # Run the package's copy of this module, not __main__, so replies unpickle in the parent.
    from qpbench_husky.bench import worker as _worker

    _worker._child_main()
