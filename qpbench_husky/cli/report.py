"""``qpbench-husky report RESULTS... --out DIR``: Markdown and self-contained HTML reports from
replay and closed-loop results (any mix), and the solver pick at the default target (layer: cli)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

__all__ = ["command", "echo_report_summary"]


@click.command(name="report")
@click.argument("results", nargs=-1, type=click.Path(path_type=Path))
@click.option("--out", "out_dir", type=click.Path(path_type=Path), required=True,
              help="Directory to write report.md (figures in DIR/figures/) and the self-contained report.html.")
@click.option("--force", is_flag=True, help="Replace report files in DIR that qpbench-husky did not write.")
@click.option("--json", "as_json", is_flag=True, help="Print the report summary (sections, figures, pick) as JSON.")
@click.option("--allow-dirty", is_flag=True,
              help="Write a committed report (under the repository's reports/) even from a tree with uncommitted "
                   "changes; the report then says so.")
def command(results: tuple[Path, ...], out_dir: Path, force: bool, as_json: bool, allow_dirty: bool) -> None:
    """Write DIR/report.md and DIR/report.html from RESULTS: replay results (qpbench-husky replay) and
    closed-loop results, in any mix; the kind of each file is read from its metadata. The pick in the
    report uses the default target (10 ms period, slowdown 1, margin 0.2); see `qpbench-husky pick`."""
    from ..report.build import write_report

    summary = write_report(list(results), out_dir, force=force, allow_dirty=allow_dirty)
    if as_json:
        click.echo(json.dumps(summary, default=str))
        return
    echo_report_summary(summary)


def echo_report_summary(summary: dict[str, Any]) -> None:
    """The written report's paths and its pick at the default target, two lines on stdout."""
    click.echo(f"report: {summary['report_md']}, {summary['report_html']}")
    best = summary["pick"]
    click.echo("pick: no configuration qualifies" if best is None else
               f"pick: {best['solver']} ({best['path']} path, {best['profile']}, {best['formulation']}, "
               f"{best['mode']}): p99 {best['p99_s'] * 1e6:.0f} us, max {best['max_s'] * 1e6:.0f} us, "
               f"{best['n_solved']}/{best['n_instances']} instances solved")
