"""``qpbench-husky closed-loop``: every chosen solver configuration in the MPC loop, one row per run.

Layer: cli.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import click

from .target import _targets_option

__all__ = ["command", "results_table", "TABLE_COLUMNS"]

#: (column, header, format) of the printed table.
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("experiment", "experiment", "s"), ("solver", "solver", "s"), ("profile", "profile", "s"),
    ("formulation", "form", "s"), ("horizon", "H", "d"), ("mode", "mode", "s"), ("scenario", "scenario", "s"), ("thrust", "thrust", "b"),
    ("seed", "seed", "d"), ("latency", "latency", "s"), ("status", "status", "s"), ("survived", "survived", "b"),
    ("t_fail_s", "t_fail s", ".2f"), ("qp_failures", "QP fails", "d"), ("deadline_misses", "misses", "d"),
    ("solve_time_median_s", "solve med ms", "ms"), ("du0_max_n", "du0 max N", ".3g"),
    ("max_push_n", "max push N", ".1f"), ("max_slowdown", "max slowdown", ".3g"),
    ("target_instructions_p99", "insns p99", ".3g"), ("min_clock_hz", "min clock MHz", "MHz"),
)


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if spec == "b":
        return "yes" if bool(value) else "no"
    if spec == "ms":
        return f"{float(value) * 1e3:.3f}"
    if spec == "MHz":
        return f"{float(value) / 1e6:.4g}"
    if spec == "d":
        return str(int(value))
    if spec == "s":
        return str(value)
    return format(float(value), spec)


def results_table(rows: list[dict[str, Any]]) -> str:
    """A plain aligned text table of results rows (the columns of :data:`TABLE_COLUMNS`)."""
    cells = [[header for _, header, _ in TABLE_COLUMNS]]
    cells += [[_fmt(row.get(col), spec) for col, _, spec in TABLE_COLUMNS] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(TABLE_COLUMNS))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in cells)


def _names(text: str, what: str) -> tuple[str, ...]:
    from ._lists import comma_names

    return comma_names(text, f"--{what}")


def _thrust(text: str) -> tuple[bool, ...]:
    from ..errors import InputError

    values = []
    for name in _names(text, "thrust"):
        if name not in ("on", "off"):
            raise InputError(f"--thrust: {name!r} is not on or off")
        values.append(name == "on")
    return tuple(values)


@click.command(name="closed-loop")
@click.option("--solvers", default="all", show_default=True, help="Solvers in the loop: all, or a comma-separated list.")
@click.option("--settings", default="default", show_default=True,
              help="Settings profiles (default, low_accuracy, mid_accuracy, high_accuracy; comma-separated or all).")
@click.option("--formulations", default="dense", show_default=True,
              help="dense, sparse, partial:B (condensed in blocks of B steps; comma-separated).")
@click.option("--horizons", default="5", show_default=True,
              help="MPC horizons in steps (comma-separated, e.g. 5,10,20,40); each runs every formulation.")
@click.option("--modes", default="cold", show_default=True, help="cold, warm (warm: previous plan shifted).")
@click.option("--scenarios", default="beam", show_default=True, help="beam, push, trot (comma-separated).")
@click.option("--thrust", "thrust_text", default="on", show_default=True, help="on, off or on,off.")
@click.option("--seeds", type=int, default=1, show_default=True,
              help="Seeds 0..N-1; each perturbs the start (mm, mrad) and the push onset (+-20 ms).")
@click.option("--push-force", "push_force_n", type=float, default=None,
              help="Push scenario: push magnitude in N (default: the scenario's 40 N).")
@click.option("--duration", "duration_s", type=float, default=None, help="Simulated seconds (default: each scenario's).")
@click.option("--latency", default="off", show_default=True,
              help="off | measured (solve wall time x slowdown) | fixed:MS | recorded:RESULTS.parquet | "
                   "target:NAME[-float32|-float64][@CLOCK][:cpi=low|high] (processor in the loop: each QP solved by "
                   "the C solver on the emulated core, latency = its cycles at CLOCK, e.g. target:cortex-m4f@168MHz; "
                   "precision default the target's FPU's, clock the part's, cpi high).")
@click.option("--slowdown", type=float, default=1.0, show_default=True,
              help="How much slower the target CPU is than this one (measured latency).")
@click.option("--period-ms", type=float, default=10.0, show_default=True, help="MPC period and solve deadline, ms.")
@click.option("--on-miss", type=click.Choice(["hold", "late"]), default="hold", show_default=True,
              help="Missed deadline: hold = drop the answer, apply the previous plan's next input; "
                   "late = apply the answer when it arrives.")
@click.option("--max-push", is_flag=True, help="Also bisect the largest push survived (0.5 N steps, up to 60 N).")
@click.option("--max-slowdown", is_flag=True,
              help="Also bisect the largest slowdown at which the beam walk survives (measured latency, 10 %).")
@click.option("--min-clock", is_flag=True,
              help="With --latency target:...: also bisect the lowest clock at which the beam walk survives (5 %).")
@click.option("--no-reference", is_flag=True, help="Skip the reference solve per step (no du0 columns).")
@click.option("--log", "log_dir", type=click.Path(path_type=Path), default=None,
              help="Log every run's QPs: one instance-log dataset per run under DIR, named by its configuration.")
@click.option("--workers", type=int, default=None,
              help="Local worker processes (default: the cores; 1 for measured latency).")
@click.option("--scheduler", default=None, help="Run on the Dask cluster at this address (tcp://HOST:PORT).")
@click.option("--timeout", "timeout_s", type=float, default=None,
              help="Wall-time limit per simulation, s (default 60 + 30 per simulated second).")
@click.option("--inline", is_flag=True, help="Run in this process (no crash isolation; for debugging).")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Results Parquet file (resumed if present).")
@_targets_option
@click.option("--json", "as_json", is_flag=True, help="Print the summary and rows as one JSON object.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar on stderr.")
def command(solvers: str, settings: str, formulations: str, horizons: str, modes: str, scenarios: str, thrust_text: str,
            seeds: int, push_force_n: float | None, duration_s: float | None, latency: str, slowdown: float,
            period_ms: float, on_miss: str, max_push: bool, max_slowdown: bool, min_clock: bool, no_reference: bool,
            log_dir: Path | None, workers: int | None, scheduler: str | None, timeout_s: float | None,
            inline: bool, out: Path, as_json: bool, progress: bool) -> None:
    """Run each combination of solver, profile, formulation, horizon, mode, scenario, thrust and seed in the
    MPC loop and write one row per run to --out: survival, tracking, thrust, friction, QP failures,
    in-loop solve times, deadline misses, and the first-input deviation from a reference solve.
    Rerunning the same command resumes: finished rows are kept and skipped."""
    from ..bench.profiles import parse_profiles
    from ..closedloop.benchmark import (
        Grid,
        check_timeout_s,
        expand,
        parse_horizons,
        recorded_latencies,
        resolve_solvers,
        run_closed_loop,
    )
    from ..closedloop.results import check_closed_loop_output, read_closed_loop_results
    from ..errors import InputError
    from ..execution import check_workers
    from ..output import check_output_dir

    recorded_path = None
    if latency.startswith("recorded:") or latency == "recorded":
        name = latency.partition(":")[2]
        if not name.strip():
            raise InputError("--latency recorded needs a results file: recorded:RESULTS.parquet")
        recorded_path = Path(name)
        if not recorded_path.is_file():
            why = "is a directory, not a results file" if recorded_path.is_dir() else "no such results file"
            raise InputError(f"--latency {latency}: {why}")
        latency = "recorded"
    if workers is not None:
        check_workers(workers)
    check_timeout_s(timeout_s)
    if scheduler:
        from ..execution import check_scheduler

        check_scheduler(scheduler)
    grid = Grid(solvers=resolve_solvers(solvers, latency), profiles=tuple(parse_profiles(settings)),
                formulations=_names(formulations, "formulations"), horizons=parse_horizons(horizons),
                modes=_names(modes, "modes"),
                scenarios=_names(scenarios, "scenarios"), thrust=_thrust(thrust_text), seeds=seeds,
                push_force_n=push_force_n, latency="off" if recorded_path else latency, slowdown=slowdown,
                period_ms=period_ms, on_miss=on_miss, max_push=max_push, max_slowdown=max_slowdown, min_clock=min_clock,
                duration_s=duration_s, reference=not no_reference,
                log_dir=None if log_dir is None else str(log_dir))
    configs = expand(grid)
    if recorded_path is not None:
        from dataclasses import replace

        configs = recorded_latencies(recorded_path, [replace(c, latency="recorded") for c in configs
                                                     if c.experiment == "run"])
        for config in configs:
            config.check()
    if log_dir is not None:
        check_output_dir(log_dir, f"--log {log_dir}")
    out_dir = out.absolute().parent
    check_output_dir(out_dir, f"--out {out}")
    if out.exists() and out.is_dir():
        raise InputError(f"--out {out}: is a directory, expected a .parquet file path")
    check_closed_loop_output(out)  # the output policy for the results file and its side files, before any run
    out_dir.mkdir(parents=True, exist_ok=True)
    if log_dir is not None:
        log_dir.mkdir(parents=True, exist_ok=True)
    options = {k: v for k, v in locals().items() if k in (
        "solvers", "settings", "formulations", "horizons", "modes", "scenarios", "thrust_text", "seeds", "push_force_n",
        "duration_s", "latency", "slowdown", "period_ms", "on_miss", "max_push", "max_slowdown", "min_clock",
        "no_reference", "workers", "scheduler", "timeout_s")}
    options["log_dir"] = None if log_dir is None else str(log_dir)
    options["recorded_from"] = None if recorded_path is None else str(recorded_path)
    summary = run_closed_loop(configs, out, workers=workers, scheduler=scheduler, timeout_s=timeout_s,
                              inline=inline, progress=progress, options=options)
    df, _ = read_closed_loop_results(out)
    keys = {c.key() for c in configs}
    from ..closedloop.results import KEY_COLUMNS

    rows = [r for r in df.to_dict("records") if tuple(
        None if isinstance(r[k], float) and math.isnan(r[k]) else r[k] for k in KEY_COLUMNS) in keys]
    if as_json:
        drop = {"trace_t_s", "trace_y_m", "trace_roll_rad", "trace_thrust_total_n", "mpc_t_s", "latency_s"}
        clean = [{k: _jsonable(v) for k, v in r.items() if k not in drop} for r in rows]
        click.echo(json.dumps({"summary": summary, "rows": clean}))
    else:
        click.echo(results_table(rows))
        click.echo(f"{summary['planned']} run, {summary['skipped']} resumed; ok {summary['ok']}, crashed "
                   f"{summary['crashed']}, timeout {summary['timeout']}; {summary['wall_s']:.1f} s -> {out}")


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, float) and math.isnan(value):
        return None
    if hasattr(value, "item"):
        return value.item()
    return value
