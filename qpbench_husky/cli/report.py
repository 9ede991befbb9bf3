"""``qpbench-husky report RESULTS``: a Markdown comparison report and a solver pick from a replay (layer: cli)."""

from __future__ import annotations

import json
from pathlib import Path

import click

__all__ = ["command"]


@click.command(name="report")
@click.argument("results", type=click.Path(path_type=Path))
@click.option("--out", "out_md", type=click.Path(path_type=Path), default=None,
              help="Markdown file to write (default: RESULTS with .md); a runtime plot goes beside it.")
@click.option("--json", "as_json", is_flag=True, help="Print the per-solver summary and picks as JSON.")
def command(results: Path, out_md: Path | None, as_json: bool) -> None:
    """Write the comparison report of the replay results in RESULTS and print the solver pick."""
    from ..report.replay_report import write_replay_report

    out_md = out_md or results.with_suffix(".md")
    summary = write_replay_report(results, out_md)
    if as_json:
        click.echo(json.dumps(summary))
        return
    click.echo(f"report: {out_md}")
    for key, pick in summary["picks"].items():
        text = "no solver solved every instance" if pick is None else (
            f"{pick['solver']} ({pick['path']}): p99 {pick['p99_s'] * 1e6:.0f} us, median {pick['median_s'] * 1e6:.0f} us")
        click.echo(f"  pick {key}: {text}")
