"""Framed messages on a pipe between a parent and its child process (layer: execution).

A message is an 8-byte little-endian size, then the pickled object. The parent reads with a deadline
(:func:`recv_deadline` on a file descriptor, ``select``-based), the child blocks
(:func:`recv_blocking`): a child that hangs must not hang its parent, a parent that is slow costs
the child nothing. What the messages are is the business of each child's users (the replay's
``bench.protocol``, the closed loop's ``closedloop.child``).
"""

from __future__ import annotations

import os
import pickle
import select
import struct
import time
from typing import IO

from ..errors import QpbenchError

__all__ = ["send_message", "recv_blocking", "recv_deadline", "DeadlineExpired"]

_HEADER = struct.Struct("<Q")


def send_message(stream: IO[bytes], obj: object) -> None:
    """Write one framed message and flush."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def recv_blocking(stream: IO[bytes]) -> object:
    """Read one framed message; EOFError when the pipe closes."""
    header = stream.read(_HEADER.size)
    if len(header) < _HEADER.size:
        raise EOFError("parent closed the pipe")
    (size,) = _HEADER.unpack(header)
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("truncated message")
    return pickle.loads(data)


class DeadlineExpired(QpbenchError):
    """No message before the deadline."""


def _read_exact(fd: int, size: int, deadline: float) -> bytes:
    chunks: list[bytes] = []
    remaining = size
    while remaining:
        wait = deadline - time.monotonic()
        if wait <= 0:
            raise DeadlineExpired()
        ready, _, _ = select.select([fd], [], [], wait)
        if not ready:
            raise DeadlineExpired()
        chunk = os.read(fd, min(remaining, 1 << 20))
        if not chunk:
            raise EOFError("child closed its pipe")
        chunks.append(chunk)
        remaining -= len(chunk)
    return b"".join(chunks)


def recv_deadline(fd: int, deadline: float) -> object:
    """Read one framed message from ``fd`` before ``deadline`` (``time.monotonic()`` seconds);
    :class:`DeadlineExpired` when none arrives, EOFError when the child closes its pipe."""
    (size,) = _HEADER.unpack(_read_exact(fd, _HEADER.size, deadline))
    # Once the header is here the body follows at pipe speed; allow a little extra for big replies.
    return pickle.loads(_read_exact(fd, size, max(deadline, time.monotonic() + 10.0)))
