"""One closed-loop benchmark configuration run to one results row, and the robustness margins.

Layer: closedloop (uses ``bench``'s accuracy modules: profiles, reference, classify's first-input
error, kkt). A :class:`RunConfig` is one row of the results (:mod:`.results`); :func:`run_config`
simulates it and measures every column:

* ``experiment = "run"``: one simulation with the configuration's solver in the MPC loop;
* ``experiment = "max_push"``: bisection of the lateral push (0.5 s from t = 1.0 s, on the push
  scenario) the configuration survives, at 0.5 N resolution up to 60 N;
* ``experiment = "max_slowdown"``: log-spaced bisection (10 % resolution) of the largest slowdown S
  at which the beam walk survives with measured latency (solve wall time here x S);
* ``experiment = "min_clock"``: with a target latency (processor in the loop, :mod:`.processor`),
  log-spaced bisection (5 %) of the lowest clock at which the beam walk survives (:mod:`.min_clock`).

A margin row's run metrics are those of the simulation at the margin found (the largest push or
slowdown survived), or of the failing first trial when none survives.

A margin comes only from runs in which what it varies acted: a push search needs a scenario with a
push and a run that lasts past the push's end (checked before anything runs); a slowdown search in
which the robot survives a trial whose every answer missed its deadline (so no answer of the solver
was used in time, and the walk did not need one) stops there with ``max_slowdown`` null and the
row's ``error`` saying "not measurable: ..." (:data:`~.results.NOT_MEASURABLE`); so does a clock
search whose robot survives a clock at which every answer came too late.

With a target latency every QP of the run is solved by the C solver on the emulated core and the
robot gets that answer (:class:`~.processor.ProcessorInLoop`); the row's solve times are then the
target's (its cycles at the clock, the latency of each step), and its ``target_*`` columns say
which build, clock and cycle estimate, and the instructions per step.

First-input deviation (``du0_*``): at every solved MPC step the QP is also solved by DAQP at the
reference settings of :mod:`qpbench_husky.bench.reference` and the answer checked by our KKT test;
when that check fails the full multi-solver :func:`~qpbench_husky.bench.reference.reference_solution`
is used. This happens in the step hook, after and outside the timed solve; ``reference=False`` skips it.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import qpsolvers

from ..bench.classify import first_input_error_n
from ..bench.kkt import kkt_residuals
from ..bench.profiles import PROFILES, solver_kwargs
from ..bench.reference import CANDIDATE_KKT_TOL, REFERENCE_SETTINGS, reference_solution
from ..controller.solve import as_solver_input
from ..controller.types import SolveOutcome, StepMeta
from ..errors import InputError
from .min_clock import bisect_geometric, min_clock_row
from .observers import QPLogObserver
from .processor import TARGET_RUN_COLUMNS
from .results import EXPERIMENTS, not_measurable_error
from .runner import RunResult, run_scenario
from .scenarios import SCENARIOS, check_options, parse_latency
from .spec import PERTURB_PUSH_S, RunOptions
from .target_latency import is_target_latency, parse_target_latency

__all__ = ["RunConfig", "run_config", "config_name", "EXPERIMENTS", "MODES", "MAX_PUSH_LIMIT_N",
           "PUSH_RESOLUTION_N", "SLOWDOWN_RESOLUTION", "MAX_SLOWDOWN_LIMIT", "StepMetrics", "every_deadline_missed"]

log = logging.getLogger(__name__)

MODES: tuple[str, ...] = ("cold", "warm")
MAX_PUSH_LIMIT_N = 60.0
PUSH_RESOLUTION_N = 0.5
#: max_slowdown stops when hi / lo <= this (10 %).
SLOWDOWN_RESOLUTION = 1.1
#: Largest slowdown tried (a margin at this value means "at least").
MAX_SLOWDOWN_LIMIT = 1e4
#: Forward-velocity command of the walking scenarios (WalkingConfig defaults): v_des after a ramp.
_TRACE_DT_S = 0.01


@dataclass(frozen=True)
class RunConfig:
    """One row of the closed-loop results: the key columns plus how to run it. Times in s, forces
    in N; ``duration_s`` None = the scenario's default; ``recorded_latency_s`` for latency
    "recorded"; ``log_dir`` logs the run's QPs there (experiment "run" only)."""

    solver: str
    scenario: str
    experiment: str = "run"
    profile: str = "default"
    formulation: str = "dense"
    mode: str = "cold"
    #: MPC horizon (steps); results files written before it was a column read as 5.
    horizon: int = 5
    thrust: bool = True
    seed: int = 0
    push_force_n: float | None = None
    latency: str = "off"
    slowdown: float = 1.0
    period_ms: float = 10.0
    on_miss: str = "hold"
    duration_s: float | None = None
    reference: bool = True
    log_dir: str | None = None
    recorded_latency_s: tuple[float, ...] | None = None

    def key(self) -> tuple[Any, ...]:
        """The values of :data:`~.results.KEY_COLUMNS`, in that order."""
        return (self.experiment, self.solver, self.profile, self.formulation, self.horizon, self.mode, self.scenario,
                self.thrust, self.seed, self.push_force_n, self.latency, float(self.slowdown),
                float(self.period_ms), self.on_miss)

    def run_options(self, **changes: Any) -> RunOptions:
        """The :class:`RunOptions` of one simulation of this configuration."""
        options = RunOptions(
            scenario=self.scenario, duration_s=self.duration_s, seed=self.seed, solver=self.solver,
            formulation=self.formulation, horizon=self.horizon, thrust=self.thrust, push_force_n=self.push_force_n,
            warm_start=self.mode == "warm",
            # a target's C build takes its settings from the profile in the firmware (processor.py)
            solver_settings={} if is_target_latency(self.latency) else solver_kwargs(self.solver, self.profile),
            perturb=True, period_ms=self.period_ms, latency=self.latency, slowdown=self.slowdown,
            on_miss=self.on_miss, recorded_latency_s=self.recorded_latency_s)
        return replace(options, **changes)

    def check(self) -> None:
        """Raise :class:`InputError` for a bad configuration, before anything runs."""
        if self.experiment not in EXPERIMENTS:
            raise InputError(f"unknown experiment {self.experiment!r} (known: {', '.join(EXPERIMENTS)})")
        if self.profile not in PROFILES:
            raise InputError(f"unknown profile {self.profile!r} (known: {', '.join(PROFILES)})")
        if self.mode not in MODES:
            raise InputError(f"unknown mode {self.mode!r} (known: {', '.join(MODES)})")
        if self.scenario not in SCENARIOS:
            raise InputError(f"unknown scenario {self.scenario!r} (known: {', '.join(sorted(SCENARIOS))})")
        check_options(self.run_options())
        if self.experiment == "max_push":
            self._check_push_search()
        if self.experiment == "max_slowdown" and parse_latency(self.latency)[0] != "measured":
            raise InputError("max_slowdown needs --latency measured")
        if parse_latency(self.latency)[0] == "target":
            from .processor import check_target_run

            check_target_run(parse_target_latency(self.latency), self.solver, self.formulation, self.thrust)
        elif self.experiment == "min_clock":
            raise InputError("min clock: the search varies the clock of a target; give --latency "
                             "target:NAME@CLOCK (e.g. target:cortex-m4f@168MHz)")

    def _check_push_search(self) -> None:
        """A push search must vary a push that acts: the scenario has one, and every run lasts past
        its end (the latest onset the seed's perturbation allows)."""
        spec = SCENARIOS[self.scenario]
        if not spec.pushes or self.push_force_n is not None:
            raise InputError("max_push needs a scenario with a push and no push force of its own")
        push_end_s = max(p.start_s + p.duration_s for p in spec.pushes) + PERTURB_PUSH_S
        duration_s = spec.duration_s(self.run_options())
        if duration_s <= push_end_s:
            raise InputError(f"max push: a {duration_s:g} s run ends before the push does (it acts from "
                             f"{min(p.start_s for p in spec.pushes):g} s to {push_end_s:g} s at the latest): "
                             f"give a duration above {push_end_s:g} s")


def config_name(config: RunConfig) -> str:
    """A file-name-safe name of the configuration (the ``--log`` dataset directory name)."""
    parts = [config.experiment, config.scenario, config.solver.replace(":", "-"), config.profile,
             config.formulation.replace(":", ""), config.mode, "thrust" if config.thrust else "nothrust",
             f"seed{config.seed}"]
    if config.horizon != 5:  # names of the paper's horizon as before
        parts.insert(5, f"h{config.horizon}")
    if config.push_force_n is not None:
        parts.append(f"push{config.push_force_n:g}N")
    if config.latency != "off":
        parts.append(config.latency.replace(":", "") + (f"-x{config.slowdown:g}" if config.latency == "measured" else ""))
    if config.period_ms != 10.0:
        parts.append(f"period{config.period_ms:g}ms")
    if config.on_miss != "hold":
        parts.append(config.on_miss)
    return "_".join(p.replace("/", "-") for p in parts)


class StepMetrics:
    """Step hook: per MPC step, the in-loop solve time (s), whether it was solved, and the
    first-input deviation (N) from a reference solve (see the module docstring). A processor-in-the-
    loop run replaces the solve times by the target's and adds its ``target_columns``."""

    def __init__(self, reference: bool) -> None:
        self.reference = reference
        self.solve_time_s: list[float] = []
        self.du0_n: list[float] = []
        self.target_columns: dict[str, Any] = dict.fromkeys(TARGET_RUN_COLUMNS)

    def __call__(self, problem: qpsolvers.Problem, outcome: SolveOutcome, meta: StepMeta) -> None:
        self.solve_time_s.append(outcome.solve_time_s)
        if not self.reference or outcome.status != "solved" or outcome.solution is None:
            return
        x_ref = _reference_x(problem)
        if x_ref is not None:
            self.du0_n.append(first_input_error_n(outcome.solution.x, x_ref, meta.first_input_index))


def _reference_x(problem: qpsolvers.Problem) -> np.ndarray | None:
    """A high-accuracy solution of ``problem`` (DAQP checked by KKT, else the full reference)."""
    if "daqp" in qpsolvers.available_solvers:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = qpsolvers.solve_problem(as_solver_input(problem, "daqp"), "daqp", **REFERENCE_SETTINGS["daqp"])
            if sol.found and sol.x is not None:
                report = kkt_residuals(problem, sol.x, sol.y, sol.z, sol.z_box)
                if report.x_finite and report.max_residual() <= CANDIDATE_KKT_TOL:
                    return np.asarray(sol.x, dtype=float)
        except (qpsolvers.QPError, ValueError, ArithmeticError) as exc:
            log.debug("daqp reference failed (%s); using the full reference", exc)
    ref = reference_solution(problem)
    return ref.x if ref.reliable else None


def _simulate(config: RunConfig, reference: bool, log_dir: str | None = None,
              **changes: Any) -> tuple[RunResult, StepMetrics]:
    metrics = StepMetrics(reference)
    observers = [QPLogObserver(log_dir, {"closed_loop": asdict(config)})] if log_dir else []
    options = config.run_options(**changes)
    if parse_latency(options.latency)[0] != "target":
        return run_scenario(options, hooks=[metrics], observers=observers), metrics
    from .processor import ProcessorInLoop

    with ProcessorInLoop(parse_target_latency(options.latency), config.solver, config.formulation, options.horizon,
                         config.profile, options.period_ms / 1000.0) as processor:
        result = run_scenario(replace(options, solver=processor.solver_name, solver_settings={}), hooks=[metrics],
                              observers=observers, latency_fn=processor.latency_s)
    metrics.solve_time_s = list(processor.latencies_s)  # the target's time per step, not the emulation's
    metrics.target_columns = processor.columns()
    return result, metrics


def _longest_run(flags: list[bool]) -> int:
    best = current = 0
    for flag in flags:
        current = current + 1 if flag else 0
        best = max(best, current)
    return best


def _rms(values: np.ndarray) -> float | None:
    return float(math.sqrt(np.mean(np.square(values)))) if values.size else None


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def _v_des_mps(t_s: np.ndarray) -> np.ndarray:
    """The walking controller's forward-velocity command at ``t_s`` (its defaults: zero before the
    gait starts, then a linear ramp to v_des)."""
    from ..controller.gait import TrotGait
    from ..controller.walking import WalkingConfig

    cfg, gait = WalkingConfig(), TrotGait()
    ramp = np.clip((t_s - gait.start_s) / cfg.speed_ramp_s, 0.0, 1.0) if cfg.speed_ramp_s > 0 else (
        t_s >= gait.start_s).astype(float)
    return cfg.v_des_m_s * np.where(t_s < gait.start_s, 0.0, ramp)


def metrics_row(result: RunResult, metrics: StepMetrics) -> dict[str, Any]:
    """The run columns of the results (see :mod:`.results`) from one simulation."""
    s, tr = result.summary, result.trace
    t, base, thrust = tr["t_s"], tr["base_pos_m"], tr["thrust_n"]
    status = [str(v) for v in tr.get("controller/status", [])]
    vx = np.gradient(base[:, 0], t) if len(t) >= 2 else np.zeros(0)
    solve = np.asarray(metrics.solve_time_s, dtype=float)
    n_mpc = len(tr.get("controller/t_s", []))
    latency = tr.get("controller/latency_s")
    return {
        "status": "ok", "error": None, "survived": bool(s["survived"]), "t_fail_s": s["t_fail_s"],
        "fail_reason": s["fail_reason"], "duration_s": s["t_end_s"],
        "distance_m": float(base[-1, 0] - base[0, 0]) if len(base) else None,
        "rms_lateral_m": s["rms_lateral_m"], "rms_height_err_m": s["rms_height_err_m"],
        "rms_vx_err_mps": _rms(vx - _v_des_mps(t)) if vx.size else None,
        "max_abs_roll_rad": s["max_abs_roll_rad"], "max_abs_pitch_rad": s["max_abs_pitch_rad"],
        "peak_thrust_n": [float(v) for v in s["peak_thrust_n"]],
        "mean_thrust_n": [float(v) for v in thrust.mean(axis=0)] if len(thrust) else [0.0] * 4,
        # Thrust is sampled every 10 ms; each sample stands for its 10 ms (sample and hold).
        "thrust_impulse_ns": float(thrust.sum() * _TRACE_DT_S),
        "max_friction_ratio_mpc": s.get("max_mpc_friction_ratio"),
        "max_friction_ratio_sim": s.get("max_friction_ratio"),
        "qp_failures": int(s["qp_failures"]),
        "fallback_uses": int(s["qp_failures"]) + int(s.get("dropped_answers", 0)),
        "max_consecutive_failures": _longest_run([v != "solved" for v in status]),
        "solve_time_median_s": float(np.median(solve)) if solve.size else None,
        "solve_time_p99_s": float(np.percentile(solve, 99)) if solve.size else None,
        "solve_time_max_s": float(solve.max()) if solve.size else None,
        "deadline_misses": int(s.get("deadline_misses", 0)),
        "du0_median_n": _median(metrics.du0_n), "du0_max_n": max(metrics.du0_n) if metrics.du0_n else None,
        "trace_t_s": t.tolist(), "trace_y_m": base[:, 1].tolist(), "trace_roll_rad": tr["rpy_rad"][:, 0].tolist(),
        "trace_thrust_total_n": thrust.sum(axis=1).tolist(),
        "mpc_t_s": [float(v) for v in tr.get("controller/t_s", [])],
        "latency_s": [float(v) for v in latency] if latency is not None else [0.0] * n_mpc,
        **metrics.target_columns,
    }


def _max_push(config: RunConfig) -> dict[str, Any]:
    """Bisect the push force (N) survived, see the module docstring."""
    def trial(force: float) -> tuple[bool, RunResult, StepMetrics]:
        result, metrics = _simulate(config, False, push_force_n=float(force))
        return bool(result.summary["survived"]), result, metrics

    ok_hi, res_hi, met_hi = trial(MAX_PUSH_LIMIT_N)
    if ok_hi:
        return {**metrics_row(res_hi, met_hi), "max_push_n": MAX_PUSH_LIMIT_N}
    ok_lo, res_lo, met_lo = trial(0.0)
    if not ok_lo:
        return {**metrics_row(res_lo, met_lo), "max_push_n": None}
    lo, hi, best = 0.0, MAX_PUSH_LIMIT_N, (res_lo, met_lo)
    while hi - lo > PUSH_RESOLUTION_N:
        mid = round((lo + hi) / 2.0 / PUSH_RESOLUTION_N) * PUSH_RESOLUTION_N
        if mid <= lo or mid >= hi:
            break
        ok, res, met = trial(mid)
        if ok:
            lo, best = mid, (res, met)
        else:
            hi = mid
    return {**metrics_row(*best), "max_push_n": lo}


def every_deadline_missed(result: RunResult) -> bool:
    """True if the run emulated latency and every MPC answer came after its deadline."""
    n_mpc = len(result.trace.get("controller/t_s", []))
    return n_mpc > 0 and int(result.summary.get("deadline_misses", 0)) >= n_mpc


def _max_slowdown(config: RunConfig) -> dict[str, Any]:
    """Bisect (geometrically) the slowdown survived with measured latency (see the module docstring
    for when it is not measurable)."""
    def trial(slowdown: float) -> tuple[bool, RunResult, StepMetrics]:
        result, metrics = _simulate(config, False, slowdown=float(slowdown))
        return bool(result.summary["survived"]), result, metrics

    def unmeasurable(slowdown: float, res: RunResult, met: StepMetrics) -> dict[str, Any]:
        return {**metrics_row(res, met), "max_slowdown": None,
                "error": not_measurable_error(f"slowdown {slowdown:.3g}", config.period_ms)}

    ok, res, met = trial(1.0)
    if not ok:
        return {**metrics_row(res, met), "max_slowdown": None}
    if every_deadline_missed(res):
        return unmeasurable(1.0, res, met)
    lo, best = 1.0, (res, met)
    # First bracket: where the median solve's latency reaches twice the period (most answers late).
    median_solve = float(np.median(met.solve_time_s)) if met.solve_time_s else 1e-3
    hi = min(MAX_SLOWDOWN_LIMIT, max(2.0, 2.0 * config.period_ms / 1000.0 / max(median_solve, 1e-9)))
    while True:
        ok, res, met = trial(hi)
        if not ok:
            break
        if every_deadline_missed(res):
            return unmeasurable(hi, res, met)
        lo, best = hi, (res, met)
        if hi >= MAX_SLOWDOWN_LIMIT:
            return {**metrics_row(*best), "max_slowdown": lo}
        hi = min(MAX_SLOWDOWN_LIMIT, hi * 4.0)
    lo, best, lost = bisect_geometric(lo, hi, SLOWDOWN_RESOLUTION, trial, best, every_deadline_missed)
    return unmeasurable(*lost) if lost else {**metrics_row(*best), "max_slowdown": lo}


def run_config(config: RunConfig) -> dict[str, Any]:
    """Run ``config`` and return its results row without the execution columns (backend,
    n_workers, worker_pid are set by the executor). Raises on bad input, like the CLI checks."""
    t0 = time.perf_counter()
    if config.experiment == "max_push":
        row = _max_push(config)
    elif config.experiment == "max_slowdown":
        row = _max_slowdown(config)
    elif config.experiment == "min_clock":
        row = min_clock_row(config, _simulate, metrics_row, every_deadline_missed)
    else:
        log_dir = None if config.log_dir is None else str(Path(config.log_dir) / config_name(config))
        row = metrics_row(*_simulate(config, config.reference, log_dir))
        # The run's planned length (duration_s is the simulated time, shorter after a fall).
        row["planned_duration_s"] = float(config.duration_s if config.duration_s is not None
                                          else SCENARIOS[config.scenario].default_duration_s)
    row.update(key_columns(config))
    row["wall_s"] = time.perf_counter() - t0
    return row


def key_columns(config: RunConfig) -> dict[str, Any]:
    """The key columns of ``config``'s row."""
    from .results import KEY_COLUMNS

    return dict(zip(KEY_COLUMNS, config.key()))
