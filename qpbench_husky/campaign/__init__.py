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
its first step; two ``[[simulate]]`` entries may not log to the same directory.

Layer: campaign.
"""

from __future__ import annotations

import dataclasses
import logging
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import InputError
from .checks import check_distinct_logs, check_inputs_and_outputs, log_is_complete, report_target, table_targets
from .spec import (
    CLOSED_LOOP_TYPES,
    REPLAY_TUNING_TYPES,
    REPLAY_TYPES,
    RUN_OPTION_KEYS,
    SECTIONS,
    SIMULATE_TYPES,
    STRING,
    SWEEP_TYPES,
    TOP_TYPES,
    Campaign,
    ClosedLoopSection,
    SimulateStep,
    check_types,
)

__all__ = ["SimulateStep", "ClosedLoopSection", "Campaign", "load_campaign", "parse_campaign", "run_campaign", "DEMO",
           "demo_toml", "demo_campaign", "DEMO_TARGET_LATENCY", "demo_target_missing"]

log = logging.getLogger(__name__)

def _strings(value: Any, key: str, source: str) -> tuple[str, ...]:
    if isinstance(value, str):
        return (value,)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise InputError(f"{source}: {key} must be a string or a list of strings")
    return tuple(value)


def load_campaign(path: Path, horizons: Sequence[int] | None = None) -> Campaign:
    """Parse and check a campaign file; :class:`InputError` names the file and the problem.
    ``horizons`` replaces every ``horizons`` list of the file (see the module docstring)."""
    from ..output import special_file

    path = Path(path)
    special = special_file(path)
    if special is not None:
        raise InputError(f"{path}: not a campaign file: it is {special}")
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot read campaign ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text file (byte {exc.object[exc.start]:#04x} at offset "
                         f"{exc.start}); a campaign is TOML") from None
    return parse_campaign(text, str(path), horizons)


def _override_horizons(data: dict[str, Any], horizons: Sequence[int], src: str) -> None:
    """Put ``horizons`` in place of every ``horizons`` list of the campaign's entries."""
    entries = [e for key in ("simulate", "closed_loop") if isinstance(data.get(key), list)
               for e in data[key] if isinstance(e, dict) and "horizons" in e]
    if not entries:
        raise InputError(f"{src}: --horizons: no [[simulate]] or [[closed_loop]] entry of this campaign sweeps "
                         "horizons (a horizons list)")
    for entry in entries:
        entry["horizons"] = list(horizons)


def _simulate_steps(sim: dict[str, Any], src: str) -> list[SimulateStep]:
    """The logged runs of one [[simulate]] entry: one, or one per (formulation, horizon) of its lists."""
    options = {k: v for k, v in sim.items() if k in RUN_OPTION_KEYS}
    if not set(SWEEP_TYPES) & set(sim):
        return [SimulateStep(sim["scenario"], Path(sim["log"]), options)]
    from ..closedloop.benchmark import check_horizons

    for single, many in (("formulation", "formulations"), ("horizon", "horizons")):
        if single in sim and many in sim:
            raise InputError(f"{src}: give {single} or {many}, not both")
    formulations = _strings(sim.get("formulations", options.get("formulation", "dense")), "formulations", src)
    horizons = sim.get("horizons", options.get("horizon", 5))
    horizons = check_horizons(horizons if isinstance(horizons, list) else [horizons], f"{src}: horizons")
    # The log is a folder of datasets, one per combination, named by it (':' is no part of a name).
    return [SimulateStep(sim["scenario"], Path(sim["log"]) / f"{sim['scenario']}-{f.replace(':', '')}-h{h}",
                         {**options, "formulation": f, "horizon": h}) for h in horizons for f in formulations]


def parse_campaign(text: str, source: str, horizons: Sequence[int] | None = None) -> Campaign:
    """Parse and check a campaign's TOML text; errors name ``source``. ``horizons`` replaces every
    ``horizons`` list of the campaign (a short trial of a horizon sweep)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not valid TOML ({exc})") from None
    src = source
    if horizons is not None:
        _override_horizons(data, horizons, src)
    if not isinstance(data.get("name"), str):
        raise InputError(f"{src}: a campaign needs a name")
    check_types({k: v for k, v in data.items() if k not in SECTIONS}, TOP_TYPES, src)
    closed = []
    sections = data.get("closed_loop", [])
    if not isinstance(sections, list):
        raise InputError(f"{src}: closed_loop must be an array of tables ([[closed_loop]])")
    for i, sec in enumerate(sections):
        if not isinstance(sec, dict) or not isinstance(sec.get("out"), str):
            raise InputError(f"{src}: [[closed_loop]] entry {i + 1} needs an out path")
        check_types(sec, {**CLOSED_LOOP_TYPES, "out": STRING}, f"{src}: [[closed_loop]] entry {i + 1}")
        closed.append(ClosedLoopSection(Path(sec["out"]), {k: v for k, v in sec.items() if k != "out"}))
    replay = data.get("replay")
    if replay is None and closed:
        replay = {}
    elif not isinstance(replay, dict) or not isinstance(replay.get("out"), str):
        raise InputError(f"{src}: a campaign needs a [replay] table with an out path, or [[closed_loop]] sections")
    check_types(replay, REPLAY_TYPES, f"{src}: [replay]")
    steps = []
    simulate = data.get("simulate", [])
    if not isinstance(simulate, list):
        raise InputError(f"{src}: simulate must be an array of tables ([[simulate]])")
    for i, sim in enumerate(simulate):
        if not isinstance(sim, dict) or not isinstance(sim.get("scenario"), str) or not isinstance(sim.get("log"), str):
            raise InputError(f"{src}: [[simulate]] entry {i + 1} needs a scenario and a log path")
        check_types(sim, SIMULATE_TYPES, f"{src}: [[simulate]] entry {i + 1}")
        steps += _simulate_steps(sim, f"{src}: [[simulate]] entry {i + 1}")
    check_distinct_logs(steps, src)
    report = data.get("report", {})
    if not isinstance(report, dict):
        raise InputError(f"{src}: report must be a table ([report])")
    check_types(report, {"out": STRING}, f"{src}: [report]")
    if str(report.get("out", "")).endswith(".md") and "out" not in replay:
        raise InputError(f"{src}: a .md [report] out needs a [replay] section; give a directory")
    solvers = replay.get("solvers", "all")
    return Campaign(
        name=data["name"], description=str(data.get("description", "")),
        replay_out=Path(replay["out"]) if "out" in replay else None, closed_loop=tuple(closed),
        simulate=tuple(steps), datasets=tuple(Path(d) for d in _strings(replay.get("datasets", []), "datasets", src)),
        solvers="all" if solvers == "all" else _strings(solvers, "solvers", src),
        settings=_strings(replay.get("settings", ["default"]), "settings", src),
        modes=_strings(replay.get("modes", ["cold"]), "modes", src),
        paths=_strings(replay.get("paths", ["qpsolvers"]), "paths", src),
        replay_tuning=_replay_tuning(replay, src),
        report_out=Path(report["out"]) if isinstance(report.get("out"), str) else None)


def _replay_tuning(replay: dict[str, Any], src: str) -> dict[str, Any]:
    """The [replay] section's every / repeats / timeout_s, each checked (one line naming the key)."""
    tuning = {k: replay[k] for k in REPLAY_TUNING_TYPES if k in replay}
    for key in ("every", "repeats"):
        if key in tuning and tuning[key] < 1:
            raise InputError(f"{src}: [replay] {key} must be >= 1, got {tuning[key]}")
    if tuning.get("prefer_native") and not {"qpsolvers", "native"} <= set(_strings(replay.get("paths", []), "paths", src)):
        raise InputError(f"{src}: [replay] prefer_native needs paths with both qpsolvers and native")
    if "timeout_s" in tuning and not 0 < tuning["timeout_s"] <= 3600:
        raise InputError(f"{src}: [replay] timeout_s must be a positive number of seconds (at most 3600), "
                         f"got {tuning['timeout_s']}")
    return tuning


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
    for section in campaign.closed_loop:
        _closed_loop_grid(section, campaign.name)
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


#: The demo's target step: DAQP's C build on the emulated Cortex-M4F (float32, its FPU) at 168 MHz.
DEMO_TARGET_LATENCY = "target:cortex-m4f@168MHz"


def demo_target_missing() -> str | None:
    """None when the demo's target step can run here, else one line saying how to make it run (the
    Debian packages of the missing tools, or the DAQP sources' fetch step)."""
    from ..codegen.daqp_source import daqp_sources_present
    from ..target.table import get_target
    from ..target.toolchain import check_tools, tools_for

    needed = set(tools_for(get_target(DEMO_TARGET_LATENCY.split(":")[1].split("@")[0])))
    missing = [s for s in check_tools() if s.tool.name in needed and not s.present]
    if missing:
        packages = " ".join(dict.fromkeys(s.tool.package for s in missing))
        return (f"demo: target step skipped (DAQP on an emulated Cortex-M4F in the loop): install the toolchain with "
                f"`sudo apt-get install -y {packages}`")
    if daqp_sources_present() is None:
        return "demo: target step skipped (DAQP on an emulated Cortex-M4F in the loop): fetch DAQP's C sources with " \
               "`qpbench-husky target fetch`"
    return None


def _toml_table(name: str, values: dict[str, Any]) -> str:
    """One ``[[name]]`` entry of a campaign file (strings, numbers, booleans, lists of strings)."""
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return str(v)

    return f"[[{name}]]\n" + "".join(f"{k} = {value(v)}\n" for k, v in values.items())


def demo_toml(out_dir: str = "out/demo", quick: bool = False, duration_s: float | None = None,
              target: bool = True) -> str:
    """The main job's campaign as TOML (``runners/demo.toml`` is ``demo_toml()``): simulate a 1.5 s
    beam walk and a 1.5 s walk with a 15 N push (from t = 1.0 s) with quadprog, logging their 300 QPs;
    replay them across every installed solver (cold and warm, qpsolvers and native paths); run every
    solver in the closed loop (beam and push, thrust on and off, 3 s), the max-push bisection and the
    max-slowdown search for three solvers (the sizes were set for the whole job to stay within 8 min
    on a 2-core machine, 12 solvers replaying at about 60-105 cells per second there; with the 17
    solvers of the casadi extra the replay has 16,800 cells); with ``target``, the target step:
    DAQP's C build solving every MPC QP of a 3 s beam walk on the emulated Cortex-M4F at 168 MHz
    (:data:`DEMO_TARGET_LATENCY`), and its min-clock search; report into ``out_dir``. ``quick``:
    250 QPs, cold replays only, 2 s closed-loop runs, no bisections (about a minute on an idle
    machine). ``duration_s`` caps every run's length."""
    def dur(full: float, short: float) -> float:
        value = short if quick else full
        return value if duration_s is None else min(value, duration_s)

    modes = '["cold"]' if quick else '["cold", "warm"]'
    text = f"""# The main job, as `qpbench-husky demo` runs it (its built-in copy is qpbench_husky.campaign.demo_toml()):
# simulate the scenarios with quadprog and log every MPC QP, replay the QPs across every installed
# solver, run every solver in the closed loop, and write the report with the solver pick.
name = "demo"
description = "beam walk and push logged with quadprog, replayed across all solvers, closed loop across solvers, reported"

[[simulate]]
scenario = "beam"
log = "{out_dir}/beam-dense"
duration_s = {dur(1.5, 1.0)}

[[simulate]]
scenario = "push"
log = "{out_dir}/push-dense"
push_force_n = 15.0
duration_s = {dur(1.5, 1.5)}

[replay]
solvers = "all"
settings = ["default"]
modes = {modes}
paths = ["qpsolvers", "native"]
out = "{out_dir}/replay.parquet"

[[closed_loop]]
solvers = "all"
settings = ["default"]
formulations = ["dense"]
modes = ["cold"]
scenarios = ["beam", "push"]
thrust = ["on", "off"]
seeds = 1
push_force_n = 15.0
latency = "off"
duration_s = {dur(3.0, 2.0)}
workers = 2
out = "{out_dir}/closed_loop.parquet"
"""
    if not quick:
        text += f"""
[[closed_loop]]
solvers = ["quadprog", "daqp", "proxqp"]
settings = ["default"]
formulations = ["dense"]
modes = ["cold"]
scenarios = []
thrust = ["on", "off"]
seeds = 1
max_push = true
duration_s = {dur(2.5, 2.0)}
workers = 2
out = "{out_dir}/closed_loop.parquet"

[[closed_loop]]
solvers = ["quadprog", "daqp", "proxqp"]
settings = ["default"]
formulations = ["dense"]
modes = ["cold"]
scenarios = []
thrust = ["on"]
seeds = 1
latency = "measured"
max_slowdown = true
duration_s = {dur(3.0, 2.0)}
out = "{out_dir}/closed_loop.parquet"
"""
    if target:
        text += "\n# The target step: DAQP as C on an emulated Cortex-M4F (float32) at 168 MHz, solving every MPC QP of\n" \
                "# the beam walk; the robot gets its answers after their counted cycles (processor in the loop).\n"
        text += _toml_table("closed_loop", {
            "solvers": ["daqp"], "scenarios": ["beam"], "seeds": 1, "latency": DEMO_TARGET_LATENCY,
            "min_clock": not quick, "duration_s": dur(3.0, 2.0), "workers": 2, "out": f"{out_dir}/closed_loop.parquet"})
    return text + f"""
[report]
out = "{out_dir}"
"""


def demo_campaign(out_dir: str | Path = "out/demo", quick: bool = False, duration_s: float | None = None,
                  target: bool = True) -> Campaign:
    """The main job's campaign writing into ``out_dir`` (see :func:`demo_toml`)."""
    return parse_campaign(demo_toml(str(out_dir), quick, duration_s, target), "built-in demo campaign")


#: ``qpbench-husky demo``: the default campaign (:func:`demo_toml`).
DEMO = demo_campaign()
