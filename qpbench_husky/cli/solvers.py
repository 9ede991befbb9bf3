"""``qpbench-husky solvers``: the QP solvers qpsolvers finds here, with versions and matrix formats (layer: cli)."""

from __future__ import annotations

import json

import click

from ..solvers import available_solvers
from ..tables import text_table

__all__ = ["command"]


@click.command(name="solvers")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list of objects.")
def command(as_json: bool) -> None:
    """List every QP solver qpsolvers can call on this machine: the package that provides it, its
    version, and whether it takes dense or sparse matrices."""
    infos = available_solvers()
    if as_json:
        click.echo(json.dumps([info.as_dict() for info in infos]))
        return
    click.echo(text_table([{"solver": i.name, "package": i.distribution or "?", "version": i.version or "?",
                            "matrices": i.matrix_format} for i in infos]))
