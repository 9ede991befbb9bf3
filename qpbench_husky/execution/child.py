"""The child's side of a :class:`~.process.ChildProcess`: its pipes, its signals, its request loop
(layer: execution).

A child module calls :func:`open_channel` first thing, imports what it serves with, says hello
(``channel.send(("ready", os.getpid()))``) and answers each of ``channel.requests()``, one reply
per request (the replay's child may send progress messages before its reply, see ``bench.protocol``).
"""

from __future__ import annotations

import logging
import os
import signal
import sys
from collections.abc import Iterator
from typing import IO

from ..threads import limit_threads
from .framing import recv_blocking, send_message

__all__ = ["ChildChannel", "die_with_parent", "open_channel"]

log = logging.getLogger(__name__)


def die_with_parent() -> None:
    """Linux: have the kernel SIGKILL this process when its parent dies (a replay killed while a
    solver hangs would otherwise leave the hung child behind). Elsewhere the closed pipe ends the
    child at its next request."""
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


class ChildChannel:
    """The child's two protocol streams (the original stdin and stdout), and the thread limit it
    keeps for its whole life."""

    def __init__(self, proto_in: IO[bytes], proto_out: IO[bytes], thread_limits: object) -> None:
        self._in = proto_in
        self._out = proto_out
        self._thread_limits = thread_limits  # kept alive: the limit holds while the object lives

    def send(self, obj: object) -> None:
        """Send one framed message to the parent."""
        send_message(self._out, obj)

    def requests(self) -> Iterator[object]:
        """The parent's requests, until it sends None or closes the pipe."""
        while True:
            try:
                request = recv_blocking(self._in)
            except EOFError:
                return
            if request is None:
                return
            yield request


def open_channel() -> ChildChannel:
    """Make this process a well-behaved child: it dies with its parent, leaves Ctrl-C to the parent
    (it reaches the whole process group; an interrupted solve would be recorded as a crash), keeps
    the original stdin/stdout for the protocol while its own stdout goes to stderr (C-level prints
    from solvers and PyBullet must not corrupt the protocol), ignores warnings (qpsolvers' per-call
    conversion warnings are noise here) and limits the loaded BLAS/OpenMP pools to one thread."""
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    proto_in = os.fdopen(os.dup(0), "rb")
    proto_out = os.fdopen(os.dup(1), "wb")
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.dup2(2, 1)
    sys.stdout = sys.stderr

    import warnings

    warnings.simplefilter("ignore")
    return ChildChannel(proto_in, proto_out, limit_threads())
