"""The QP-instance log: every MPC QP of a closed-loop run, on disk (format: problems/FORMAT.md).

Layer: log (above the controller, below the benchmarks).

- :mod:`.format`: the Parquet schema; :mod:`.encode` and :mod:`.decode`: ``qpsolvers.Problem`` to a
  row and back.
- :mod:`.writer`: :class:`~.writer.InstanceLogger`, the crash-safe streaming writer (a ``StepHook``);
  :mod:`.shm_writer`: the closed loop's shared-memory logger that feeds one from a writer process;
  :func:`~.run_logger.logger_for_run` picks one for the runner.
- :mod:`.shm_segments`: the ring files' layout and the reaping of those left by killed runs.
- :mod:`.reader`: :func:`~.reader.open_dataset`, lazy and filterable reading.
- :mod:`.validate`: :func:`~.validate.validate_problem` and whole-dataset checks.
- :mod:`.interop`: export to qpsolvers .npz files and qpbenchmark test sets; import of .npz folders.
- :mod:`.compact`: subsample and recompress a finished dataset.
- :mod:`.synthetic`: random QPs of the MPC's shapes, for tests and timing.

Submodules are imported on demand, so that importing the package does not load pyarrow.

Layer: log.
"""

__all__: list[str] = []
