"""The closed-loop benchmark: a grid of configurations run (or resumed) into one results file.

Layer: closedloop. :class:`Grid` is what the ``closed-loop`` command and a campaign's
``[[closed_loop]]`` section describe; :func:`expand` turns it into :class:`~.experiment.RunConfig`
rows; :func:`run_closed_loop` skips the rows already in the results file, runs the rest
(:mod:`.execute`) and writes every row as it finishes (atomically; compacted at the end).

Workers: with latency off, fixed or a target's, the default is one worker per core; configurations
with measured latency run on one worker by default, because runs sharing cores would inflate each
other's solve times and so their emulated latency (a target's latency is counted, not timed). Each
row records its backend and worker count.
"""

from __future__ import annotations

import logging
import math
import os
import time
import uuid
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from ..bench.profiles import not_applicable_reason
from ..errors import InputError
from ..execution import check_scheduler, check_workers
from ..vocabulary import check_formulation
from .experiment import RunConfig, config_name
from .results import KEY_COLUMNS, ClosedLoopStore
from .scenarios import MAX_HORIZON, SCENARIOS, parse_latency
from .target_latency import is_target_latency, parse_target_latency

__all__ = ["Grid", "expand", "run_closed_loop", "default_timeout_s", "check_timeout_s", "resolve_solvers",
           "recorded_latencies", "check_horizons", "parse_horizons", "MAX_SEEDS", "MAX_TIMEOUT_S"]

log = logging.getLogger(__name__)

#: A margin experiment runs at most this many simulations (bisection plus bracketing).
_MARGIN_SIMULATIONS = 14
#: Most seeds a grid may ask for (each seed is a run of every configuration).
MAX_SEEDS = 1000
#: Longest wall-time limit per simulation accepted (s): one week; the limit is also a deadline the
#: runner waits on, and the clock cannot represent much more than 10^9 s ahead.
MAX_TIMEOUT_S = 7 * 86400.0


@dataclass(frozen=True)
class Grid:
    """A cross product of closed-loop configurations (see the module docstring)."""

    solvers: tuple[str, ...]
    profiles: tuple[str, ...] = ("default",)
    formulations: tuple[str, ...] = ("dense",)
    #: MPC horizons (steps), each run with every formulation (``partial:B`` needs B <= each of them).
    horizons: tuple[int, ...] = (5,)
    modes: tuple[str, ...] = ("cold",)
    scenarios: tuple[str, ...] = ("beam",)
    thrust: tuple[bool, ...] = (True,)
    seeds: int = 1
    push_force_n: float | None = None
    latency: str = "off"
    slowdown: float = 1.0
    period_ms: float = 10.0
    on_miss: str = "hold"
    max_push: bool = False
    max_slowdown: bool = False
    min_clock: bool = False
    duration_s: float | None = None
    reference: bool = True
    log_dir: str | None = None


def resolve_solvers(names: str | Sequence[str], latency: str = "off") -> tuple[str, ...]:
    """"all" (every solver installed here) or names, each checked (``module:function`` test solvers pass).
    With a target latency the names are C builds (:data:`~qpbench_husky.target.build.TARGET_SOLVERS`;
    "all": every one of them), which need no Python solver here."""
    from ..solvers import available_solvers, check_solver

    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    if is_target_latency(latency):
        from ..target.build import TARGET_SOLVERS

        names = list(TARGET_SOLVERS) if list(names) == ["all"] else list(names)
        for name in names:
            if name not in TARGET_SOLVERS:
                raise InputError(f"--latency {latency}: solver {name!r} has no target build "
                                 f"(target builds: {', '.join(TARGET_SOLVERS)})")
        if not names:
            raise InputError("no solver given")
        return tuple(dict.fromkeys(names))
    if list(names) == ["all"]:
        return tuple(info.name for info in available_solvers())
    if not names:
        raise InputError("no solver given")
    # The replay's check: a name that does not import or is not callable is refused before any run
    # (else every QP of the run fails and the robot "survives" on the fallback input).
    return tuple(dict.fromkeys(check_solver(n, allow_test_solvers=True) for n in names))


def _push_force_n(scenario: str, requested_n: float | None) -> float | None:
    """The push force a run of ``scenario`` applies: the requested one, else the scenario's own
    (named in the results, so that a table can say which push a run had); None without pushes."""
    pushes = SCENARIOS[scenario].pushes
    if not pushes:
        return None
    if requested_n is not None:
        return float(requested_n)
    return max(math.hypot(*p.force_n) for p in pushes)


def expand(grid: Grid) -> list[RunConfig]:
    """Every configuration of ``grid``, checked (:class:`InputError` on the first bad one, and when
    the grid holds none). A push force needs a scenario with a push; ``max_push`` searches the push
    of each such scenario in the grid, or of the push scenario in a grid of searches only (no
    scenario); a grid whose scenarios have no push is refused; ``max_slowdown`` searches the beam walk, and so
    does ``min_clock``, which needs a target latency (``max_slowdown`` is refused with one: the
    desktop's multiplier does not apply to counted cycles). A target latency is recorded in its
    explicit form (:attr:`~.target_latency.TargetLatency.text`)."""
    if not isinstance(grid.seeds, int) or isinstance(grid.seeds, bool) or not 1 <= grid.seeds <= MAX_SEEDS:
        raise InputError(f"seeds must be an integer >= 1 and <= {MAX_SEEDS}, got {grid.seeds!r}")
    for scenario in grid.scenarios:
        if scenario not in SCENARIOS:
            raise InputError(f"unknown scenario {scenario!r} (known: {', '.join(sorted(SCENARIOS))})")
    pushing = [s for s in grid.scenarios if SCENARIOS[s].pushes]
    # A section of searches only (no scenario) searches the push scenario's push.
    searched = pushing or ([s for s in SCENARIOS if SCENARIOS[s].pushes][:1] if not grid.scenarios else [])
    if grid.push_force_n is not None and not pushing:
        raise InputError(f"push force {grid.push_force_n:g} N: none of the scenarios {', '.join(grid.scenarios) or '(none)'} "
                         "has a push to set it for (the push scenario has)")
    if grid.max_push and not searched:
        raise InputError("max push: the search varies the push of a scenario that has one; none of the scenarios "
                         f"{', '.join(grid.scenarios)} has (add push, or name no scenario to search push's)")
    if not (isinstance(grid.slowdown, (int, float)) and math.isfinite(grid.slowdown) and grid.slowdown > 0):
        raise InputError(f"slowdown must be a positive number, got {grid.slowdown}")
    latency = _grid_latency(grid)
    horizons = check_horizons(grid.horizons)
    for formulation in grid.formulations:
        for horizon in horizons:
            check_formulation(formulation, horizon, f"formulation at horizon {horizon}")
    configs: list[RunConfig] = []
    for solver in grid.solvers:
        for profile in grid.profiles:
            reason = not_applicable_reason(solver, profile)
            if reason is not None:  # as in the replay: no runs for it, said once
                log.warning("profile %r does not apply to %s (not run): %s", profile, solver, reason)
                continue
            for formulation, horizon in ((f, h) for h in horizons for f in grid.formulations):
                for mode in grid.modes:
                    for seed in range(grid.seeds):
                        # What every configuration of this solver setting and seed shares.
                        base = RunConfig(solver=solver, scenario="beam", profile=profile, formulation=formulation,
                                         horizon=horizon, mode=mode, seed=seed, latency=latency,
                                         slowdown=float(grid.slowdown), period_ms=float(grid.period_ms),
                                         on_miss=grid.on_miss, duration_s=grid.duration_s, reference=False)
                        for scenario in grid.scenarios:
                            push = _push_force_n(scenario, grid.push_force_n)
                            for thrust in grid.thrust:
                                configs.append(replace(base, scenario=scenario, thrust=thrust, push_force_n=push,
                                                       reference=grid.reference, log_dir=grid.log_dir))
                        for scenario in searched if grid.max_push else ():
                            for thrust in grid.thrust:
                                configs.append(replace(base, experiment="max_push", scenario=scenario, thrust=thrust))
                        if grid.max_slowdown:
                            configs.append(replace(base, experiment="max_slowdown", latency="measured", slowdown=1.0))
                        if grid.min_clock:
                            configs.append(replace(base, experiment="min_clock"))
    configs = list({config.key(): config for config in configs}.values())  # a name given twice runs once
    if not configs:
        raise InputError("the grid holds no configuration to run (no scenario and no search, or no profile "
                         "that applies to the solvers)")
    for config in configs:
        config.check()
    return configs


def check_horizons(horizons: Sequence[object], option: str = "horizons") -> tuple[int, ...]:
    """The horizons (steps) as a tuple of integers in 1..MAX_HORIZON without duplicates;
    :class:`InputError` (one line naming ``option``) for anything else or none."""
    values = tuple(dict.fromkeys(horizons))
    if not values:
        raise InputError(f"{option}: no horizon given")
    for value in values:
        if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= MAX_HORIZON:
            raise InputError(f"{option}: a horizon is an integer number of MPC steps from 1 to {MAX_HORIZON}, "
                             f"got {value!r}")
    return values  # type: ignore[return-value]


def parse_horizons(text: str, option: str = "--horizons") -> tuple[int, ...]:
    """``"5,10,20,40"`` as checked horizons (:func:`check_horizons`)."""
    values: list[object] = []
    for part in (p.strip() for p in text.split(",")):
        if part:
            values.append(int(part) if part.lstrip("-").isdigit() else part)
    return check_horizons(values, option)


def _grid_latency(grid: Grid) -> str:
    """The grid's latency, checked against its searches; a target's in its explicit form."""
    parse_latency(grid.latency)
    if not is_target_latency(grid.latency):
        if grid.min_clock:
            raise InputError("--min-clock: the search varies the clock of a target; give --latency "
                             "target:NAME@CLOCK (e.g. target:cortex-m4f@168MHz)")
        return grid.latency
    if grid.max_slowdown:
        raise InputError(f"--max-slowdown with --latency {grid.latency}: the desktop's slowdown does not apply to a "
                         "target's counted cycles; its search is --min-clock")
    if float(grid.slowdown) != 1.0:
        raise InputError(f"--slowdown {grid.slowdown:g} with --latency {grid.latency}: the latency is the target's "
                         "cycles at its clock (change the clock instead)")
    return parse_target_latency(grid.latency).text


def check_timeout_s(timeout_s: float | None, option: str = "--timeout") -> None:
    """:class:`InputError` unless ``timeout_s`` is None or a number of seconds in (0, MAX_TIMEOUT_S]."""
    if timeout_s is not None and not (isinstance(timeout_s, (int, float)) and not isinstance(timeout_s, bool)
                                      and 0 < timeout_s <= MAX_TIMEOUT_S):
        raise InputError(f"{option} must be a positive number of seconds, at most {MAX_TIMEOUT_S:g}, "
                         f"got {timeout_s!r}")


def default_timeout_s(config: RunConfig) -> float:
    """Wall-time limit of one configuration (s): 60 s plus 30 s per simulated second, per simulation
    (300 s per simulated second with a target latency: the emulated core solves each QP)."""
    duration = config.duration_s if config.duration_s is not None else SCENARIOS[config.scenario].default_duration_s
    per_sim = 60.0 + (300.0 if is_target_latency(config.latency) else 30.0) * duration
    return per_sim * (1 if config.experiment == "run" else _MARGIN_SIMULATIONS)


def recorded_latencies(path: str | Path, configs: Sequence[RunConfig]) -> list[RunConfig]:
    """``--latency recorded:RESULTS``: each configuration gets the per-step latencies of the run of
    the same configuration (any latency mode, slowdown and on-miss policy) in ``path``."""
    from ..errors import DatasetError
    from .results import read_closed_loop_results

    try:
        df, _ = read_closed_loop_results(path)
    except DatasetError as exc:
        raise InputError(f"--latency recorded:{path}: {exc}") from None
    df = df[(df["experiment"] == "run") & (df["status"] == "ok")]
    same = ("solver", "profile", "formulation", "horizon", "mode", "scenario", "thrust", "seed", "period_ms")
    out = []
    for config in configs:
        match = df
        for column in same:
            match = match[match[column] == getattr(config, column)]
        match = match[match["push_force_n"].isna()] if config.push_force_n is None else match[
            match["push_force_n"] == config.push_force_n]
        if match.empty:
            raise InputError(f"--latency recorded:{path}: no recorded run of {config.solver} "
                             f"{config.formulation} {config.scenario} seed {config.seed}")
        latencies = tuple(float(v) for v in match.iloc[-1]["latency_s"])
        out.append(RunConfig(**{**asdict(config), "recorded_latency_s": latencies}))
    return out


def _check_log_dirs(todo: Sequence[RunConfig]) -> None:
    """Every run still to do that logs needs its dataset directory absent or empty, checked before the
    first run: a run killed mid-way leaves its incomplete log there, and its rerun would otherwise be
    recorded as "crashed" (and then skipped as done) instead of being run."""
    from ..output import check_output_dir

    for config in todo:
        if config.log_dir is not None and config.experiment == "run":
            target = Path(config.log_dir) / config_name(config)
            if target.is_dir() and any(target.iterdir()):
                raise InputError(f"--log {config.log_dir}: {target.name} holds the log of a run of this configuration "
                                 "that did not finish (killed?); move it away and rerun")
            check_output_dir(target, f"--log {config.log_dir}: {target.name}")


def run_closed_loop(configs: Sequence[RunConfig], out: str | Path, workers: int | None = None,
                    scheduler: str | None = None, timeout_s: float | None = None, inline: bool = False,
                    progress: bool = False, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run (or resume) ``configs`` into the results file ``out``; returns a summary dict."""

    started = time.monotonic()
    if workers is not None:
        check_workers(workers)
    check_timeout_s(timeout_s)
    store = ClosedLoopStore(out)
    if scheduler:
        check_scheduler(scheduler)
    with store.exclusive():  # a second process on the same file waits, then finds these rows done
        return _run_planned(store, configs, workers, scheduler, timeout_s, inline, progress, options, started)


def _run_planned(store: ClosedLoopStore, configs: Sequence[RunConfig], workers: int | None, scheduler: str | None,
                 timeout_s: float | None, inline: bool, progress: bool, options: dict[str, Any] | None,
                 started: float) -> dict[str, Any]:
    from ..envinfo import environment_metadata

    out = store.path
    finished = store.finished_keys()
    todo = [c for c in configs if c.key() not in finished]
    _check_log_dirs(todo)
    backend = "inline" if inline else ("dask" if scheduler else "process")
    cores = os.cpu_count() or 1
    session: dict[str, Any] = {
        "session_id": uuid.uuid4().hex[:12], "started_unix_s": time.time(), "kind": "closed-loop",
        "options": options or {}, "execution": {"backend": backend, "workers": workers, "scheduler": scheduler,
                                                "cores": cores},
        "environment": environment_metadata(),
    }
    log.info("%d configurations planned, %d already done", len(todo), len(configs) - len(todo))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="run", desc="closed-loop", leave=False)
    counts = {"ok": 0, "crashed": 0, "timeout": 0}

    def sink(row: dict[str, Any]) -> None:
        store.append([row], session)
        counts[row.get("status", "crashed")] = counts.get(row.get("status", "crashed"), 0) + 1
        if bar is not None:
            bar.update(1)

    def limit(config: RunConfig) -> float:
        return timeout_s * (1 if config.experiment == "run" else _MARGIN_SIMULATIONS) if timeout_s else \
            default_timeout_s(config)

    try:
        if inline:
            from .execute import run_inline

            run_inline(todo, sink)
        elif scheduler:
            from .execute import run_dask

            session["execution"]["dask_workers"] = run_dask(todo, scheduler, max(map(limit, todo), default=1.0), sink)
        else:
            from .execute import run_local

            # Measured latency: runs sharing cores would slow each other's solves (see module docstring).
            measured = [c for c in todo if parse_latency(c.latency)[0] == "measured"]
            other = [c for c in todo if parse_latency(c.latency)[0] != "measured"]
            for group, default_workers in ((other, cores), (measured, 1)):
                if group:
                    run_local(group, workers or default_workers, max(map(limit, group)), sink)
    finally:
        if bar is not None:
            bar.close()
        session["finished_unix_s"] = time.time()
        if store.exists():  # a run stopped before its first row leaves no empty results file
            store.compact(session)
    return {"out": str(out), "planned": len(todo), "skipped": len(configs) - len(todo), **counts,
            "wall_s": round(time.monotonic() - started, 3), "backend": backend}


def key_of(row: dict[str, Any]) -> tuple[Any, ...]:
    """The key of a results row (for tests and readers)."""
    return tuple(row[k] for k in KEY_COLUMNS)
