"""The child process that runs closed-loop configurations, so a solver segfault in the MPC loop or a
run that never ends becomes a ``crashed`` / ``timeout`` row, not the end of the campaign.

Layer: closedloop. Its pipes, signals and request loop are the execution layer's
(:func:`qpbench_husky.execution.open_channel`): framed pickles over the child's original
stdin/stdout; the child's own stdout goes to stderr (PyBullet and some solvers print from C).
Request: a :class:`~.experiment.RunConfig`; reply: ``("row", dict)`` or ``("error", text)`` for a
Python exception.
"""

from __future__ import annotations

import os
import traceback

__all__: list[str] = []


def _child_main() -> None:
    from ..execution import open_channel

    channel = open_channel()
    from .experiment import RunConfig, run_config  # imports PyBullet, Pinocchio and the solvers once

    channel.send(("ready", os.getpid()))
    for config in channel.requests():
        assert isinstance(config, RunConfig), f"unexpected request {type(config).__name__}"
        try:
            reply: tuple[str, object] = ("row", run_config(config))
        except Exception as exc:  # noqa: BLE001 - reported to the parent, which records the run as crashed
            tail = traceback.format_exc().strip().splitlines()[-1]
            reply = ("error", f"{type(exc).__name__}: {exc}"[:300] if str(exc) else tail)
        channel.send(reply)


if __name__ == "__main__":
    from qpbench_husky.threads import pin_threads_env

    pin_threads_env()
    from qpbench_husky.closedloop import child as _child

    _child._child_main()
