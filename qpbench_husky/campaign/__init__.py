"""Campaigns: simulate-and-log runs, a replay across solvers, and a report, defined in one TOML file.

The files in ``runners/`` are campaign definitions; ``qpbench-husky campaign FILE.toml`` runs one and
``qpbench-husky demo`` runs the built-in :data:`DEMO` campaign. Every step resumes: a complete log is
reused, finished replay cells are skipped, so an interrupted campaign costs only what was not done.

Format (paths relative to the directory the command runs in)::

    name = "beam-replay"                    # required
    description = "..."
    [[simulate]]                             # zero or more closed-loop runs whose QPs are logged
    scenario = "beam"                        # required; other keys are RunOptions fields:
    log = "out/beam-dense"                   #   required: the dataset directory
    duration_s = 10.0                        #   optional, and solver, formulation, horizon, seed, thrust, ...
    # formulations = ["dense", "partial:4"]  #   lists instead of formulation / horizon: one logged run per
    # horizons = [5, 10]                     #   combination, log = a folder of datasets SCENARIO-FORM-hH
    [replay]                                 # required unless there are [[closed_loop]] sections
    datasets = ["problems/beam-dense"]       # optional: more datasets besides the simulate logs
    solvers = "all"                          # or a list of names
    settings = ["default"]
    modes = ["cold"]
    paths = ["qpsolvers"]
    # every = 10; repeats = 3; timeout_s = 1.0  # optional: every k-th instance, timed repeats, per-call timeout
    # prefer_native = true                   # optional: native path where a solver has one, else qpsolvers
    out = "out/beam-replay.parquet"          # required
    [[closed_loop]]                          # zero or more closed-loop benchmark grids
    solvers = "all"                          # or a list; settings, formulations, horizons, modes, scenarios,
    thrust = ["on", "off"]                   #   seeds, push_force_n, latency, slowdown, period_ms,
    out = "out/closed_loop.parquet"          #   on_miss, max_push, max_slowdown, min_clock, duration_s (see
                                             #   qpbench_husky.closedloop.benchmark.Grid); out required
    [report]
    out = "out/beam-replay"                  # optional: a directory gets report.md and report.html of
                                             #   every results file of the campaign; a .md path a
                                             #   replay-only Markdown report (the default: results .md)

The closed-loop tables (Markdown) go to ``DIR/closed_loop.md`` beside the report, or without a
directory ``[report]`` beside each ``[[closed_loop]]`` results file (``.md``).

``qpbench-husky campaign FILE --horizons 5,10`` replaces the ``horizons`` list of every entry that has
one (a short trial of a horizon sweep; its results resume into the full run's files).

Every value is type-checked when the file is read (a key of the wrong type or an unknown key is one
line naming the file, the section and the key), and every output of the campaign (logs, results
files, report, tables) is checked against the output policy (:mod:`qpbench_husky.output`) before
its first step; two ``[[simulate]]`` entries may not log to the same directory. Reading the file is
:mod:`.parse`'s, the built-in demo :mod:`.demo`'s; this module runs a campaign.

Layer: campaign.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any

from ..errors import InputError
from .checks import check_inputs_and_outputs, log_is_complete, report_target, table_targets
from .demo import DEMO, DEMO_TARGET_LATENCY, demo_campaign, demo_target_missing, demo_toml
from .parse import load_campaign, parse_campaign
from .parse import strings as _strings
from .spec import Campaign, ClosedLoopSection, SimulateStep

__all__ = ["SimulateStep", "ClosedLoopSection", "Campaign", "load_campaign", "parse_campaign", "run_campaign", "DEMO",
           "demo_toml", "demo_campaign", "DEMO_TARGET_LATENCY", "demo_target_missing", "closed_loop_configs"]

log = logging.getLogger(__name__)


def _closed_loop_grid(section: ClosedLoopSection, src: str) -> tuple[Any, dict[str, Any]]:
    """The :class:`~qpbench_husky.closedloop.benchmark.Grid` of a section, and its run options."""
    from ..closedloop.benchmark import Grid, check_horizons, resolve_solvers

    v = section.values

    def strings(key: str, default: tuple[str, ...]) -> tuple[str, ...]:
        return _strings(v[key], key, src) if key in v else default

    thrust = []
    for t in strings("thrust", ("on",)):
        if t not in ("on", "off"):
            raise InputError(f"{src}: [[closed_loop]] thrust must be \"on\" or \"off\", got {t!r}")
        thrust.append(t == "on")
    from ..bench.profiles import parse_profiles

    grid = Grid(solvers=resolve_solvers(v.get("solvers", "all") if v.get("solvers", "all") == "all"
                                        else list(_strings(v["solvers"], "solvers", src)), str(v.get("latency", "off"))),
                profiles=tuple(parse_profiles(",".join(strings("settings", ("default",))))),
                formulations=strings("formulations", ("dense",)),
                horizons=check_horizons(v["horizons"] if isinstance(v.get("horizons"), list) else [v.get("horizons", 5)],
                                        f"{src}: [[closed_loop]] horizons"),
                modes=strings("modes", ("cold",)),
                scenarios=strings("scenarios", ("beam",)), thrust=tuple(thrust), seeds=v.get("seeds", 1),
                push_force_n=v.get("push_force_n"), latency=str(v.get("latency", "off")),
                slowdown=v.get("slowdown", 1.0), period_ms=float(v.get("period_ms", 10.0)),
                on_miss=str(v.get("on_miss", "hold")), max_push=bool(v.get("max_push", False)),
                max_slowdown=bool(v.get("max_slowdown", False)), min_clock=bool(v.get("min_clock", False)),
                duration_s=v.get("duration_s"),
                reference=bool(v.get("reference", True)))
    from ..closedloop.benchmark import check_timeout_s
    from ..execution import check_workers

    if v.get("workers") is not None:
        check_workers(v["workers"], f"{src}: [[closed_loop]] workers")
    check_timeout_s(v.get("timeout_s"), f"{src}: [[closed_loop]] timeout_s")
    return grid, {"workers": v.get("workers"), "timeout_s": v.get("timeout_s")}


def closed_loop_configs(campaign: Campaign) -> list[list[Any]]:
    """Every [[closed_loop]] section's checked run configurations, in order (:class:`InputError`
    naming the first bad one): what the campaign checks before its first step."""
    from ..closedloop.benchmark import expand

    return [expand(_closed_loop_grid(section, campaign.name)[0]) for section in campaign.closed_loop]


def _run_closed_loop_sections(campaign: Campaign, progress: bool, force: bool) -> list[dict[str, Any]]:
    """Run every [[closed_loop]] section (all checked first) and write its markdown tables."""
    from ..closedloop.benchmark import expand, run_closed_loop
    from ..closedloop.results import read_closed_loop_results
    from ..closedloop.tables import closed_loop_markdown
    from ..output import OutputDir
    from ..report.provenance import provenance_of

    planned = []
    for section in campaign.closed_loop:
        grid, execution = _closed_loop_grid(section, campaign.name)
        planned.append((section, expand(grid), execution))
    summaries = []
    for section, configs, execution in planned:
        section.out.parent.mkdir(parents=True, exist_ok=True)
        summaries.append(run_closed_loop(configs, section.out, progress=progress,
                                         options={"campaign": campaign.name, **section.values}, **execution))
    tables = table_targets(campaign)
    import pandas as pd

    for target, outs in tables.items():
        read = [read_closed_loop_results(o) for o in outs]
        df = pd.concat([frame for frame, _ in read], ignore_index=True)
        provenance = provenance_of([s for _, sessions in read for s in sessions])
        with OutputDir(target.parent, f"{campaign.name}: tables {target}", force=force) as tables_dir:
            tables_dir.write(target.name, closed_loop_markdown(df, f"Closed-loop results: campaign {campaign.name}")
                             + "\n" + provenance.sentence() + "\n")
            tables_dir.commit()
    for summary in summaries:
        summary["tables"] = [str(t) for t, outs in tables.items() if Path(summary["out"]) in outs]
    return summaries


def run_campaign(campaign: Campaign, progress: bool = False, force: bool = False,
                 allow_dirty: bool = False) -> dict[str, Any]:
    """Run (or resume) every step; returns the simulation summaries, the report summary and the
    closed-loop summaries, with the wall time of the whole campaign (``wall_s``) and of each stage
    (``stage_wall_s``: simulate, replay, closed_loop, report; seconds). Every option and every output
    is checked before the first step; ``force`` lets the report and the tables replace files
    qpbench-husky did not write; ``allow_dirty``: write a committed report (under ``reports/``) even
    from a tree with uncommitted changes (see :mod:`qpbench_husky.report.provenance`)."""
    started = time.monotonic()
    stages: dict[str, float] = {}
    result = _run_stages(campaign, progress, force, allow_dirty, stages)
    result["stage_wall_s"] = {k: round(v, 1) for k, v in stages.items()}
    result["wall_s"] = round(time.monotonic() - started, 1)
    return result


def _run_stages(campaign: Campaign, progress: bool, force: bool, allow_dirty: bool,
                stages: dict[str, float]) -> dict[str, Any]:
    """:func:`run_campaign`'s steps; the wall time of each lands in ``stages`` as it ends."""
    mark = [time.monotonic()]

    def done(stage: str) -> None:
        now = time.monotonic()
        stages[stage] = now - mark[0]
        mark[0] = now

    from ..bench.paths import check_path_solvers
    from ..bench.plan import CampaignConfig
    from ..bench.replay import replay
    from ..closedloop.observers import QPLogObserver
    from ..closedloop.runner import run_scenario
    from ..closedloop.scenarios import RunOptions, check_options
    from ..report.provenance import check_publishable, provenance_of
    from ..report.replay_report import write_replay_report
    from ..solvers import available_solvers

    solvers = (tuple(info.name for info in available_solvers()) if campaign.solvers == "all"
               else check_path_solvers(campaign.solvers, campaign.paths))
    if campaign.report_out is not None:  # a committed report of a changed tree: refused before the long work
        check_publishable(provenance_of([], allow_dirty), campaign.report_out)
    runs = []
    for step in campaign.simulate:  # check every option before the first long run
        runs.append(RunOptions(step.scenario, progress=progress, **step.options))
        check_options(runs[-1])
    closed_loop_configs(campaign)  # a bad grid is refused before the simulations and the replay, not after
    check_inputs_and_outputs(campaign, runs, force)
    simulations: list[dict[str, Any] | None] = []
    for step, options in zip(campaign.simulate, runs):
        if log_is_complete(step.log):
            log.info("reusing the complete QP log %s", step.log)
            simulations.append(None)
            continue
        step.log.parent.mkdir(parents=True, exist_ok=True)
        simulations.append(run_scenario(options, observers=[QPLogObserver(step.log)]).summary)
    done("simulate")
    result: dict[str, Any] = {"campaign": campaign.name, "simulations": simulations, "report": None, "picks": []}
    if campaign.replay_out is not None:
        tuning = campaign.replay_tuning
        config = CampaignConfig(solvers=solvers, profiles=campaign.settings, modes=campaign.modes,
                                paths=campaign.paths, timeout_s=float(tuning.get("timeout_s", 1.0)))
        if "repeats" in tuning:
            config = dataclasses.replace(config, policy=dataclasses.replace(config.policy,
                                                                            min_repeats=tuning["repeats"]))
        if tuning.get("prefer_native"):
            from ..bench.native import NATIVE_BACKENDS

            config = dataclasses.replace(config, path_solvers=(
                ("qpsolvers", tuple(s for s in solvers if s not in NATIVE_BACKENDS)),))
        datasets = [s.log for s in campaign.simulate] + list(campaign.datasets)
        campaign.replay_out.parent.mkdir(parents=True, exist_ok=True)
        replay(datasets, config, campaign.replay_out, progress=progress, every=int(tuning.get("every", 1)),
               options={"campaign": campaign.name, **tuning})
        done("replay")
    if campaign.closed_loop:
        result["closed_loop"] = _run_closed_loop_sections(campaign, progress, force)
        done("closed_loop")
    report_out = report_target(campaign)
    if report_out is None:
        return result
    if report_out.suffix == ".md":  # a single Markdown replay report (the older form of [report] out)
        assert campaign.replay_out is not None  # parse_campaign refuses a .md report without a replay
        summary = write_replay_report(campaign.replay_out, report_out, force=force, allow_dirty=allow_dirty)
        result.update(report=str(report_out), picks=summary["picks"])
        done("report")
        return result
    # [report] out = DIR: report.md and report.html from every results file of the campaign.
    from ..report.build import write_report

    replayed = [campaign.replay_out] if campaign.replay_out is not None else []
    summary = write_report([*replayed, *_closed_loop_outs(campaign)], report_out, option=f"{campaign.name}: [report] out",
                           force=force, allow_dirty=allow_dirty)
    result.update(report=summary["report_md"], report_html=summary["report_html"], picks=summary["picks"],
                  pick=summary["pick"], configurations=summary["configurations"])
    done("report")
    return result


def _closed_loop_outs(campaign: Campaign) -> list[Path]:
    """The closed-loop results files of the campaign that exist, each once."""
    return sorted({section.out for section in campaign.closed_loop if section.out.exists()})


