"""The child process that runs closed-loop configurations, so a solver segfault in the MPC loop or a
run that never ends becomes a ``crashed`` / ``timeout`` row, not the end of the campaign.

Layer: closedloop. Same protocol as the replay's worker (:mod:`qpbench_husky.bench.protocol`):
length-prefixed pickles over the child's stdin/stdout; the child's own stdout goes to stderr (PyBullet
and some solvers print from C). Request: a :class:`~.experiment.RunConfig`; reply: ``("row", dict)``
or ``("error", text)`` for a Python exception.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback

__all__: list[str] = []


def _child_main() -> None:
    from ..bench.protocol import recv_blocking, send_message
    from ..bench.worker_child import _die_with_parent

    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    proto_in = os.fdopen(os.dup(0), "rb")
    proto_out = os.fdopen(os.dup(1), "wb")
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.dup2(2, 1)
    sys.stdout = sys.stderr

    import warnings

    warnings.simplefilter("ignore")
    from ..threads import limit_threads

    _limits = limit_threads()  # noqa: F841 - keep the limit alive for the whole process
    from .experiment import run_config  # imports PyBullet, Pinocchio and the solvers once

    send_message(proto_out, ("ready", os.getpid()))
    while True:
        try:
            config = recv_blocking(proto_in)
        except EOFError:
            return
        if config is None:
            return
        try:
            reply: tuple[str, object] = ("row", run_config(config))
        except Exception as exc:  # noqa: BLE001 - reported to the parent, which records the run as crashed
            tail = traceback.format_exc().strip().splitlines()[-1]
            reply = ("error", f"{type(exc).__name__}: {exc}"[:300] if str(exc) else tail)
        send_message(proto_out, reply)


if __name__ == "__main__":
    from qpbench_husky.threads import pin_threads_env

    pin_threads_env()
    from qpbench_husky.closedloop import child as _child

    _child._child_main()
