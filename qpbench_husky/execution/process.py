"""A restartable child process, so that a segfault or a hang becomes an outcome (layer: execution).

:class:`ChildProcess` starts ``python -m <child_module>`` with BLAS/OpenMP pinned to one thread in its
environment (so the child's numpy starts single-threaded), waits for its hello, exchanges framed
messages (:mod:`.framing`) under deadlines and turns a dead child (EOF on the pipe) into a
``crashed`` :class:`WorkerFailure` with its signal, one that misses its deadline (killed) into a
``timeout`` one; either way the next request starts a fresh child.

The child moves its own stdout onto stderr (:func:`.child.open_channel`), because some solvers (HiGHS)
and PyBullet print from C code, and the parent sends stderr to a temporary file whose last line
becomes the error text of a crash.

Subclasses name the child's module and add their requests: the replay's ``bench.worker.SolverWorker``
(one solver call per request) and the closed loop's ``closedloop.execute.RunWorker`` (one run).
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import IO, ClassVar, Self

from ..errors import SolverError
from ..threads import THREAD_ENV_VARS
from .framing import DeadlineExpired, recv_deadline, send_message

__all__ = ["ChildProcess", "WorkerFailure", "child_environment", "STARTUP_TIMEOUT_S"]

log = logging.getLogger(__name__)

#: Seconds a fresh child may take to import numpy, qpsolvers and every solver.
STARTUP_TIMEOUT_S = 120.0


@dataclass(frozen=True)
class WorkerFailure:
    """The child died (``crashed``) or missed its deadline (``timeout``); ``error`` says how, and
    ``elapsed_s`` is the time from the request to the failure (s)."""

    outcome: str
    error: str
    elapsed_s: float


def child_environment() -> dict[str, str]:
    """Environment for a child: ours with every BLAS/OpenMP pool pinned to one thread."""
    env = dict(os.environ)
    for var in THREAD_ENV_VARS:
        env[var] = "1"
    env["PYTHONUNBUFFERED"] = "1"
    return env


class ChildProcess:
    """A restartable child process serving framed requests. Not thread-safe: one per thread, used by
    the thread that created it (on Linux the child is killed when its creating thread exits).

    ``timeout_s`` is the subclass's default bound on one request (s)."""

    #: The module the child runs (``python -m``); each subclass names its own.
    child_module: ClassVar[str] = ""
    #: What the child is, for the error when it does not start.
    what: ClassVar[str] = "worker"

    def __init__(self, timeout_s: float = 1.0) -> None:
        self.timeout_s = float(timeout_s)
        self._proc: subprocess.Popen[bytes] | None = None
        self._stderr: IO[bytes] | None = None
        self._stderr_mark = 0  # where the current request's stderr output starts
        self.restarts = 0
        self._ready = False  # the running child said hello

    # lifecycle -----------------------------------------------------------------------------
    def spawn(self) -> None:
        """Start the child without waiting for it: it imports what it needs while we go on (its
        hello is awaited at the first request)."""
        if not self.child_module:
            raise TypeError(f"{type(self).__name__} names no child_module")
        self._stderr = tempfile.TemporaryFile(prefix="qpbench-worker-")
        self._proc = subprocess.Popen(
            [sys.executable, "-m", self.child_module], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=self._stderr, env=child_environment(), close_fds=True)
        self._ready = False

    def _start(self) -> None:
        if self._proc is None:
            self.spawn()
        assert self._proc is not None and self._proc.stdout is not None
        try:
            hello = recv_deadline(self._proc.stdout.fileno(), time.monotonic() + STARTUP_TIMEOUT_S)
        except (EOFError, DeadlineExpired) as exc:
            tail = self._stderr_tail()
            self._kill()
            raise SolverError(f"{self.what} did not start: {tail or type(exc).__name__}") from None
        self._ready = True
        log.debug("%s %s ready: %s", self.what, self._proc.pid, hello)

    @property
    def pid(self) -> int | None:
        """Process id of the running child, None when none runs."""
        return self._proc.pid if self._proc is not None else None

    def ensure_started(self) -> subprocess.Popen[bytes]:
        """The running child, started (or restarted after a death) and past its hello."""
        if self._proc is not None and not self._ready and self._proc.poll() is None:
            self._start()  # spawned ahead: wait for its hello now
        if self._proc is None or self._proc.poll() is not None:
            if self._proc is not None:
                self.restarts += 1
                self._cleanup()
            self._start()
        assert self._proc is not None
        return self._proc

    def begin_request(self) -> subprocess.Popen[bytes]:
        """The running child (:meth:`ensure_started`), with its stderr marked so that a crash's
        error text comes from this request's output only."""
        proc = self.ensure_started()
        if self._stderr is not None:
            self._stderr.flush()
            self._stderr_mark = self._stderr.seek(0, os.SEEK_END)
        return proc

    def _stderr_tail(self, n_chars: int = 300) -> str:
        if self._stderr is None:
            return ""
        self._stderr.flush()
        self._stderr.seek(0, os.SEEK_END)
        size = self._stderr.tell()
        self._stderr.seek(max(self._stderr_mark, size - n_chars))
        lines = [ln for ln in self._stderr.read().decode(errors="replace").splitlines() if ln.strip()]
        return lines[-1].strip() if lines else ""

    def _kill(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()

    def child_stopped(self) -> None:
        """Called whenever the child is gone (closed, killed or dead): a subclass forgets what the
        child held. Nothing to forget here."""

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
        self._ready = False
        self.child_stopped()

    def close(self) -> None:
        """Stop the child (politely, then by force; at once if it never said hello)."""
        if self._proc is None:
            return
        if not self._ready:
            self._kill()
        if self._proc.poll() is None:
            try:
                assert self._proc.stdin is not None
                send_message(self._proc.stdin, None)
                self._proc.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired):
                self._kill()
        self._cleanup()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # requests -------------------------------------------------------------------------------
    def failure(self, started: float, timed_out: bool) -> WorkerFailure:
        """The request begun at ``started`` (``time.monotonic()``) failed: with ``timed_out`` the
        child is killed (``timeout``), else it died (``crashed``, with its signal or status and the
        last line it wrote to stderr). The next request starts a fresh child."""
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

    def exchange(self, message: object, timeout_s: float) -> object:
        """Send ``message`` and return the child's one reply, or a :class:`WorkerFailure` when it
        does not come within ``timeout_s`` (s) or the child dies."""
        proc = self.begin_request()
        assert proc.stdin is not None and proc.stdout is not None
        started = time.monotonic()
        try:
            send_message(proc.stdin, message)
            return recv_deadline(proc.stdout.fileno(), started + timeout_s)
        except DeadlineExpired:
            return self.failure(started, timed_out=True)
        except (EOFError, OSError):  # OSError: BrokenPipeError and kin, the child is gone
            return self.failure(started, timed_out=False)
