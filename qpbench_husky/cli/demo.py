"""``qpbench-husky demo`` (what ``make demo`` runs): the project's main job on its built-in defaults.

1. Simulate the beam walk (10 s, quadprog in the loop, dense formulation) and log every MPC QP.
2. Replay the logged QPs across every installed solver at the default profile, cold and warm
   (step order, previous solution shifted), through qpsolvers and through the native APIs.
3. Write the comparison report with the solver pick and print the pick.

Everything goes to ``--out`` (default ``out/demo``). Rerunning reuses a complete log and resumes the
replay (finished cells are skipped), so an interrupted demo costs only what was not done.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..errors import InputError

__all__ = ["command", "DEMO_DURATION_S"]

DEMO_DURATION_S = 10.0


def _log_is_complete(log_dir: Path) -> bool:
    from ..log.reader import open_dataset

    if not (log_dir / "_manifest.json").exists():
        return False
    open_dataset(log_dir)  # raises DatasetError if it is not ours or unreadable
    return True


@click.command(name="demo")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=Path("out/demo"), show_default=True,
              help="Directory for the QP log, the replay results and the report.")
@click.option("--duration", "duration_s", type=float, default=DEMO_DURATION_S, show_default=True,
              help="Simulated seconds of beam walking (100 QPs per second).")
@click.option("--json", "as_json", is_flag=True, help="Print the simulation summary and the picks as JSON.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bars on stderr.")
def command(out_dir: Path, duration_s: float, as_json: bool, progress: bool) -> None:
    """Log a 10 s beam walk's QPs, replay them across all solvers, report and pick a solver."""
    from ..bench.campaign import CampaignConfig
    from ..bench.replay import replay
    from ..report.replay_report import write_replay_report
    from ..runner import run_scenario, summary_table
    from ..scenarios import RunOptions
    from ..solvers import available_solvers

    if not duration_s > 0:
        raise InputError(f"duration must be a positive number of seconds, got {duration_s}")
    log_dir = out_dir / f"beam-dense-{duration_s:g}s"
    sim_summary = None
    if _log_is_complete(log_dir):
        click.echo(f"[1/3] reusing the complete QP log {log_dir}", err=True)
    else:
        if log_dir.exists() and any(log_dir.iterdir()):
            raise InputError(f"{log_dir} holds an incomplete log (a crashed run?); move it away and rerun")
        click.echo(f"[1/3] beam walk, {duration_s:g} s, logging every MPC QP to {log_dir}", err=True)
        out_dir.mkdir(parents=True, exist_ok=True)
        result = run_scenario(RunOptions("beam", duration_s=duration_s, log_dir=log_dir, progress=progress))
        sim_summary = result.summary
        if not as_json:
            click.echo(summary_table(sim_summary))
    results = out_dir / "replay.parquet"
    solvers = tuple(info.name for info in available_solvers())
    click.echo(f"[2/3] replaying across {', '.join(solvers)} (cold and warm; qpsolvers and native paths) -> "
               f"{results}", err=True)
    config = CampaignConfig(solvers=solvers, profiles=("default",), modes=("cold", "warm"),
                            paths=("qpsolvers", "native"))
    replay([log_dir], config, results, progress=progress, options={"command": "demo"})
    report_md = out_dir / "report.md"
    click.echo(f"[3/3] report -> {report_md}", err=True)
    summary = write_replay_report(results, report_md)
    if as_json:
        click.echo(json.dumps({"simulation": sim_summary, "report": str(report_md), "picks": summary["picks"]}))
        return
    for key, pick in summary["picks"].items():
        text = "no solver solved every instance" if pick is None else (
            f"{pick['solver']} ({pick['path']} path): p99 {pick['p99_s'] * 1e6:.0f} us, "
            f"median {pick['median_s'] * 1e6:.0f} us per QP")
        click.echo(f"solver pick, {key}: {text}")
    click.echo(f"full comparison: {report_md}")
