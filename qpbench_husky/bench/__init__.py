"""Replay harness: logged MPC QPs through every solver, timed, checked and isolated.

Modules (imported lazily; this package imports nothing so worker processes start fast):

- ``profiles``: the four settings profiles (qpbenchmark's meaning) as per-solver keyword arguments;
- ``timing``: repeat policy, garbage collector off, timer resolution, harness overhead;
- ``worker`` / ``worker_child`` / ``protocol``: solver calls in a restartable child process (crash and hang
  containment; the process, its pipes and the pools are :mod:`qpbench_husky.execution`'s);
- ``plan``: the cell plan (cells, chunks, per-instance random order; ``CampaignConfig``);
- ``cells``: one chunk run through a worker (validation first, reference, solve, classify, rows);
- ``warmstart``: the previous MPC solution shifted by one step;
- ``execute`` / ``dask_backend``: chunks on local worker processes, or on an existing Dask cluster;
- ``results``: the schema-versioned, incrementally written Parquet results file;
- ``summary``: per-solver statistics (median, p90, p99, max, shifted geometric mean);
- ``split``: what qpsolvers' build/solve split means per solver;
- ``replay``: one campaign end to end (the library behind ``qpbench-husky replay``);
- ``kkt``, ``reference``, ``classify``, ``native``: accuracy checks and native solver APIs.

Layer: bench.
"""
