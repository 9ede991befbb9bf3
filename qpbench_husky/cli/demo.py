"""``qpbench-husky demo`` (what ``make demo`` runs): the project's main job on its built-in defaults.

It runs the :data:`~qpbench_husky.campaign.DEMO` campaign (the same as ``runners/demo.toml``):

1. simulate the beam walk (10 s, quadprog in the loop, dense formulation), logging every MPC QP;
2. replay the logged QPs across every installed solver at the default profile, cold and warm
   (step order, previous solution shifted), through qpsolvers and through the native APIs;
3. write the comparison report and print the solver pick.

Everything goes to ``--out`` (default ``out/demo``). Rerunning reuses a complete log and resumes the
replay, so an interrupted demo costs only what was not done.

Layer: cli.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import click

from ..errors import InputError

__all__ = ["command"]


def print_picks(picks: dict, report: str) -> None:
    """One line per (profile, mode): the recommended solver, then where the full report is."""
    for key, pick in picks.items():
        text = "no solver solved every instance" if pick is None else (
            f"{pick['solver']} ({pick['path']} path): p99 {pick['p99_s'] * 1e6:.0f} us, "
            f"median {pick['median_s'] * 1e6:.0f} us per QP")
        click.echo(f"solver pick, {key}: {text}")
    click.echo(f"full comparison: {report}")


@click.command(name="demo")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=Path("out/demo"), show_default=True,
              help="Directory for the QP log, the replay results and the report.")
@click.option("--duration", "duration_s", type=float, default=10.0, show_default=True,
              help="Simulated seconds of beam walking (100 QPs per second).")
@click.option("--json", "as_json", is_flag=True, help="Print the simulation summary and the picks as JSON.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bars on stderr.")
def command(out_dir: Path, duration_s: float, as_json: bool, progress: bool) -> None:
    """Log a 10 s beam walk's QPs, replay them across all solvers, report and pick a solver."""
    from ..campaign import DEMO, SimulateStep, run_campaign
    from ..runner import summary_table

    if not duration_s > 0:
        raise InputError(f"duration must be a positive number of seconds, got {duration_s}")
    campaign = dataclasses.replace(
        DEMO, simulate=(SimulateStep("beam", out_dir / f"beam-dense-{duration_s:g}s", {"duration_s": duration_s}),),
        replay_out=out_dir / "replay.parquet", report_out=out_dir / "report.md")
    click.echo(f"demo: beam walk {duration_s:g} s -> QP log -> replay across all solvers -> report, in {out_dir}",
               err=True)
    result = run_campaign(campaign, progress=progress)
    simulation = result["simulations"][0]
    if as_json:
        click.echo(json.dumps({"simulation": simulation, "report": result["report"], "picks": result["picks"]}))
        return
    if simulation is not None:
        click.echo(summary_table(simulation))
    print_picks(result["picks"], result["report"])
