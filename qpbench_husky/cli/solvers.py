"""``qpbench-husky solvers``: the QP solvers qpsolvers finds here, with versions and matrix formats,
and the ones it knows but cannot call here (layer: cli)."""

from __future__ import annotations

import json

import click

from ..solvers import available_solvers, not_installed_solvers
from ..tables import text_table

__all__ = ["command"]


@click.command(name="solvers")
@click.option("--json", "as_json", is_flag=True,
              help="Print a JSON list of objects; solvers qpsolvers knows but cannot import here have "
                   "\"installed\": false.")
def command(as_json: bool) -> None:
    """List every QP solver qpsolvers can call on this machine: the package that provides it, its
    version, and whether it takes dense or sparse matrices; then the solvers qpsolvers has an interface
    for that are not installed (the README's solver table says why the open-source ones are not)."""
    infos = available_solvers()
    missing = not_installed_solvers()
    if as_json:
        entries = [{**info.as_dict(), "installed": True} for info in infos]
        entries += [{"name": name, "distribution": None, "version": None, "dense": None, "sparse": None,
                     "matrix_format": None, "installed": False} for name in missing]
        click.echo(json.dumps(entries))
        return
    rows = [{"solver": i.name, "package": i.distribution or "?", "version": i.version or "?",
             "matrices": i.matrix_format} for i in infos]
    rows += [{"solver": name, "package": "-", "version": "-", "matrices": "not installed"} for name in missing]
    click.echo(text_table(rows))
