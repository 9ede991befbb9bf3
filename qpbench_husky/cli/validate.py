"""``qpbench-husky validate``: check datasets' schema and every instance's well-formedness.

Exit status: 0 if every instance of every dataset is valid, 1 if some are invalid (or a chunk fails
its checksum), 2 if some file could not be read at all or holds no instance (each such file gets
one line naming it; the others are still checked), or a tolerance is unusable.

Layer: cli.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click
from tqdm import tqdm

from ..log.validate import MAX_RTOL, PSD_RTOL, SYMMETRY_RTOL, DatasetReport, check_rtol, iter_validation

__all__ = ["command"]


def _check_one(path: Path, sym_rtol: float, psd_rtol: float) -> DatasetReport:
    report = DatasetReport(path)
    with tqdm(unit="QP", file=sys.stderr, desc=f"validate {path.name}", disable=None, leave=False) as bar:
        for report, _ in iter_validation(path, sym_rtol=sym_rtol, psd_rtol=psd_rtol):
            if bar.total is None and report.n_instances:
                bar.total = report.n_instances
            bar.update(report.n_checked - bar.n)
    return report


def _summary_line(report: DatasetReport) -> str:
    state = "complete" if report.complete else "INCOMPLETE (writer did not close)"
    corrupt = f", {len(report.corrupt)} corrupt chunks" if report.corrupt else ""
    return (f"{report.path}: schema v{report.schema_version}, {report.n_instances} instances, {state}, "
            f"{len(report.invalid)} invalid{corrupt}")


@click.command("validate")
@click.argument("datasets", metavar="DATASET...", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--sym-rtol", type=float, default=SYMMETRY_RTOL, show_default=True,
              help=f"Tolerance of the symmetry check of P, relative to max(1, max|P|); 0 to {MAX_RTOL:g}.")
@click.option("--psd-rtol", type=float, default=PSD_RTOL, show_default=True,
              help="Tolerance of the PSD check: smallest eigenvalue >= -tol * max(1, max|eigenvalue|); "
                   f"0 to {MAX_RTOL:g}.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON report for all datasets.")
def command(datasets: tuple[Path, ...], sym_rtol: float, psd_rtol: float, as_json: bool) -> int:
    """Validate each DATASET (directory or chunk file): schema version, shapes, finiteness
    (+inf only in h and ub, -inf only in lb), symmetry and PSD of P, lb <= ub. Prints one summary
    line per dataset, one line per invalid instance and one per chunk that fails its checksum."""
    sym_rtol = check_rtol("--sym-rtol", sym_rtol)
    psd_rtol = check_rtol("--psd-rtol", psd_rtol)
    reports = [_check_one(path, sym_rtol, psd_rtol) for path in datasets]
    for report in reports:
        if report.error is not None:
            click.echo(f"qpbench-husky: error: {report.error}", err=True)
            if report.schema_version is None:
                continue  # nothing was readable: no summary to give
        if not as_json:
            click.echo(_summary_line(report))
            for message in report.corrupt:
                click.echo(f"{message}")
            for instance_id, problems in report.invalid:
                click.echo(f"{report.path}: {instance_id}: invalid: {'; '.join(problems)}")
    if as_json:
        click.echo(json.dumps({"datasets": [r.to_json() for r in reports],
                               "all_valid": all(r.ok for r in reports)}, indent=1))
    if any(r.error is not None for r in reports):
        return 2
    return 1 if any(r.invalid or r.corrupt for r in reports) else 0
