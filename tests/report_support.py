"""Small real results for the report and pick tests.

* :func:`replay_results`: a real replay of the first instances of ``problems/beam-dense``.
* :func:`closed_loop_results`: a closed-loop results file following the column contract of
  ``docs/CONTRACTS.md`` (kind ``closed-loop-results``, schema version 1), written from real
  ``run_scenario`` runs: a short beam walk per solver and a 15 N push with and without thrust.
* :func:`horizon_inputs`: a small real horizon sweep: short beam walks logged at horizons 5 and 10
  in the dense, sparse and partial:2 formulations, replayed by three solvers, and closed-loop rows of
  a beam walk and a pushed walk at each horizon.
  ``max_push`` rows hold the largest of the pushes tried (0, 8 and 15 N) that the robot survived;
  ``max_slowdown`` rows hold period / slowest measured solve (the slowdown at which that solve fills
  the period), since latency emulation belongs to the closed-loop runner, not to this fixture.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from qpbench_husky.closedloop.results import CLOSED_LOOP_SCHEMA
from qpbench_husky.envinfo import environment_metadata

__all__ = ["replay_results", "closed_loop_results", "closed_loop_row", "write_closed_loop", "CLOSED_LOOP_COLUMNS",
           "horizon_inputs", "HORIZON_SWEEP"]

ROOT = Path(__file__).resolve().parent.parent

#: Every column of the contract, in order: the closed-loop results schema's own (None values are
#: written as nulls).
CLOSED_LOOP_COLUMNS: tuple[str, ...] = tuple(CLOSED_LOOP_SCHEMA.names)


def replay_results(out: Path, limit: int = 6, solvers: str = "quadprog,daqp,osqp",
                   modes: str = "cold,warm", paths: str = "qpsolvers,native") -> Path:
    """Replay the first ``limit`` instances of problems/beam-dense (real solves, few repeats)."""
    from qpbench_husky.cli import main as cli_main

    try:
        cli_main.main(["replay", str(ROOT / "problems" / "beam-dense"), "--solvers", solvers, "--modes", modes,
                       "--paths", paths, "--limit", str(limit), "--repeats", "3", "--min-time-ms", "0.2",
                       "--out", str(out), "--no-progress"])
    except SystemExit as exc:
        assert exc.code == 0, f"replay exited with {exc.code}"
    return out


def closed_loop_row(scenario: str, solver: str, *, thrust: bool = True, duration_s: float = 1.0,
                    push_force_n: float | None = None, seed: int = 0, experiment: str = "run",
                    period_ms: float = 10.0, horizon: int = 5, formulation: str = "dense") -> dict[str, Any]:
    """One real closed-loop run as a contract row (status ok; latency off, slowdown 1)."""
    from qpbench_husky.closedloop.runner import run_scenario
    from qpbench_husky.closedloop.scenarios import RunOptions

    solve_s: list[float] = []
    mpc_t: list[float] = []

    def hook(problem: Any, outcome: Any, meta: Any) -> None:
        solve_s.append(float(outcome.solve_time_s))
        mpc_t.append(float(meta.t_s))

    result = run_scenario(RunOptions(scenario, duration_s=duration_s, solver=solver, thrust=thrust, seed=seed,
                                     push_force_n=push_force_n, horizon=horizon, formulation=formulation),
                          hooks=(hook,))
    s, tr = result.summary, result.trace
    t = np.asarray(solve_s)
    thrust_n = tr["thrust_n"]
    row: dict[str, Any] = {c: None for c in CLOSED_LOOP_COLUMNS}
    row.update({
        "experiment": experiment, "solver": solver, "profile": "default", "formulation": s["formulation"],
        "horizon": s["horizon"], "mode": "cold", "scenario": scenario, "thrust": thrust, "seed": seed,
        "push_force_n": push_force_n, "latency": "off", "slowdown": 1.0, "period_ms": period_ms, "on_miss": "hold",
        "status": "ok", "error": None, "survived": bool(s["survived"]), "t_fail_s": s["t_fail_s"],
        "fail_reason": s["fail_reason"], "duration_s": float(s["t_end_s"]), "planned_duration_s": float(duration_s),
        "distance_m": float(tr["base_pos_m"][-1, 0] - tr["base_pos_m"][0, 0]),
        "rms_lateral_m": s["rms_lateral_m"], "rms_height_err_m": s["rms_height_err_m"],
        "max_abs_roll_rad": s["max_abs_roll_rad"], "max_abs_pitch_rad": s["max_abs_pitch_rad"],
        "peak_thrust_n": [float(v) for v in s["peak_thrust_n"]],
        "mean_thrust_n": [float(v) for v in thrust_n.mean(axis=0)],
        "thrust_impulse_ns": float(thrust_n.sum() * 0.01),
        "max_friction_ratio_mpc": s["max_mpc_friction_ratio"], "max_friction_ratio_sim": s["max_friction_ratio"],
        "qp_failures": int(s["qp_failures"]), "solve_time_median_s": float(np.median(t)),
        "solve_time_p99_s": float(np.quantile(t, 0.99)), "solve_time_max_s": float(t.max()),
        "deadline_misses": int((t > period_ms * 1e-3).sum()), "wall_s": float(s["wall_s"]), "backend": "inline",
        "n_workers": 1, "trace_t_s": tr["t_s"].tolist(), "trace_y_m": tr["base_pos_m"][:, 1].tolist(),
        "trace_roll_rad": tr["rpy_rad"][:, 0].tolist(), "trace_thrust_total_n": thrust_n.sum(axis=1).tolist(),
        "mpc_t_s": mpc_t, "latency_s": [0.0] * len(mpc_t)})
    return row


def write_closed_loop(path: Path, rows: list[dict[str, Any]], kind: str = "closed-loop-results",
                      schema_version: int = 1) -> Path:
    """Write ``rows`` with the contract's metadata (atomically enough for a test: one write)."""
    full = [{**{c: None for c in CLOSED_LOOP_COLUMNS}, **row} for row in rows]
    table = pa.Table.from_pylist(full, schema=CLOSED_LOOP_SCHEMA)
    meta = {b"qpbench_husky.kind": kind.encode(), b"qpbench_husky.schema_version": str(schema_version).encode(),
            b"qpbench_husky.sessions": json.dumps([{"session_id": "fixture", "options": {"fixture": True},
                                                   "environment": environment_metadata()}]).encode()}
    pq.write_table(table.replace_schema_metadata(meta), path)
    return path


def closed_loop_results(out: Path, solvers: tuple[str, ...] = ("quadprog", "daqp"),
                        duration_s: float = 1.5) -> Path:
    """Beam walks per solver, a 15 N push with and without thrust for the first solver, and the
    max-push / max-slowdown rows described in the module docstring."""
    rows = [closed_loop_row("beam", s, duration_s=duration_s) for s in solvers]
    first = solvers[0]
    push = {thrust: closed_loop_row("push", first, thrust=thrust, duration_s=2.0, push_force_n=15.0)
            for thrust in (True, False)}
    rows += list(push.values())
    for thrust in (True, False):
        tried = [0.0, 8.0, 15.0]
        survived = [f for f in tried if (push[thrust]["survived"] if f == 15.0 else
                                         closed_loop_row("push", first, thrust=thrust, duration_s=2.0,
                                                         push_force_n=f)["survived"])]
        row = {c: None for c in CLOSED_LOOP_COLUMNS}
        row.update({k: push[thrust][k] for k in ("solver", "profile", "formulation", "horizon", "mode", "scenario",
                                                 "thrust", "seed", "latency", "slowdown", "period_ms", "on_miss")})
        row.update({"experiment": "max_push", "status": "ok", "survived": bool(survived),
                    "max_push_n": max(survived) if survived else None, "push_force_n": None})
        rows.append(row)
    for beam in rows[:len(solvers)]:
        row = {c: None for c in CLOSED_LOOP_COLUMNS}
        row.update({k: beam[k] for k in ("solver", "profile", "formulation", "horizon", "mode", "scenario", "thrust",
                                         "seed", "latency", "period_ms", "on_miss")})
        row.update({"experiment": "max_slowdown", "status": "ok", "survived": True, "slowdown": 1.0,
                    "max_slowdown": beam["period_ms"] * 1e-3 / beam["solve_time_max_s"]})
        rows.append(row)
    return write_closed_loop(out, rows)


_BUILT: dict[str, tuple[Path, Path]] = {}


def report_inputs(tmp_path_factory: Any) -> tuple[Path, Path]:
    """(replay results, closed-loop results), built once per test session and shared by the report,
    pick and browser tests."""
    if "inputs" not in _BUILT:
        base = tmp_path_factory.mktemp("report_inputs")
        _BUILT["inputs"] = (replay_results(base / "replay.parquet"), closed_loop_results(base / "closed_loop.parquet"))
    return _BUILT["inputs"]


#: The fixture's sweep: (horizons, formulations, replayed solvers).
HORIZON_SWEEP = ((5, 10), ("dense", "sparse", "partial:2"), "daqp,osqp,piqp")


def horizon_inputs(tmp_path_factory: Any) -> tuple[Path, Path]:
    """(replay results, closed-loop results) of a small real horizon sweep (module docstring), built once
    per test session."""
    if "horizon" in _BUILT:
        return _BUILT["horizon"]
    from qpbench_husky.cli import main as cli_main
    from qpbench_husky.closedloop.observers import QPLogObserver
    from qpbench_husky.closedloop.runner import run_scenario
    from qpbench_husky.closedloop.scenarios import RunOptions
    from qpbench_husky.log.compact import compact_dataset

    base = tmp_path_factory.mktemp("horizon_inputs")
    horizons, formulations, solvers = HORIZON_SWEEP
    logs = []
    for horizon in horizons:
        for formulation in formulations:
            name = f"beam-{formulation.replace(':', '')}-h{horizon}"
            run_scenario(RunOptions("beam", duration_s=0.5, solver="piqp", formulation=formulation, horizon=horizon),
                         observers=[QPLogObserver(base / "full" / name)])
            # every 10th QP of the 50-step log: standing and walking contact schedules
            compact_dataset(base / "full" / name, base / "logs" / name, every=10)
            logs.append(str(base / "logs" / name))
    replay = base / "replay.parquet"
    try:
        cli_main.main(["replay", *logs, "--solvers", solvers, "--modes", "cold", "--paths", "qpsolvers",
                       "--repeats", "3", "--min-time-ms", "0.2", "--out", str(replay), "--no-progress"])
    except SystemExit as exc:
        assert exc.code == 0, f"replay exited with {exc.code}"
    rows = []
    for horizon in horizons:
        beam = closed_loop_row("beam", "daqp", duration_s=1.0, horizon=horizon)
        push = closed_loop_row("push", "daqp", duration_s=2.0, push_force_n=15.0, horizon=horizon)
        search = {c: None for c in CLOSED_LOOP_COLUMNS}
        search.update({k: push[k] for k in ("solver", "profile", "formulation", "horizon", "mode", "scenario", "thrust",
                                            "seed", "latency", "slowdown", "period_ms", "on_miss")})
        search.update({"experiment": "max_push", "status": "ok", "survived": push["survived"],
                       "max_push_n": 15.0 if push["survived"] else 0.0})
        rows += [beam, push, search]
    _BUILT["horizon"] = (replay, write_closed_loop(base / "closed_loop.parquet", rows))
    return _BUILT["horizon"]
