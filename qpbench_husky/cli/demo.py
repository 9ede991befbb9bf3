"""``qpbench-husky demo`` (what ``make demo`` runs): the project's main job on its defaults.

For now: 5 s of the ``stand`` scenario, then its summary. Later issues add walking, replay and
benchmark steps here.
"""

from __future__ import annotations

import json
import textwrap

import click

__all__ = ["command", "DEMO_DURATION_S"]

DEMO_DURATION_S = 5.0


@click.command(name="demo")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar on stderr.")
def command(as_json: bool, progress: bool) -> None:
    """Run the built-in demonstration: stand for 5 s and report height, roll, pitch and speed."""
    from ..runner import run_scenario, summary_table
    from ..scenarios import RunOptions

    result = run_scenario(RunOptions(scenario="stand", duration_s=DEMO_DURATION_S, progress=progress))
    if as_json:
        click.echo(json.dumps(result.summary))
    else:
        click.echo("stand, 5 s of simulated time at 1 kHz:")
        click.echo(textwrap.indent(summary_table(result.summary), "  "))
