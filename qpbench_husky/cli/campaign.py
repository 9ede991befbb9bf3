"""``qpbench-husky campaign FILE.toml``: run a campaign definition (see ``runners/``) (layer: cli)."""

from __future__ import annotations

import json
from pathlib import Path

import click

__all__ = ["command"]


@click.command(name="campaign")
@click.argument("definition", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the simulation summaries and the picks as JSON.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bars on stderr.")
@click.option("--force", is_flag=True, help="Let the report and tables replace files qpbench-husky did not write.")
@click.option("--horizons", default=None,
              help="Replace every horizons list of the campaign (comma-separated steps, e.g. 5,10): a short trial "
                   "of a horizon sweep, which the full run later resumes.")
@click.option("--allow-dirty", is_flag=True,
              help="Write a committed report (under the repository's reports/) even from a tree with uncommitted "
                   "changes; the report then says so.")
def command(definition: Path, as_json: bool, progress: bool, force: bool, allow_dirty: bool,
            horizons: str | None) -> None:
    """Run the campaign in DEFINITION: simulate-and-log runs, a replay across solvers, closed-loop
    benchmark grids, a report. Rerunning resumes (complete logs are reused, finished replay cells
    skipped). Ends with the campaign's wall time, in all and per stage."""
    from ..campaign import load_campaign, run_campaign
    from ..closedloop.benchmark import parse_horizons
    from .demo import print_picks

    chosen = None if horizons is None else parse_horizons(horizons)
    result = run_campaign(load_campaign(definition, chosen), progress=progress, force=force, allow_dirty=allow_dirty)
    if as_json:
        click.echo(json.dumps(result))
        return
    if result["report"] is not None:
        print_picks(result["picks"], result["report"])
    for summary in result.get("closed_loop", []):
        click.echo(f"closed loop: {summary['planned']} run, {summary['skipped']} resumed; ok {summary['ok']}, "
                   f"crashed {summary['crashed']}, timeout {summary['timeout']}; {summary['wall_s']:.1f} s -> "
                   f"{summary['out']}")
        for table in summary.get("tables", []):
            click.echo(f"tables: {table}")
    stages = ", ".join(f"{name.replace('_', ' ')} {seconds:.0f} s" for name, seconds in result["stage_wall_s"].items())
    click.echo(f"campaign {result['campaign']}: {result['wall_s']:.0f} s wall ({stages})")
