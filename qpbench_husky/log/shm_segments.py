"""The shared-memory ring files of :mod:`.shm_writer`: their control-block layout and the reaping of
rings left behind by killed runs.

Layer: log. A ring is the file ``/dev/shm/qpbench-log-<producer pid>-<random>``; its first
:data:`CONTROL_BYTES` are the control block: int64 slots (0 the consumer's read position, 1 its
state, :data:`SLOT_WRITER_PID`, :data:`SLOT_PRODUCER_PID`) and, from byte :data:`NAMES_OFFSET`, the
names of the ring's two POSIX semaphores, newline-separated and NUL-terminated. A SIGKILL of the
whole process group kills multiprocessing's resource tracker too, so nothing else would ever remove
them; :func:`reap_stale_segments` does, at the next start of a logger.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import numpy as np

__all__ = ["CONTROL_BYTES", "SLOT_WRITER_PID", "SLOT_PRODUCER_PID", "NAMES_OFFSET", "SEGMENT_PREFIX",
           "SEM_DIR", "UNOWNED_MAX_AGE_S", "reap_stale_segments"]

_log = logging.getLogger(__name__)

CONTROL_BYTES = 4096
SLOT_WRITER_PID = 2
SLOT_PRODUCER_PID = 3
NAMES_OFFSET = 64
#: File-name prefix of a ring; the producer's pid follows.
SEGMENT_PREFIX = "qpbench-log-"
#: Where Linux keeps a POSIX semaphore named ``/NAME``: as the file ``sem.NAME``.
SEM_DIR = Path("/dev/shm")


def _alive(pid: int) -> bool:
    """Whether ``pid`` is a running process. A zombie counts as gone: a writer killed with its
    process group stays a zombie where nothing reaps orphans (PID 1 of a container often does not),
    and ``kill(pid, 0)`` still succeeds on it."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    try:
        # /proc/PID/stat: "pid (comm) state ..."; comm may hold spaces or parentheses.
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True  # no procfs: trust kill()
    return state not in ("Z", "X")


def _segment_owners(path: Path) -> tuple[list[int], list[str]] | None:
    """(process ids, semaphore names) recorded in a ring's control block; None if unreadable."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(CONTROL_BYTES)
    except OSError:
        return None
    pids = []
    match = path.name[len(SEGMENT_PREFIX):].split("-", 1)[0]
    if match.isdigit():
        pids.append(int(match))
    if len(head) >= NAMES_OFFSET:
        slots = np.frombuffer(head[:NAMES_OFFSET], dtype=np.int64)
        pids += [int(slots[SLOT_WRITER_PID]), int(slots[SLOT_PRODUCER_PID])]
    names = head[NAMES_OFFSET:].split(b"\0", 1)[0].decode(errors="replace").split("\n") if head else []
    return sorted({p for p in pids if p > 0}), [n for n in names if n.startswith("/")]


#: A ring that records no process id (written before ids were recorded) counts as stale after this
#: long (seconds); unlinking it is harmless even if a process still maps it.
UNOWNED_MAX_AGE_S = 3600.0


def reap_stale_segments(shm_dir: Path = SEM_DIR) -> list[Path]:
    """Remove every ring ``shm_dir/qpbench-log-*`` none of whose processes (producer, writer) is
    alive, and the semaphores it records; returns the rings removed. The producer's pid is in the
    file name from the moment it exists, so a ring being set up is never taken for a stale one."""
    reaped: list[Path] = []
    try:
        candidates = [p for p in Path(shm_dir).iterdir() if p.name.startswith(SEGMENT_PREFIX)]
    except OSError:
        return reaped
    for path in candidates:
        owners = _segment_owners(path)
        if owners is None or any(_alive(pid) for pid in owners[0]):
            continue
        if not owners[0]:
            try:
                if time.time() - path.stat().st_mtime < UNOWNED_MAX_AGE_S:
                    continue
            except FileNotFoundError:
                continue
        for name in owners[1]:
            try:
                (SEM_DIR / f"sem.{name.lstrip('/')}").unlink()
            except FileNotFoundError:
                pass  # already gone (the resource tracker survived, or another run reaped it)
        try:
            path.unlink()
        except FileNotFoundError:
            continue
        reaped.append(path)
        _log.info("removed %s and its semaphores, left by killed processes %s", path, owners[0])
    return reaped
