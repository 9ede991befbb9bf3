"""Run one scenario: build the world and the controller, step at the world's rate, judge, summarise.

Layer: closedloop. The run loop imports neither ``log`` nor ``report``: a caller that wants the QPs
logged or the run plotted passes observers (:class:`RunObserver`, e.g.
:class:`~qpbench_husky.closedloop.observers.QPLogObserver`). The stepping loop and the failure rule
are :mod:`.stepping`'s.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..controller.base import Controller
from ..controller.delay import InputDelay, LatencyFn
from ..controller.types import StepHook
from ..sim.world import World, WorldConfig
from ..state import roll_pitch_yaw_rad
from ..tables import text_table
from ..threads import limit_threads
from .scenarios import check_options, parse_latency
from .spec import RunOptions, ScenarioSpec, perturbation
from .stepping import LoopOutcome, step_loop

__all__ = ["RunResult", "RunObserver", "run_scenario", "summary_table", "roll_pitch_yaw_rad", "STANCE_MIN_NORMAL_N"]

_log = logging.getLogger(__name__)

#: A foot counts as in stance for the friction ratio when its normal force exceeds this (N).
STANCE_MIN_NORMAL_N = 5.0


@dataclass(frozen=True)
class RunResult:
    """``summary``: JSON-serialisable dict (the ``--json`` output). ``trace``: per-sample arrays,
    see :func:`run_scenario`."""

    summary: dict[str, Any]
    trace: dict[str, np.ndarray]


class RunObserver(Protocol):
    """Attaches to one run: :meth:`start` may return a step hook for the controller (called after
    every MPC solve); :meth:`before_loop` runs when the run is set up; :meth:`finish` gets the
    result, or None when the run raised."""

    def start(self, options: RunOptions, spec: ScenarioSpec, world_config: WorldConfig) -> StepHook | None: ...

    def before_loop(self) -> None:
        """Called once the world and the controller are built, just before the stepping loop
        starts (its time counts as setup): e.g. wait for a helper process to be up."""
        ...

    def finish(self, result: RunResult | None) -> None: ...


def _max_friction_ratio(contact_force_n: np.ndarray) -> float | None:
    """max sqrt(fx^2 + fy^2) / fz over samples and legs with fz > STANCE_MIN_NORMAL_N; None if none."""
    fz = contact_force_n[..., 2]
    stance = fz > STANCE_MIN_NORMAL_N
    if not stance.any():
        return None
    tangential = np.hypot(contact_force_n[..., 0], contact_force_n[..., 1])
    return float(np.max(tangential[stance] / fz[stance]))


def _max_mpc_friction_ratio(arrays: dict[str, np.ndarray]) -> float | None:
    """max over MPC steps and stance legs of max(|f_x|, |f_y|) / f_z of the applied MPC forces
    (the pyramid's own measure, bounded by the MPC's mu); None without an MPC trace."""
    u0, contact = arrays.get("controller/u0"), arrays.get("controller/contact")
    if u0 is None or contact is None or len(u0) == 0:
        return None
    from ..controller.mpc_qp import pyramid_friction_ratio

    ratio = pyramid_friction_ratio(u0, contact)
    return None if np.all(np.isnan(ratio)) else float(np.nanmax(ratio))


def _controller_trace(controller: Controller) -> dict[str, np.ndarray]:
    """The controller's optional per-MPC-step trace as arrays, keys prefixed ``controller/``."""
    raw = getattr(controller, "trace", None) or getattr(controller, "mpc_trace", None)
    out: dict[str, np.ndarray] = {}
    if not isinstance(raw, dict):
        return out
    for key, values in raw.items():
        try:
            out[f"controller/{key}"] = np.asarray(values)
        except ValueError:
            _log.warning("controller trace %r is ragged; left out of the run trace", key)
    return out


def _input_delay(options: RunOptions, world_config: WorldConfig, latency_fn: LatencyFn | None) -> InputDelay | None:
    """The latency emulation of ``options`` (None when off); ``latency_fn`` is a target latency's
    (the processor in the loop's, :mod:`.processor`)."""
    mode, fixed_s = parse_latency(options.latency)
    if mode == "off":
        return None
    slowdown = float(options.slowdown)
    if mode == "target":
        if latency_fn is None:
            raise ValueError(f"latency {options.latency}: a target latency needs its processor in the loop "
                             "(closedloop.processor; the closed-loop benchmark sets it up)")
        latency_s: LatencyFn = latency_fn
    elif mode == "measured":
        def latency_s(index: int, solve_time_s: float) -> float:
            return solve_time_s * slowdown
    elif mode == "fixed":
        def latency_s(index: int, solve_time_s: float) -> float:
            return fixed_s  # type: ignore[return-value]
    else:
        recorded = tuple(options.recorded_latency_s or ())

        def latency_s(index: int, solve_time_s: float) -> float:
            # Past the recording (a longer re-run): no latency rather than a guess.
            return recorded[index] if index < len(recorded) else 0.0
    return InputDelay(latency_s, world_config.timestep_s, options.period_ms / 1000.0, options.on_miss)


def _perturb_start(world: World, options: RunOptions) -> None:
    """Offset the base pose by the seed's perturbation (a few mm, a few mrad)."""
    offsets = perturbation(options.seed)
    state = world.state()
    roll, pitch, yaw = (np.array(roll_pitch_yaw_rad(state.base_quat_xyzw)) + offsets.base_rpy_rad).tolist()
    cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2),
                              math.sin(pitch / 2), math.cos(yaw / 2), math.sin(yaw / 2))
    quat = np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])
    world.set_base_pose(state.base_pos_m + offsets.base_pos_m, quat)


def _attach_hooks(controller: Controller, hooks: Sequence[StepHook], scenario: str) -> None:
    if not hooks:
        return
    add_hook = getattr(controller, "add_hook", None)
    if add_hook is None:
        _log.warning("scenario %r: controller %s solves no QP; hooks are not called", scenario,
                     type(controller).__name__)
        return
    for hook in hooks:
        add_hook(hook)


def run_scenario(options: RunOptions, hooks: Sequence[StepHook] = (),
                 observers: Sequence[RunObserver] = (), latency_fn: LatencyFn | None = None) -> RunResult:
    """Simulate ``options.scenario`` and return its summary and trace.

    ``hooks`` are attached to the controller (if it has ``add_hook``), and so are the hooks the
    ``observers`` return from ``start``; every observer's ``finish`` is called at the end (with None
    if the run raised). Options are validated first (:func:`check_options`). With
    ``options.perturb`` the seed offsets the start (:func:`~.spec.perturbation`); with a latency
    other than "off" the controller's answers reach the robot late (:mod:`~qpbench_husky.controller.delay`);
    a target latency takes its latencies from ``latency_fn`` (``ProcessorInLoop.latency_s``).

    Summary keys: scenario, solver, formulation, horizon, seed, thrust_enabled, survived, t_end_s,
    t_fail_s (None if survived), fail_reason, final_height_m (base above the terrain top),
    final_roll_rad, final_pitch_rad, rms_lateral_m (RMS of base y over samples), rms_height_err_m
    (RMS of base z - terrain top - nominal height over samples), max_abs_roll_rad,
    max_abs_pitch_rad (over every step), peak_thrust_n (4, over every step), max_friction_ratio
    (see :func:`_max_friction_ratio`, over samples), qp_failures, deadline_misses and
    dropped_answers (latency emulation; 0 without), wall_s (wall time of the stepping
    loop), sim_steps, real_time_factor (simulated / wall seconds), steps_per_s, and timing_s:
    physics (``World.state`` + ``World.step``), controller (``compute``), record (rendering frames
    in the loop, plus encoding the video after it, which is not part of wall_s), rest (the loop's
    own bookkeeping: failure checks, trace samples, progress), setup (world, controller, logger;
    not part of wall_s), plus the controller's own ``stats["timing_s"]`` entries (e.g.
    kinematics, qp_build, solve), which are parts of "controller".

    Trace (n samples, every 10 ms): t_s (n,), base_pos_m (n, 3) URDF root, rpy_rad (n, 3),
    thrust_n (n, 4) applied, contact_force_n (n, 4, 3) ground reaction per foot, world frame,
    foot_pos_m (n, 4, 3) foot-sphere centres of the measured state; plus ``controller/<key>`` arrays from the
    controller's ``trace`` when it has one, and ``controller/latency_s`` (per MPC step) when the
    latency is emulated.
    """
    spec = check_options(options)
    threads_limit = limit_threads()  # noqa: F841 -- keep alive for the whole run
    t_setup0 = time.perf_counter()
    world_config = spec.world_config(options)
    n_steps = int(round(spec.duration_s(options) / world_config.timestep_s))
    world = recorder = None
    started: list[RunObserver] = []
    result: RunResult | None = None
    try:
        observer_hooks = []
        for observer in observers:
            hook = observer.start(options, spec, world_config)
            started.append(observer)
            if hook is not None:
                observer_hooks.append(hook)
        world = World(world_config)
        if options.perturb:
            _perturb_start(world, options)
        controller = spec.make_controller(options, world_config)
        delay = _input_delay(options, world_config, latency_fn)
        if delay is not None:
            if not hasattr(controller, "input_delay"):
                raise ValueError(f"scenario {spec.name!r}: its controller solves no QP; latency cannot apply")
            controller.input_delay = delay
        _attach_hooks(controller, [*hooks, *observer_hooks], spec.name)
        if options.record_path is not None:
            from ..sim.record import Recorder  # imageio only when recording

            recorder = Recorder(world, options.record_path, fps=options.record_fps, force=options.replace_outputs)
        controller.reset(world.state())
        for observer in started:
            observer.before_loop()
        setup_s = time.perf_counter() - t_setup0
        outcome = step_loop(world, controller, recorder, n_steps, options, spec.name)
        encode_s = 0.0
        if recorder is not None:
            t0 = time.perf_counter()
            recorder.close()
            encode_s = time.perf_counter() - t0
            recorder = None
        arrays = outcome.trace.arrays()
        arrays.update(_controller_trace(controller))
        if delay is not None:
            arrays["controller/latency_s"] = np.asarray(delay.latencies_s, dtype=float)
        stats = dict(getattr(controller, "stats", {}) or {})
        summary = _summary(options, spec, world_config, outcome, arrays, stats, setup_s, encode_s)
        summary["deadline_misses"] = 0 if delay is None else delay.deadline_misses
        summary["dropped_answers"] = 0 if delay is None else delay.dropped
        result = RunResult(summary=summary, trace=arrays)
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    finally:
        if world is not None:
            world.close()
        for observer in started:
            observer.finish(result)
    return result


def _summary(options: RunOptions, spec: ScenarioSpec, world_config: WorldConfig, outcome: LoopOutcome,
             arrays: dict[str, np.ndarray], stats: dict[str, Any], setup_s: float,
             encode_s: float) -> dict[str, Any]:
    """The JSON-serialisable summary documented in :func:`run_scenario`."""
    state, wall_s = outcome.state, outcome.wall_s
    roll_end, pitch_end, _ = roll_pitch_yaw_rad(state.base_quat_xyzw)
    top_z = world_config.ground_top_z_m
    base = arrays["base_pos_m"]
    timing = {"physics": outcome.physics_s, "controller": outcome.controller_s,
              "record": outcome.record_s + encode_s,
              "rest": max(0.0, wall_s - outcome.physics_s - outcome.controller_s - outcome.record_s),
              "setup": setup_s}
    for key, value in (stats.get("timing_s") or {}).items():
        timing.setdefault(str(key), float(value))
    summary: dict[str, Any] = {
        "scenario": spec.name,
        "solver": options.solver,
        "formulation": options.formulation,
        "horizon": options.horizon,
        "seed": options.seed,
        "thrust_enabled": bool(options.thrust),
        "survived": outcome.fail is None,
        "t_end_s": round(state.t_s, 6),
        "t_fail_s": None if outcome.t_fail_s is None else round(outcome.t_fail_s, 6),
        "fail_reason": outcome.fail,
        "final_height_m": round(float(state.base_pos_m[2]) - top_z, 6),
        "final_roll_rad": round(roll_end, 6),
        "final_pitch_rad": round(pitch_end, 6),
        "rms_lateral_m": _round_or_none(_rms(base[:, 1])),
        "rms_height_err_m": _round_or_none(_rms(base[:, 2] - top_z - world_config.params.stand_height_m)),
        "max_abs_roll_rad": round(outcome.max_abs_roll_rad, 6),
        "max_abs_pitch_rad": round(outcome.max_abs_pitch_rad, 6),
        "peak_thrust_n": [round(float(v), 4) for v in outcome.peak_thrust_n],
        "max_friction_ratio": _round_or_none(_max_friction_ratio(arrays["contact_force_n"])),
        "max_mpc_friction_ratio": _round_or_none(_max_mpc_friction_ratio(arrays)),
        "qp_failures": int(stats.get("qp_failures", 0)),
        "wall_s": round(wall_s, 4),
        "sim_steps": outcome.steps_done,
        "real_time_factor": round(state.t_s / wall_s, 2) if wall_s > 0 else None,
        "steps_per_s": round(outcome.steps_done / wall_s, 1) if wall_s > 0 else None,
        "timing_s": {k: round(v, 4) for k, v in timing.items()},
    }
    if options.record_path is not None:
        summary["record_path"] = str(options.record_path)
    return summary


def _rms(values: np.ndarray) -> float | None:
    return float(math.sqrt(np.mean(np.square(values)))) if values.size else None


def _round_or_none(value: float | None, digits: int = 6) -> float | None:
    return None if value is None else round(value, digits)


#: (summary key, label, unit) rows of the human-readable table.
_TABLE_ROWS: tuple[tuple[str, str, str], ...] = (
    ("scenario", "scenario", ""), ("survived", "survived", ""), ("fail_reason", "failure", ""),
    ("t_end_s", "simulated", "s"), ("final_height_m", "final height", "m"),
    ("final_roll_rad", "final roll", "rad"), ("final_pitch_rad", "final pitch", "rad"),
    ("rms_lateral_m", "RMS lateral", "m"), ("rms_height_err_m", "RMS height error", "m"),
    ("max_abs_roll_rad", "max |roll|", "rad"), ("max_abs_pitch_rad", "max |pitch|", "rad"),
    ("peak_thrust_n", "peak thrust", "N"), ("max_friction_ratio", "max friction ratio", ""),
    ("qp_failures", "QP failures", ""), ("wall_s", "wall time", "s"),
    ("real_time_factor", "real-time factor", "x"), ("steps_per_s", "steps per second", "1/s"),
)


def summary_table(summary: dict[str, Any]) -> str:
    """The summary as a short aligned two-column table (for humans; ``--json`` for machines)."""
    rows: list[dict[str, str]] = []
    for key, label, unit in _TABLE_ROWS:
        if key == "fail_reason" and summary.get(key) is None:
            continue
        value = summary.get(key)
        if isinstance(value, list):
            text = ", ".join(f"{v:g}" for v in value)
        elif isinstance(value, float):
            text = f"{value:.0f}" if abs(value) >= 1e4 else f"{value:.4g}"
        else:
            text = str(value)
        rows.append({"quantity": label, "value": f"{text} {unit}".rstrip()})
    return text_table(rows, header=False)
