"""``qpbench-husky solvers``: the QP solvers qpsolvers finds here, with versions and matrix formats,
and the ones it knows but cannot call here (layer: cli)."""

from __future__ import annotations

import json

import click

from ..report.facts import solver_facts
from ..solvers import available_solvers, not_installed_solvers
from ..tables import text_table

__all__ = ["command"]


@click.command(name="solvers")
@click.option("--json", "as_json", is_flag=True,
              help="Print a JSON list of objects; solvers qpsolvers knows but cannot import here have "
                   "\"installed\": false.")
def command(as_json: bool) -> None:
    """List every QP solver qpsolvers can call on this machine: the package that provides it, its
    version, whether it takes dense or sparse matrices and its license; then the solvers qpsolvers has an interface
    for that are not installed (docs/solvers.md says why the open-source ones are not)."""
    infos = available_solvers()
    missing = not_installed_solvers()

    def license_of(name: str) -> str | None:
        facts = solver_facts(name)  # the solver-facts table (report/facts.py), where it has the solver
        return None if facts is None else facts.license

    if as_json:
        entries = [{**info.as_dict(), "license": license_of(info.name), "installed": True} for info in infos]
        entries += [{"name": name, "distribution": None, "version": None, "dense": None, "sparse": None,
                     "matrix_format": None, "license": license_of(name), "installed": False} for name in missing]
        click.echo(json.dumps(entries))
        return
    rows = [{"solver": i.name, "package": i.distribution or "?", "version": i.version or "?",
             "matrices": i.matrix_format, "license": license_of(i.name) or "?"} for i in infos]
    rows += [{"solver": name, "package": "-", "version": "-", "matrices": "not installed",
              "license": license_of(name) or "-"} for name in missing]
    click.echo(text_table(rows))
