"""``qpbench-husky export``: write a dataset's instances as qpsolvers .npz files or a qpbenchmark test set.

Layer: cli.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click
from tqdm import tqdm

from ..log.interop import export_npz, export_qpbenchmark
from ..log.reader import open_dataset
from ._log_options import parse_step_range

__all__ = ["command"]

FORMATS = ("qpsolvers-npz", "qpbenchmark")


@click.command("export")
@click.argument("dataset", type=click.Path(path_type=Path))
@click.argument("out_dir", metavar="DIR", type=click.Path(file_okay=False, path_type=Path))
@click.option("--format", "fmt", type=click.Choice(FORMATS), default="qpsolvers-npz", show_default=True,
              help="qpsolvers-npz: one DIR/<instance_id>.npz per problem (qpsolvers.Problem.load reads it); "
                   "qpbenchmark: DIR/<name>.parquet plus DIR/<name>.py for `qpbenchmark DIR/<name>.py run`.")
@click.option("--name", default="husky_mpc_qps", show_default=True,
              help="qpbenchmark test-set name (lowercase identifier).")
@click.option("--scenario", multiple=True, help="Only instances of this scenario (repeatable).")
@click.option("--steps", help="Only MPC steps START:STOP (half-open; either end may be empty).")
@click.option("--contact-mask", help="Only steps with this stance mask, 4 digits FL FR RL RR, e.g. 1001.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary.")
def command(dataset: Path, out_dir: Path, fmt: str, name: str, scenario: tuple[str, ...], steps: str | None,
            contact_mask: str | None, as_json: bool) -> int:
    """Export the instances of DATASET (filtered) to DIR for other tools."""
    data = open_dataset(dataset)
    filtered = bool(scenario or steps or contact_mask)
    instances = data.iter_instances(scenario=scenario or None, step_range=parse_step_range(steps),
                                    contact_mask=contact_mask)
    progress = tqdm(instances, total=None if filtered else len(data), unit="QP", file=sys.stderr,
                    desc=f"export {dataset.name}", disable=None)
    if fmt == "qpsolvers-npz":
        files = [str(path) for path in export_npz(progress, out_dir)]
        summary = {"format": fmt, "dataset": str(dataset), "out_dir": str(out_dir), "n_exported": len(files)}
        text = f"{len(files)} problems written to {out_dir}/ as .npz"
    else:
        parquet_path, py_path, count = export_qpbenchmark(progress, out_dir, name,
                                                          description=f"QP instances of {dataset}")
        summary = {"format": fmt, "dataset": str(dataset), "out_dir": str(out_dir), "n_exported": count,
                   "parquet": str(parquet_path), "test_set": str(py_path)}
        text = f"{count} problems written to {parquet_path}; run: qpbenchmark {py_path} run"
    click.echo(json.dumps(summary, indent=1) if as_json else text)
    return 0
