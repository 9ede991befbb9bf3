"""``qpbench-husky pick RESULTS...``: rank solver configurations for an embedded target and say why
each one passed or failed (rules: :mod:`qpbench_husky.report.pick`; layer: cli)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from .target import _targets_option

__all__ = ["command", "format_verdicts"]


def format_verdicts(entries: list[dict]) -> list[str]:
    """One line per configuration: rank and PASS (UNTESTED when it passed every rule but was never
    run in the loop), or FAIL; the configuration, then the reason."""
    lines = []
    for e in entries:
        head = f"{e['rank']:>3}." if e["qualified"] else "  -."
        verdict = ("PASS" if e.get("loop_tested", True) else "UNTESTED") if e["qualified"] else "FAIL"
        horizon = f" H={e['horizon']}" if e.get("horizon", -1) >= 0 else ""
        lines.append(f"{head} {verdict} {e['solver']} {e['path']} {e['profile']} {e['formulation']}{horizon} "
                     f"{e['mode']}: {e['reason']}")
    return lines


@click.command(name="pick")
@click.argument("results", nargs=-1, type=click.Path(path_type=Path))
@click.option("--period-ms", type=float, default=10.0, show_default=True, help="Control period of the MPC (ms).")
@click.option("--slowdown", type=float, default=1.0, show_default=True,
              help="How many times slower the target CPU solves than the machine that measured.")
@click.option("--margin", type=float, default=0.2, show_default=True,
              help="Fraction of the period kept free for everything else in the control loop.")
@click.option("--tolerance", type=float, default=None,
              help="Bound on primal/dual residuals and duality gap of every replayed instance "
                   "(default: each profile's own validation tolerance).")
@click.option("--license", "license_", type=click.Choice(["permissive"]), default=None,
              help="Only solvers under a permissive license (BSD, MIT, Apache).")
@click.option("--codegen", is_flag=True,
              help="Rank only generated-C paths (codegen, codegen-float32), on the time measured inside C.")
@click.option("--no-dynamic-memory", is_flag=True, help="Only solvers that allocate no memory after setup.")
@click.option("--formulation", "formulations", default=None,
              help="Only these formulations (comma-separated: dense, sparse, partial:B); default: rank across all.")
@click.option("--horizon", "horizons", default=None,
              help="Only these MPC horizons (comma-separated steps); default: rank across all.")
@click.option("--target", "target", default=None, metavar="NAME[@CLOCK]",
              help="Judge the C builds on this emulated target (e.g. cortex-m4f@168MHz; the part's clock without "
                   "@; NAME-float32 for one precision): the high cycle estimate at CLOCK against the budget, RAM and "
                   "flash against the part's, and the processor-in-the-loop runs.")
@_targets_option
@click.option("--json", "as_json", is_flag=True, help="Print every configuration with its verdict as JSON.")
def command(results: tuple[Path, ...], period_ms: float, slowdown: float, margin: float, tolerance: float | None,
            license_: str | None, codegen: bool, no_dynamic_memory: bool, formulations: str | None,
            horizons: str | None, target: str | None, as_json: bool) -> None:
    """Rank the solver configurations in RESULTS (replay results, plus closed-loop results if any) for an
    embedded target. A configuration qualifies if slowdown x max(p99, max) solve time fits the period
    x (1 - margin), it met the tolerance on every replayed instance, its first-input error is <= 1 N,
    and the robot stayed up in every closed-loop run of it (never run in the loop: UNTESTED, ranked
    after every tested one). Qualified ones rank by time margin, then accuracy, across formulations and
    horizons ("the fastest configuration that keeps the robot up at this target") unless --formulation /
    --horizon keep some; every configuration is printed with the reason it passed or failed. With
    --target, the C builds on that target instead."""
    from ..closedloop.benchmark import parse_horizons
    from ..report.inputs import load_results
    from ..report.pick import PickRules, pick_configurations, rules_dict
    from ._lists import comma_names

    rules = PickRules(period_ms=period_ms, slowdown=slowdown, margin=margin, tolerance=tolerance,
                      license=license_, codegen=codegen, no_dynamic_memory=no_dynamic_memory,
                      formulations=None if formulations is None else comma_names(formulations, "--formulation"),
                      horizons=None if horizons is None else parse_horizons(horizons, "--horizon"),
                      target=target)
    entries = pick_configurations(load_results(list(results)), rules)
    if as_json:
        click.echo(json.dumps({"rules": rules_dict(rules), "configurations": entries}, default=str))
        return
    n_ok = sum(e["qualified"] for e in entries)
    choice = rules.target_choice
    where = (f"{choice.text} ({choice.target.part}: {choice.target.ram_bytes:,} B RAM, {choice.target.flash_bytes:,} B "
             f"flash), high cycle estimate" if choice else f"slowdown {slowdown:g}")
    click.echo(f"target: {period_ms:g} ms period, {where}, margin {margin:g} -> "
               f"{rules.budget_s * 1e6:,.0f} us per solve; {n_ok} of {len(entries)} configurations qualify")
    for line in format_verdicts(entries):
        click.echo(line)
