"""The QP-instance log: every MPC QP of a closed-loop run, on disk (format: problems/FORMAT.md).

- :mod:`.format`: the Parquet schema and the (de)serialisation of ``qpsolvers.Problem``.
- :mod:`.writer`: :class:`~.writer.InstanceLogger`, the crash-safe streaming writer (a ``StepHook``),
  and :func:`~.writer.logger_for_run` for the runner.
- :mod:`.reader`: :func:`~.reader.open_dataset`, lazy and filterable reading.
- :mod:`.validate`: :func:`~.validate.validate_problem` and whole-dataset checks.
- :mod:`.interop`: export to qpsolvers .npz files and qpbenchmark test sets; import of .npz folders.
- :mod:`.compact`: subsample and recompress a finished dataset.
- :mod:`.synthetic`: random QPs of the MPC's shapes, for tests and timing.

Submodules are imported on demand, so that importing the package does not load pyarrow.

Layer: log.
"""

__all__: list[str] = []
