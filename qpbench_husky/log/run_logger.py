"""The instance logger of a closed-loop run: the one place that chooses between the two loggers.

Layer: log. It imports both :mod:`.writer` and :mod:`.shm_writer`; neither imports it, so the two
loggers form no cycle (the shared-memory writer process runs an ordinary ``InstanceLogger``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from ..errors import InputError
from .format import to_jsonable
from .shm_writer import SharedMemoryInstanceLogger
from .writer import InstanceLogger

__all__ = ["logger_for_run"]


def logger_for_run(options: Any, dataset_meta: dict[str, Any], in_process: bool = False, **kwargs: Any) -> Any:
    """The logger for a closed-loop run: dataset directory ``options.log_dir``, with the run's
    options (a dataclass such as ``RunOptions``) stored under ``dataset_meta["run_options"]``.

    By default a :class:`~qpbench_husky.log.shm_writer.SharedMemoryInstanceLogger`: the control loop
    only copies each step's arrays into shared memory and a writer process does the rest, which
    keeps logging within 10 % of the loop's wall time (the in-process logger costs 12-14 % here).
    ``in_process=True`` gives a plain :class:`InstanceLogger`. ``kwargs`` go to the logger.
    """
    log_dir = getattr(options, "log_dir", None)
    if log_dir is None:
        raise InputError("no log directory given (RunOptions.log_dir is None)")
    meta = dict(dataset_meta)
    if dataclasses.is_dataclass(options) and not isinstance(options, type):
        meta.setdefault("run_options", to_jsonable(options))
    if in_process:
        return InstanceLogger(Path(log_dir), meta, **kwargs)
    return SharedMemoryInstanceLogger(Path(log_dir), meta, **kwargs)
