"""A child for the execution layer's tests: ``python -m execution_echo_child`` (tests/ on PYTHONPATH).

Requests: ``("echo", obj)`` -> ``("echo", obj, pid)``; ``("segfault",)`` dies of SIGSEGV after a
line on stderr; ``("hang",)`` sleeps; ``("c-print", text)`` writes ``text`` to file descriptor 1 (as
a solver's C code would) and then answers ``("printed",)``; ``("threads",)`` -> the thread variables.
"""

from __future__ import annotations

import os
import signal
import sys
import time

from qpbench_husky.execution import open_channel
from qpbench_husky.threads import THREAD_ENV_VARS


def main() -> None:
    channel = open_channel()
    channel.send(("ready", os.getpid()))
    for request in channel.requests():
        assert isinstance(request, tuple)
        kind = request[0]
        if kind == "echo":
            channel.send(("echo", request[1], os.getpid()))
        elif kind == "segfault":
            print("about to fail", file=sys.stderr, flush=True)
            os.kill(os.getpid(), signal.SIGSEGV)
        elif kind == "hang":
            time.sleep(600)
        elif kind == "c-print":
            os.write(1, request[1].encode())
            channel.send(("printed",))
        elif kind == "threads":
            channel.send({var: os.environ.get(var) for var in THREAD_ENV_VARS})


if __name__ == "__main__":
    main()
