"""``qpbench-husky replay``: every solver through qpsolvers (and native APIs) on logged instances (layer: cli)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import click

from ..errors import DatasetError, InputError
from ..vocabulary import MODES

__all__ = ["command"]

_MODE_ALIASES = {**{mode: mode for mode in MODES}, "sequence": "warm"}
#: Bounds of the per-call timeout (s: the deadline a worker is waited on must stay representable)
#: and of the timed repeats per cell.
MAX_TIMEOUT_S = 86400.0
MAX_REPEATS = 100_000


def _split(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _parse_solvers(text: str, paths: tuple[str, ...] = ()) -> tuple[str, ...]:
    import qpsolvers

    from ..bench.paths import check_path_solvers

    names = list(qpsolvers.available_solvers) if text.strip() == "all" else _split(text)
    if not names:
        raise InputError("--solvers: no solver given")
    return check_path_solvers(names, paths)


def _parse_modes(text: str) -> tuple[str, ...]:
    out = []
    for name in _split(text):
        if name not in _MODE_ALIASES:
            raise InputError(f"--modes: unknown mode {name!r} (choose from {', '.join(MODES)}; 'sequence' = warm)")
        out.append(_MODE_ALIASES[name])
    if not out:
        raise InputError("--modes: no mode given")
    return tuple(dict.fromkeys(out))


def _parse_paths(text: str) -> tuple[str, ...]:
    from ..bench.paths import check_paths
    from ..bench.worker_child import SOLVE_PATHS

    names = list(SOLVE_PATHS) if text.strip() == "all" else _split(text)
    if not names:
        raise InputError("--paths: no path given")
    return check_paths("--paths", names)


def _write_report(out: Path, report_dir: Path, force: bool) -> dict[str, Any]:
    """Write the report of the results ``out`` into ``report_dir``; return its summary (the
    ``report --json`` document)."""
    from ..report.build import write_report

    return write_report([out], report_dir, option="--report", force=force)


def _echo_report(summary: dict[str, Any], as_json: bool) -> None:
    """The report's lines of ``qpbench-husky report`` (none with ``--json``: the summary carries them)."""
    if not as_json:
        from .report import echo_report_summary

        echo_report_summary(summary)


def _us(value: float | None) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value * 1e6:.1f}"


def _table(summary: list[dict[str, Any]]) -> str:
    from ..tables import text_table

    rows = []
    for s in summary:
        n_valid = s["n_cells"] - s["outcomes"]["invalid-input"]
        rt = s["runtime_s"]
        rows.append({"solver": s["solver"], "profile": s["profile"], "mode": s["mode"], "path": s["path"],
                     "solved": f"{s['outcomes']['solved']}/{n_valid}", "median us": _us(rt["median"]),
                     "p90": _us(rt["p90"]), "p99": _us(rt["p99"]), "max": _us(rt["max"]),
                     "sgm": _us(rt["shifted_geometric_mean"])})
    return text_table(rows, align_right=("solved", "median us", "p90", "p99", "max", "sgm"))


@click.command(name="replay", context_settings={"show_default": True})
@click.argument("datasets", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--solvers", default="all", help="Comma-separated qpsolvers names, or 'all' installed ones.")
@click.option("--settings", "settings", default="default",
              help="Profiles: default, low_accuracy, mid_accuracy, high_accuracy (comma-separated, or 'all'); "
                   "qpbenchmark's meaning.")
@click.option("--modes", default="cold", help="cold, warm (= sequence: step order, initvals = previous "
                                              "solution shifted), or both comma-separated.")
@click.option("--paths", default="qpsolvers",
              help="Comma-separated: qpsolvers (solve_problem per call), native (set up once, update per "
                   "step), cvxpy (the MPC written in CVXPY, sparse instances), codegen / codegen-float32 "
                   "(generated C: osqp, qoco, daqp), target:NAME / target:NAME-float32 (the C solver on an "
                   "emulated target: cortex-m7, cortex-m4f, cortex-a72; `qpbench-husky target list`), or all.")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path),
              help="Results Parquet file; rerunning the same command resumes it.")
@click.option("--timeout", "timeout_s", default=1.0, type=float, help="Per-instance solver timeout, seconds.")
@click.option("--repeats", "min_repeats", default=5, type=int, help="Minimum timed repeats per cell.")
@click.option("--ci", "ci_percent", default=2.0, type=float, show_default=True,
              help="Adaptive repeats: stop once the median's 95 % confidence interval is within +-CI % "
                   "of it (between --repeats and --max-repeats). 0: the fixed rule of --min-time-ms.")
@click.option("--min-time-ms", default=2.0, type=float,
              help="With --ci 0: keep repeating until the repeats total at least this long, milliseconds.")
@click.option("--max-repeats", default=200, type=int, help="Upper bound on timed repeats per cell.")
@click.option("--timing/--no-timing", default=True,
              help="--no-timing: one call per cell (accuracy-only replay, fit for --workers > 1).")
@click.option("--workers", "n_workers", default=1, type=int, help="Local worker processes.")
@click.option("--scheduler", default=None, help="Address of a Dask distributed scheduler to run the work on.")
@click.option("--seed", default=0, type=int, help="Seed of the per-instance random solver order.")
@click.option("--limit", default=None, type=int, help="Replay only the first N instances of each dataset.")
@click.option("--every", default=1, type=int, show_default=True,
              help="Replay every K-th instance of each dataset, the first included (before --limit).")
@click.option("--reference/--no-reference", default=True,
              help="Compute a reference solution per instance (cost error, |delta u_0|).")
@click.option("--progress/--no-progress", default=True, help="Progress bar on stderr.")
@click.option("--report", "report_dir", default=None, type=click.Path(path_type=Path),
              help="Also write the report of OUT (DIR/report.md, DIR/report.html, as `qpbench-husky report "
                   "OUT --out DIR`) once the replay ends, in the same process.")
@click.option("--force", is_flag=True, help="Let --report replace report files that qpbench-husky did not write.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable per-solver summary.")
def command(datasets: tuple[Path, ...], solvers: str, settings: str, modes: str, paths: str, out: Path,
            timeout_s: float, min_repeats: int, ci_percent: float, min_time_ms: float, max_repeats: int, timing: bool,
            n_workers: int, scheduler: str | None, seed: int, limit: int | None, every: int, reference: bool,
            progress: bool, report_dir: Path | None, force: bool, as_json: bool) -> None:
    """Replay logged QP instances across solvers: runtime, accuracy, warm start, isolation.

    Every solver call runs in a worker subprocess (a crash or hang becomes an outcome); answers are
    judged by our own KKT check, never by the solver's flag. Results go to one Parquet file.
    """
    from ..bench.worker import close_prestarted, local_children, prestart_workers
    from ..execution import check_workers

    check_workers(n_workers)  # before any child is started
    if not 0 <= seed < 2**32:
        raise InputError(f"--seed must be a non-negative integer below 2**32, got {seed}")
    if not math.isfinite(timeout_s) or not 0 < timeout_s <= MAX_TIMEOUT_S:
        raise InputError(f"--timeout must be a positive number of seconds, at most {MAX_TIMEOUT_S:g}, got {timeout_s}")
    if min_repeats < 1 or max_repeats < min_repeats or max_repeats > MAX_REPEATS:
        raise InputError(f"--repeats ({min_repeats}) must be >= 1 and <= --max-repeats ({max_repeats}), "
                         f"at most {MAX_REPEATS}")
    if not math.isfinite(min_time_ms) or min_time_ms < 0:
        raise InputError(f"--min-time-ms must be >= 0, got {min_time_ms}")
    if not math.isfinite(ci_percent) or ci_percent < 0:
        raise InputError(f"--ci must be a percentage >= 0, got {ci_percent}")
    if report_dir is not None:
        from ..report.out_dir import check_report_dir

        check_report_dir(report_dir, "--report", force)  # before the long work, not after it
    if scheduler is None and n_workers >= 1:
        # Start the worker children first: their imports (numpy, qpsolvers, every solver) then run on
        # the other core while this process imports the harness and loads the data.
        prestart_workers(local_children(n_workers))
    try:
        from ..bench.plan import CampaignConfig
        from ..bench.profiles import not_applicable_reason, parse_profiles
        from ..bench.replay import replay
        from ..bench.timing import RepeatPolicy

        parsed_paths = _parse_paths(paths)
        config = CampaignConfig(
            solvers=_parse_solvers(solvers, parsed_paths), profiles=tuple(parse_profiles(settings)),
            modes=_parse_modes(modes), paths=parsed_paths, timing=timing,
            policy=RepeatPolicy(min_repeats=min_repeats, min_total_s=min_time_ms * 1e-3, max_repeats=max_repeats,
                                ci_rel=ci_percent * 1e-2 if ci_percent > 0 else None),
            timeout_s=timeout_s, seed=seed, reference=reference)
        options = {"datasets": [str(d) for d in datasets], "solvers": solvers, "settings": settings, "modes": modes,
                   "paths": paths, "out": str(out), "timeout_s": timeout_s, "min_repeats": min_repeats,
                   "ci_percent": ci_percent, "min_time_ms": min_time_ms, "max_repeats": max_repeats, "timing": timing, "workers": n_workers,
                   "scheduler": scheduler, "seed": seed, "limit": limit, "every": every, "reference": reference,
                   "report": None if report_dir is None else str(report_dir)}
        try:
            report = replay(list(datasets), config, out, n_workers=n_workers, scheduler=scheduler,
                            progress=progress, limit=limit, options=options, every=every)
        except DatasetError:
            # Unreadable datasets: the readable ones were replayed and saved; report those, then
            # say what was not read (exit 2).
            if report_dir is not None and out.exists():
                _echo_report(_write_report(out, report_dir, force), as_json)
            raise
        written = None if report_dir is None else _write_report(out, report_dir, force)
        if as_json:
            click.echo(json.dumps({**report.to_json(), "report": written}, indent=2, default=str))
            return
        click.echo(f"{out}: {report.n_rows_written} cells run, {report.n_cells_skipped} already done, "
                   f"{report.wall_time_s:.1f} s")
        timer = report.session["timer"]
        click.echo(f"timer resolution {timer['min_step_s'] * 1e9:.0f} ns, harness overhead "
                   f"{timer['harness_overhead_s'] * 1e9:.0f} ns per timed call; sgm shift 10 us")
        click.echo(_table(report.summary))
        if any(s["path"].startswith("target:") for s in report.summary):
            click.echo("target:* rows: time on the target at its part's clock from the high cycle estimate "
                       "(instructions, cycles low/high and footprint: the target_* columns; `qpbench-husky target "
                       "summary OUT`)")
        for solver in config.solvers:  # pairs left out of the results on purpose, with the reason
            for profile in config.profiles:
                reason = not_applicable_reason(solver, profile)
                if reason is not None:
                    click.echo(f"profile {profile!r} does not apply to {solver} (not run): {reason}")
        if written is not None:
            _echo_report(written, as_json)
    finally:
        close_prestarted()  # children nobody took (e.g. bad input found after they were started)
