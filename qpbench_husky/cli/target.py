"""``qpbench-husky target``: the embedded target path's tools, sources, builds and results.

Sub-commands: ``check`` (one line per tool: present / missing), ``fetch`` (DAQP's C sources into
the cache: an install step), ``list`` (the targets table), ``build`` (one firmware image, also for
a board), ``export`` (a dataset as the frames file a board reads), ``import`` (a board's log as
replay rows), ``summary`` (per solver, target and precision: instructions, cycles, footprint,
accuracy). ``--targets FILE`` adds user targets (sets ``QPBENCH_HUSKY_TARGETS`` for the run).

Layer: cli.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import click

__all__ = ["command"]


def _targets_option(fn: Any) -> Any:
    def set_env(ctx: click.Context, param: click.Parameter, value: tuple[Path, ...]) -> None:
        if value:
            from ..target.table import TARGETS_ENV, load_targets

            os.environ[TARGETS_ENV] = os.pathsep.join(str(p) for p in value)
            load_targets()  # a malformed file: one line, before any work

    return click.option("--targets", "targets_files", multiple=True, type=click.Path(path_type=Path),
                        expose_value=False, callback=set_env, is_eager=True,
                        help="A TOML file of extra targets (same form as the shipped table); repeatable.")(fn)


@click.group("target", context_settings={"help_option_names": ["-h", "--help"]})
def command() -> None:
    """The C solvers on an embedded target: emulated Cortex-M7, Cortex-M4F, Cortex-A72 (QEMU), or a
    board. Replay on it with `qpbench-husky replay DATASET --paths target:cortex-m4f-float32`."""


@command.command("check")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list instead of lines.")
def check(as_json: bool) -> None:
    """Say, one line per tool, whether the target path's tools and sources are here."""
    from ..codegen.daqp_source import daqp_sources_present, daqp_version
    from ..target.toolchain import DEBIAN_PACKAGES, check_tools

    rows = [{"tool": s.tool.name, "present": s.present, "detail": s.detail, "package": s.tool.package}
            for s in check_tools()]
    daqp = daqp_sources_present()
    rows.append({"tool": f"daqp-sources-{daqp_version()}", "present": daqp is not None,
                 "detail": str(daqp) if daqp else "not fetched: run `qpbench-husky target fetch`", "package": "PyPI sdist"})
    if as_json:
        click.echo(json.dumps(rows, indent=1))
        return
    for r in rows:
        click.echo(f"{r['tool']}: {'present' if r['present'] else 'missing'} ({r['detail']})")
    if not all(r["present"] for r in rows):
        click.echo(f"install the tools with: apt-get install -y {' '.join(DEBIAN_PACKAGES)}")


@command.command("fetch")
@click.option("--json", "as_json", is_flag=True, help="Print where the sources are, as JSON.")
def fetch(as_json: bool) -> None:
    """Fetch DAQP's C sources (its PyPI source distribution, through pip) into the cache, once."""
    from ..codegen.daqp_source import fetch_daqp_sources

    path = fetch_daqp_sources()
    click.echo(json.dumps({"daqp_sources": str(path)}) if as_json else f"DAQP sources in {path}")


@command.command("list")
@_targets_option
@click.option("--json", "as_json", is_flag=True, help="Print the table as JSON.")
def list_targets(as_json: bool) -> None:
    """The targets table: machine, FPU precision, reference part with its clock, RAM and flash."""
    from ..tables import text_table
    from ..target.table import load_targets

    rows = [{"target": t.name, "kind": t.kind, "machine": t.machine or t.qemu or "-", "fpu": t.fpu_precision,
             "part": t.part, "clock_mhz": t.clock_hz / 1e6, "ram_kb": t.ram_bytes // 1024,
             "flash_kb": t.flash_bytes // 1024, "source": t.source} for t in load_targets().values()]
    click.echo(json.dumps(rows, indent=1) if as_json else text_table([{k: str(v) for k, v in r.items()} for r in rows]))


@command.command("build")
@_targets_option
@click.option("--target", "target_name", required=True, help="A target of `target list` (also a board).")
@click.option("--solver", required=True, help="daqp, osqp or qoco.")
@click.option("--precision", default="float64", show_default=True, help="float64 or float32.")
@click.option("--formulation", default="dense", show_default=True, help="OSQP only: the fixed structure's formulation.")
@click.option("--out", "out", type=click.Path(path_type=Path), default=None,
              help="Copy the image (image.elf, image.map, image.json) into this folder.")
@click.option("--json", "as_json", is_flag=True, help="Print the image's facts as JSON.")
def build(target_name: str, solver: str, precision: str, formulation: str, out: Path | None, as_json: bool) -> None:
    """Build one firmware image (cached) and print its footprint and double-precision check."""
    import shutil

    from ..target.build import built_image, check_build
    from ..target.table import get_target

    check_build(solver, precision)
    target = get_target(target_name)
    image = built_image(solver, target, precision, formulation, 5)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        for name in ("image.elf", "image.map", "image.json"):
            shutil.copy2(image.root / name, out / name)
    fp = image.meta["footprint"]
    facts = {"image": str((out or image.root) / "image.elf"), "solver": solver, "target": target.name,
             "precision": precision, **{k: v for k, v in fp.items() if k != "groups"},
             "double_precision_code": image.meta["double_precision_code"]}
    if as_json:
        click.echo(json.dumps(facts, indent=1))
        return
    click.echo(f"{facts['image']}: solver code {fp['solver_code_bytes']} B, constants {fp['solver_const_bytes']} B, "
               f"static RAM {fp['solver_static_ram_bytes']} B (image: flash {fp['image_flash_bytes']} B)")
    if precision == "float32":
        doubles = image.meta["double_precision_code"]
        click.echo("pure single precision" if not doubles else "double-precision code: " + "; ".join(doubles))


@command.command("export")
@_targets_option
@click.argument("dataset", type=click.Path(path_type=Path))
@click.option("--target", "target_name", required=True, help="The board (or emulated target) it is for.")
@click.option("--solver", required=True, help="daqp, osqp or qoco.")
@click.option("--precision", default="float64", show_default=True, help="float64 or float32.")
@click.option("--limit", default=None, type=int, help="Only the first N instances.")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), help="The frames file to write.")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
def export(dataset: Path, target_name: str, solver: str, precision: str, limit: int | None, out: Path,
           as_json: bool) -> None:
    """Write DATASET's QPs as the frames file the firmware reads (and OUT.json, for `target import`)."""
    from ..bench.sources import load_source
    from ..bench.warmstart import layout_from_meta
    from ..errors import InputError
    from ..output import check_output_file
    from ..target.build import check_build
    from ..target.frames import encode_qp
    from ..target.importer import frames_sidecar, write_frames
    from ..target.table import get_target

    check_build(solver, precision)
    target = get_target(target_name)
    check_output_file(out, "target export --out")  # before any work: never into a dataset, a link or a device
    check_output_file(frames_sidecar(out), "target export --out (its .json sidecar)")
    if limit is not None and limit < 1:
        raise InputError(f"--limit must be >= 1, got {limit}")
    source = load_source(dataset, limit)
    frames: list[bytes] = []
    ids: list[str] = []
    for inst in source.instances:
        if inst.invalid:
            continue
        encoded = encode_qp(solver, inst.problem, layout_from_meta(inst.meta), 4 if precision == "float32" else 8)
        frames.append(encoded.frame(len(frames) + 1))
        ids.append(inst.instance_id)
    side = write_frames(frames, ids, out, {"dataset": str(Path(dataset).resolve()), "dataset_label": source.label,
                                            "solver": solver, "target": target.name, "precision": precision})
    if as_json:
        click.echo(json.dumps({"frames": str(out), "sidecar": str(side), "n_frames": len(frames),
                               "bytes": out.stat().st_size}))
    else:
        click.echo(f"wrote {len(frames)} frames to {out} ({out.stat().st_size} B) and {side}")


@command.command("emulate")
@_targets_option
@click.argument("frames", type=click.Path(path_type=Path))
@click.option("--target", "target_name", required=True, help="An emulated Cortex-M target (cortex-m7, cortex-m4f).")
@click.option("--log", "log_file", required=True, type=click.Path(path_type=Path), help="The log to write.")
@click.option("--json", "as_json", is_flag=True, help="Print the exit status as JSON.")
def emulate(frames: Path, target_name: str, log_file: Path, as_json: bool) -> None:
    """Run the firmware on FRAMES (from `target export`) in QEMU as a board runs it under a
    debugger: frames read from the file, one line per QP written to LOG (for `target import`)."""
    from ..errors import InputError
    from ..output import check_output_file, special_file
    from ..target.build import built_image
    from ..target.importer import emulate_frames_file, frames_sidecar
    from ..target.table import get_target

    target = get_target(target_name)
    what = special_file(frames)
    if what is not None:
        raise InputError(f"{frames}: is {what}; expected the frames file written by `target export`")
    sidecar_path = frames_sidecar(frames)
    try:
        side = json.loads(sidecar_path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{sidecar_path}: cannot read the frames' sidecar ({exc})") from None
    missing = [k for k in ("solver", "precision") if not isinstance(side, dict) or not isinstance(side.get(k), str)]
    if missing:
        raise InputError(f"{sidecar_path}: not a sidecar of `target export` (no {', '.join(missing)})")
    check_output_file(log_file, "target emulate --log")
    image = built_image(side["solver"], target, side["precision"], None, None)
    rc = emulate_frames_file(image, target, frames, log_file)
    if as_json:
        click.echo(json.dumps({"log": str(log_file), "status": rc}))
    else:
        click.echo(f"{log_file}: firmware exited with status {rc}")
    if rc != 0:
        from ..errors import QpbenchError

        raise QpbenchError(f"the firmware exited with status {rc} (70: a fault; see {log_file})")


@command.command("import")
@_targets_option
@click.argument("log_file", type=click.Path(path_type=Path))
@click.option("--frames", "sidecar", required=True, type=click.Path(path_type=Path),
              help="The .json written beside the frames file by `target export`.")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), help="Results Parquet file.")
@click.option("--progress/--no-progress", default=False, help="Progress bar on stderr.")
@click.option("--json", "as_json", is_flag=True, help="Print the replay summary as JSON.")
def import_log(log_file: Path, sidecar: Path, out: Path, progress: bool, as_json: bool) -> None:
    """Turn a firmware log (a board's, or an emulator transcript) into replay rows of the path
    target:TARGET[-float32], with the same KKT check and |du0| as every replay."""
    from ..bench.plan import CampaignConfig
    from ..bench.replay import replay
    from ..errors import InputError
    from ..target.importer import IMPORT_ENV, read_board_log

    board = read_board_log(log_file, sidecar)  # malformed: one line, before any work
    side = board.sidecar
    if board.solver != side.get("solver"):
        raise InputError(f"{log_file}: firmware of {board.solver!r}, but {sidecar} exported {side.get('solver')!r}")
    os.environ[IMPORT_ENV] = f"{log_file.resolve()}{os.pathsep}{sidecar.resolve()}"
    path = f"target:{side['target']}" + ("-float32" if side.get("precision") == "float32" else "")
    config = CampaignConfig(solvers=(str(side["solver"]),), paths=(path,), timing=False)
    report = replay([side["dataset"]], config, out, progress=progress, limit=len(side.get("instances", [])) or None,
                    options={"import": str(log_file), "frames": str(sidecar)})
    if as_json:
        click.echo(json.dumps(report.to_json(), indent=1, default=str))
    else:
        click.echo(f"{out}: {report.n_rows_written} rows from {len(board.by_instance)} result lines of {log_file}")


@command.command("summary")
@click.argument("results", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the table as JSON records.")
def summary(results: tuple[Path, ...], as_json: bool) -> None:
    """Per solver, target, precision and formulation of the target rows in RESULTS: instructions per
    QP (median, p99, max), cycles, time at the part's clock (high estimate), footprint, accuracy."""
    import pandas as pd

    from ..bench.results import read_results
    from ..tables import text_table
    from ..target.facts import target_facts

    facts = target_facts(pd.concat([read_results(p)[0] for p in results], ignore_index=True))
    if as_json:
        click.echo(facts.to_json(orient="records", indent=1, double_precision=15))
        return
    if facts.empty:
        click.echo("no target rows")
        return
    def num(value: Any, fmt: str, scale: float = 1.0) -> str:
        return "-" if value is None or value != value else format(value * scale, fmt)

    rows = [{"solver": r.solver, "target": r.target, "precision": r.precision, "form": r.formulation,
             "solved": f"{r.solved_fraction:.2f}", "insns med": num(r.instructions_median, ",.0f"),
             "p99": num(r.instructions_p99, ",.0f"), "max": num(r.instructions_max, ",.0f"),
             "ms p99 (high)": num(r.time_high_p99_s, ".2f", 1e3), "code B": r.code_bytes, "const B": r.const_bytes,
             "static B": r.static_ram_bytes, "heap B": r.heap_peak_bytes, "stack B": r.stack_peak_bytes,
             "alloc": r.allocates_after_setup, "double": r.double_routines,
             "du0 max N": num(r.du0_max_n, ".2g")}
            for r in facts.itertuples()]
    click.echo(text_table([{k: str(v) for k, v in row.items()} for row in rows]))
