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
    [replay]                                 # required
    datasets = ["problems/beam-dense"]       # optional: more datasets besides the simulate logs
    solvers = "all"                          # or a list of names
    settings = ["default"]
    modes = ["cold"]
    paths = ["qpsolvers"]
    out = "out/beam-replay.parquet"          # required
    [report]
    out = "out/beam-replay.md"               # optional (default: the results path with .md)

Layer: campaign.
"""

from __future__ import annotations

import dataclasses
import logging
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import InputError

__all__ = ["SimulateStep", "Campaign", "load_campaign", "run_campaign", "DEMO"]

log = logging.getLogger(__name__)

_RUN_OPTION_KEYS = {"duration_s", "seed", "solver", "formulation", "horizon", "thrust", "warm_start",
                    "push_force_n", "path_half_width_m"}


@dataclass(frozen=True)
class SimulateStep:
    """One closed-loop run whose every MPC QP is logged to ``log``."""

    scenario: str
    log: Path
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Campaign:
    """A campaign definition (see the module docstring for the TOML form)."""

    name: str
    replay_out: Path
    simulate: tuple[SimulateStep, ...] = ()
    datasets: tuple[Path, ...] = ()
    solvers: tuple[str, ...] | str = "all"
    settings: tuple[str, ...] = ("default",)
    modes: tuple[str, ...] = ("cold",)
    paths: tuple[str, ...] = ("qpsolvers",)
    report_out: Path | None = None
    description: str = ""


def _strings(value: Any, key: str, source: str) -> tuple[str, ...]:
    if isinstance(value, str):
        return (value,)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise InputError(f"{source}: {key} must be a string or a list of strings")
    return tuple(value)


def load_campaign(path: Path) -> Campaign:
    """Parse and check a campaign file; :class:`InputError` names the file and the problem."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise InputError(f"{path}: cannot read campaign ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    src = str(path)
    if not isinstance(data.get("name"), str):
        raise InputError(f"{src}: a campaign needs a name")
    replay = data.get("replay")
    if not isinstance(replay, dict) or not isinstance(replay.get("out"), str):
        raise InputError(f"{src}: a campaign needs a [replay] table with an out path")
    steps = []
    for i, sim in enumerate(data.get("simulate", [])):
        if not isinstance(sim, dict) or not isinstance(sim.get("scenario"), str) or not isinstance(sim.get("log"), str):
            raise InputError(f"{src}: [[simulate]] entry {i + 1} needs a scenario and a log path")
        unknown = set(sim) - _RUN_OPTION_KEYS - {"scenario", "log"}
        if unknown:
            raise InputError(f"{src}: [[simulate]] entry {i + 1} has unknown keys {sorted(unknown)}")
        steps.append(SimulateStep(sim["scenario"], Path(sim["log"]),
                                  {k: v for k, v in sim.items() if k in _RUN_OPTION_KEYS}))
    report = data.get("report", {})
    solvers = replay.get("solvers", "all")
    return Campaign(
        name=data["name"], description=str(data.get("description", "")), replay_out=Path(replay["out"]),
        simulate=tuple(steps), datasets=tuple(Path(d) for d in _strings(replay.get("datasets", []), "datasets", src)),
        solvers="all" if solvers == "all" else _strings(solvers, "solvers", src),
        settings=_strings(replay.get("settings", ["default"]), "settings", src),
        modes=_strings(replay.get("modes", ["cold"]), "modes", src),
        paths=_strings(replay.get("paths", ["qpsolvers"]), "paths", src),
        report_out=Path(report["out"]) if isinstance(report.get("out"), str) else None)


def _log_is_complete(log_dir: Path) -> bool:
    from .log.reader import open_dataset

    if not (log_dir / "_manifest.json").exists():
        return False
    open_dataset(log_dir)  # raises DatasetError if the directory is not a readable dataset
    return True


def run_campaign(campaign: Campaign, progress: bool = False) -> dict[str, Any]:
    """Run (or resume) every step; returns the simulation summaries and the report summary."""
    from .bench.campaign import CampaignConfig
    from .bench.replay import replay
    from .report.replay_report import write_replay_report
    from .runner import run_scenario
    from .scenarios import RunOptions, check_options
    from .solvers import available_solvers, check_solver

    solvers = (tuple(info.name for info in available_solvers()) if campaign.solvers == "all"
               else tuple(check_solver(s) for s in campaign.solvers))
    runs = []
    for step in campaign.simulate:  # check every option before the first long run
        runs.append(RunOptions(step.scenario, log_dir=step.log, progress=progress, **step.options))
        check_options(dataclasses.replace(runs[-1], log_dir=None))
    simulations: list[dict[str, Any] | None] = []
    for step, options in zip(campaign.simulate, runs):
        if _log_is_complete(step.log):
            log.info("reusing the complete QP log %s", step.log)
            simulations.append(None)
            continue
        if step.log.exists() and any(step.log.iterdir()):
            raise InputError(f"{step.log} holds an incomplete log (a crashed run?); move it away and rerun")
        step.log.parent.mkdir(parents=True, exist_ok=True)
        simulations.append(run_scenario(options).summary)
    config = CampaignConfig(solvers=solvers, profiles=campaign.settings, modes=campaign.modes, paths=campaign.paths)
    datasets = [s.log for s in campaign.simulate] + list(campaign.datasets)
    campaign.replay_out.parent.mkdir(parents=True, exist_ok=True)
    replay(datasets, config, campaign.replay_out, progress=progress, options={"campaign": campaign.name})
    report_md = campaign.report_out or campaign.replay_out.with_suffix(".md")
    summary = write_replay_report(campaign.replay_out, report_md)
    return {"campaign": campaign.name, "simulations": simulations, "report": str(report_md),
            "picks": summary["picks"]}


#: ``qpbench-husky demo``: log a 10 s beam walk (quadprog in the loop), replay it across every
#: installed solver, cold and warm, through qpsolvers and the native APIs, and report.
DEMO = Campaign(
    name="demo", description="10 s beam walk logged, replayed across all solvers, reported",
    simulate=(SimulateStep("beam", Path("out/demo/beam-dense-10s"), {"duration_s": 10.0}),),
    replay_out=Path("out/demo/replay.parquet"), modes=("cold", "warm"), paths=("qpsolvers", "native"),
    report_out=Path("out/demo/report.md"))
