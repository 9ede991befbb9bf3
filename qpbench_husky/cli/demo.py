"""``qpbench-husky demo`` (what ``make demo`` runs): the project's main job, the default campaign.

It runs :func:`~qpbench_husky.campaign.demo_campaign` (the same as ``runners/demo.toml``):

1. simulate the beam walk (1.5 s) and a walk with a 15 N lateral push (1.5 s) with quadprog in the loop,
   logging every MPC QP (300);
2. replay the logged QPs across every installed solver at the default profile, cold and warm,
   through qpsolvers and through the native APIs;
3. run every solver in the closed loop (beam and push, thrust on and off), the max-push bisection
   and the max-slowdown search for three solvers;
4. where the target toolchain is installed, the target step: DAQP's C build solving every MPC QP of
   a 3 s beam walk on the emulated Cortex-M4F at 168 MHz, and the lowest clock it survives at
   (without the toolchain, one line says how to install it);
5. write ``report.md`` and the self-contained ``report.html`` and print the solver pick.

Everything goes to ``--out`` (default ``out/demo``). Rerunning reuses complete logs and resumes the
replay and the closed loop, so an interrupted demo costs only what was not done. ``--quick`` logs
250 QPs, replays them cold only, runs 2 s closed-loop scenarios and no bisections (about a minute on
an idle machine).

Layer: cli.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..errors import InputError

__all__ = ["command", "print_picks", "target_step_lines"]


def print_picks(picks: dict, report: str) -> None:
    """One line per (profile, mode): the recommended solver, then where the full report is."""
    for key, pick in picks.items():
        text = "no solver qualified" if pick is None else (
            f"{pick['solver']} ({pick['path']} path): p99 {pick['p99_s'] * 1e6:.0f} us, "
            f"median {pick['median_s'] * 1e6:.0f} us per QP")
        click.echo(f"solver pick, {key}: {text}")
    click.echo(f"full comparison: {report}")


def target_step_lines(closed_loop: Path) -> list[str]:
    """What the target step measured, one line per processor-in-the-loop row of ``closed_loop``."""
    from ..closedloop.results import read_closed_loop_results

    if not closed_loop.exists():
        return []
    df, _ = read_closed_loop_results(closed_loop)
    rows = df[df["latency"].astype(str).str.startswith("target:") & (df["status"] == "ok")]
    lines = []
    for r in rows.itertuples():
        build = f"{r.solver} on {r.target_name} ({r.target_precision}) at {r.target_clock_hz / 1e6:g} MHz"
        if r.experiment == "min_clock":
            lines.append(f"on the target: {r.solver} {r.target_name} {r.target_precision}: lowest clock the beam walk "
                         "survives " + (f"{r.min_clock_hz / 1e6:.4g} MHz" if r.min_clock_hz == r.min_clock_hz
                                        else f"not found ({r.error})"))
            continue
        n = len(r.latency_s) if r.latency_s is not None else 0
        lines.append(f"on the target: {build} in the loop, {r.scenario} {r.duration_s:g} s: "
                     f"{'survived' if r.survived else 'fell'}, {r.deadline_misses}/{n} deadline misses, "
                     f"{r.target_instructions_p99:,.0f} instructions per step p99 "
                     f"({r.solve_time_p99_s * 1e3:.1f} ms at the clock, high estimate)")
    return lines


@click.command(name="demo")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=Path("out/demo"), show_default=True,
              help="Directory for the QP logs, the results and the report.")
@click.option("--quick", is_flag=True, help="250 QPs replayed cold, 2 s closed-loop runs, no bisections (about a minute).")
@click.option("--duration", "duration_s", type=float, default=None,
              help="Cap on the simulated seconds of every run (default: the campaign's own).")
@click.option("--json", "as_json", is_flag=True, help="Print the simulation summaries, report paths and picks as JSON.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bars on stderr.")
@click.option("--force", is_flag=True, help="Let the report replace files in --out that qpbench-husky did not write.")
@click.option("--allow-dirty", is_flag=True,
              help="Write a committed report (under the repository's reports/) even from a tree with uncommitted "
                   "changes; the report then says so.")
def command(out_dir: Path, quick: bool, duration_s: float | None, as_json: bool, progress: bool, force: bool,
            allow_dirty: bool) -> None:
    """Simulate the scenarios with quadprog logging their QPs, replay them across all solvers, run the
    solvers in the closed loop, write report.md and report.html, and print the solver pick."""
    from ..campaign import demo_campaign, run_campaign
    from .pick import format_verdicts

    if duration_s is not None and not duration_s > 0:
        raise InputError(f"duration must be a positive number of seconds, got {duration_s}")
    from ..campaign import demo_target_missing

    missing = demo_target_missing()
    if missing is not None:
        click.echo(missing, err=True)
    campaign = demo_campaign(out_dir, quick=quick, duration_s=duration_s, target=missing is None)
    click.echo(f"demo: scenarios logged with quadprog -> replay across all solvers -> closed loop -> report, "
               f"in {out_dir}", err=True)
    result = run_campaign(campaign, progress=progress, force=force, allow_dirty=allow_dirty)
    if as_json:
        click.echo(json.dumps({"simulation": result["simulations"][0], "simulations": result["simulations"],
                               "report": result["report"], "report_html": result.get("report_html"),
                               "picks": result["picks"], "pick": result.get("pick"),
                               "target_step": target_step_lines(out_dir / "closed_loop.parquet"),
                               "target_step_skipped": missing}, default=str))
        return
    for sim in result["simulations"]:
        if sim is not None:
            end = "survived" if sim["survived"] else f"fell at {sim['t_fail_s']} s"
            click.echo(f"simulated {sim['scenario']} {sim['t_end_s']:g} s with {sim['solver']}: {end}, "
                       f"{sim['wall_s']:.1f} s wall")
    best = result.get("pick")
    if best is None:
        click.echo("solver pick (10 ms period, slowdown 1, margin 0.2): no configuration qualifies")
    else:
        click.echo(f"solver pick (10 ms period, slowdown 1, margin 0.2): {best['solver']} ({best['path']} path, "
                   f"{best['profile']}, {best['formulation']}, {best['mode']}): p99 {best['p99_s'] * 1e6:.0f} us, "
                   f"max {best['max_s'] * 1e6:.0f} us, {best['n_solved']}/{best['n_instances']} instances solved")
        click.echo(f"every configuration (qpbench-husky pick {out_dir}/*.parquet for another target):")
        for line in format_verdicts(result["configurations"]):
            click.echo(f"  {line}")
    for line in target_step_lines(out_dir / "closed_loop.parquet"):
        click.echo(line)
    click.echo(f"report: {result['report']} and {result.get('report_html')}")
