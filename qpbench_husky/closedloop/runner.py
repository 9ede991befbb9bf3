"""Run one scenario: build the world and the controller, step at the world's rate, judge, summarise.

Layer: closedloop. The run loop imports neither ``log`` nor ``report``: a caller that wants the QPs
logged or the run plotted passes observers (:class:`RunObserver`, e.g.
:class:`~qpbench_husky.closedloop.observers.QPLogObserver`).

Failure rule (checked on the measured state before every step, and on the final state):

* the base origin is lower than ``0.5 x`` the nominal standing height above the surface the robot
  started on (ground, or the beam's top): it collapsed;
* ``|roll|`` or ``|pitch|`` exceeds 0.8 rad: it tipped over;
* on the beam only: a foot-sphere centre is more than 0.02 m below the beam's top surface, i.e. a
  foot slipped off the beam (a foot standing on the beam has its centre one radius above it).

A run ends at the first failure. Trace samples are taken every 10 ms of simulated time; sample
``k`` holds the state measured at ``t_s[k]`` and the thrust applied and contact forces PyBullet
solved over the step that follows.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from tqdm import tqdm

from ..controller.base import Controller
from ..controller.delay import InputDelay, LatencyFn
from ..controller.types import StepHook
from ..sim.world import BEAM_HEIGHT_M, World, WorldConfig
from ..state import RobotState, roll_pitch_yaw_rad
from ..tables import text_table
from ..threads import limit_threads
from .scenarios import check_options, parse_latency
from .spec import RunOptions, ScenarioSpec, perturbation

__all__ = ["RunResult", "RunObserver", "run_scenario", "failure_reason", "summary_table", "roll_pitch_yaw_rad",
           "MIN_HEIGHT_FRACTION", "MAX_TILT_RAD", "FOOT_DROP_M", "TRACE_PERIOD_S", "STANCE_MIN_NORMAL_N"]

_log = logging.getLogger(__name__)

#: Fail when the base is below this fraction of the nominal height above the terrain top.
MIN_HEIGHT_FRACTION = 0.5
#: Fail when |roll| or |pitch| exceeds this (rad).
MAX_TILT_RAD = 0.8
#: On the beam, fail when a foot-sphere centre is this far below the beam's top surface (m).
FOOT_DROP_M = 0.02
#: The run loop pre-checks the feet on closed-form foot heights and asks PyBullet when they are
#: within this much (m) of the slip limit (they agree with PyBullet's to ~1e-8 m).
FOOT_PRECHECK_MARGIN_M = 1e-5
#: Trace sampling period (s of simulated time).
TRACE_PERIOD_S = 0.01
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


def failure_reason(state: RobotState, world: World,
                   roll_pitch_rad: tuple[float, float] | None = None) -> str | None:
    """The failure rule of this module applied to ``state``; None while the robot is fine.
    ``roll_pitch_rad`` saves recomputing the angles when the caller has them already."""
    cfg = world.config
    top_z = cfg.ground_top_z_m
    min_height = MIN_HEIGHT_FRACTION * cfg.params.stand_height_m
    height = float(state.base_pos_m[2]) - top_z
    if height < min_height:
        return f"base height {height:.3f} m above the terrain is below {min_height:.3f} m"
    if roll_pitch_rad is None:
        roll, pitch, _ = roll_pitch_yaw_rad(state.base_quat_xyzw)
    else:
        roll, pitch = roll_pitch_rad
    if abs(roll) > MAX_TILT_RAD:
        return f"|roll| {abs(roll):.3f} rad exceeds {MAX_TILT_RAD} rad"
    if abs(pitch) > MAX_TILT_RAD:
        return f"|pitch| {abs(pitch):.3f} rad exceeds {MAX_TILT_RAD} rad"
    if cfg.terrain == "beam":
        foot_z = world.foot_positions()[:, 2]
        limit = BEAM_HEIGHT_M - FOOT_DROP_M
        if foot_z.min() < limit:  # cheap test first: this runs every step
            leg = int(np.flatnonzero(foot_z < limit)[0])
            return (f"foot {leg} slipped off the beam (centre at z = {foot_z[leg]:.3f} m, "
                    f"below {limit:.3f} m)")
    return None


class _Trace:
    """Preallocated per-sample arrays, trimmed when the run ends."""

    def __init__(self, n_max: int) -> None:
        self.n = 0
        self.t_s = np.empty(n_max)
        self.base_pos_m = np.empty((n_max, 3))
        self.rpy_rad = np.empty((n_max, 3))
        self.thrust_n = np.empty((n_max, 4))
        self.contact_force_n = np.empty((n_max, 4, 3))
        self.contact_force_rows = self.contact_force_n.reshape(n_max, 12)  # a view, for World.contact_forces(out)
        self.foot_pos_m = np.empty((n_max, 4, 3))

    def next_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Views of row ``n`` (the next sample) of base_pos_m (3,), rpy_rad (3,) and foot_pos_m
        (4, 3). The foot positions are the closed form of the measured state (Pinocchio's to
        1e-12; PyBullet's link states would be those of the state before the last step)."""
        n = self.n
        return self.base_pos_m[n], self.rpy_rad[n], self.foot_pos_m[n]

    def arrays(self) -> dict[str, np.ndarray]:
        n = self.n
        return {"t_s": self.t_s[:n], "base_pos_m": self.base_pos_m[:n], "rpy_rad": self.rpy_rad[:n],
                "thrust_n": self.thrust_n[:n], "contact_force_n": self.contact_force_n[:n],
                "foot_pos_m": self.foot_pos_m[:n]}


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


@dataclass
class _LoopOutcome:
    """What the stepping loop measured (wall seconds per part, extremes, the last state)."""

    state: RobotState
    trace: _Trace
    steps_done: int = 0
    fail: str | None = None
    t_fail_s: float | None = None
    wall_s: float = 0.0
    physics_s: float = 0.0
    controller_s: float = 0.0
    record_s: float = 0.0
    max_abs_roll_rad: float = 0.0
    max_abs_pitch_rad: float = 0.0
    peak_thrust_n: np.ndarray = field(default_factory=lambda: np.zeros(4))


def _step_loop(world: World, controller: Controller, recorder: Any, n_steps: int, options: RunOptions,
               desc: str) -> _LoopOutcome:
    """Step ``n_steps`` times or until the failure rule fires. Hot path (cProfile: its per-step
    bookkeeping was a sixth of the beam walk's wall time): bound methods in locals, the attitude,
    the lowest foot and the thrust peak in one compiled call (:func:`.loop_kernels.step_check`), the
    failure rule pre-checked on its floats (:func:`failure_reason`, which builds the message and
    judges the feet on PyBullet's own link states, runs only when a threshold is crossed, or nearly
    so for the feet, and on the final state), no per-step temporaries."""
    from ..robot.kinematics import leg_geometry_of_urdf
    from .loop_kernels import step_check

    sample_every = max(1, int(round(TRACE_PERIOD_S / world.config.timestep_s)))
    out = _LoopOutcome(state=world.state(), trace=_Trace(n_steps // sample_every + 2))
    trace, peak_thrust = out.trace, out.peak_thrust_n
    zero_thrust = np.zeros(4)
    max_roll = max_pitch = t_physics = t_controller = t_record = 0.0
    progress, thrust_on = bool(options.progress), bool(options.thrust)
    bar = tqdm(total=n_steps, unit="step", desc=desc, file=sys.stderr, disable=not progress,
               mininterval=0.5, leave=False)
    # The thresholds of failure_reason, as floats: a step fails only if one of them is crossed. The
    # feet's pre-check uses the closed-form foot heights of the measured states: PyBullet's link
    # states, which failure_reason judges, are those of the state before the last step (it updates
    # them before integrating), equal to the closed form of that state to ~1e-8 m (float32
    # output; tests/test_leg_kernels.py). So the pre-check fires when this or the previous state's
    # lowest foot is within FOOT_PRECHECK_MARGIN_M of the limit, and failure_reason decides on
    # PyBullet's values: the rule is PyBullet's to the bit.
    cfg = world.config
    top_z, min_height = cfg.ground_top_z_m, MIN_HEIGHT_FRACTION * cfg.params.stand_height_m
    foot_limit = BEAM_HEIGHT_M - FOOT_DROP_M + FOOT_PRECHECK_MARGIN_M if cfg.terrain == "beam" else -math.inf
    geom = leg_geometry_of_urdf()
    perf = time.perf_counter
    world_state, world_step, compute = world.state, world.step, controller.compute
    # step_check writes the measured state's base position, attitude and foot-sphere centres into
    # the trace's next rows (views), every step: a sample step then only commits them (trace.n += 1).
    pos_row, rpy_row, feet_row = trace.next_rows()
    step_check(geom, out.state.base_pos_m, out.state.base_quat_xyzw, out.state.joint_q_rad, zero_thrust,
               zero_thrust.copy(), pos_row, rpy_row, feet_row)  # loads the kernel before the clock starts
    foot_z_before = math.inf  # the previous state's lowest foot (none before the first step)
    # A sample's contact forces are those PyBullet solved over the step after it: read once the
    # next World.state() has fetched that step's contact points (which it does every step), so the
    # trace adds no contact query of its own.
    forces_row = None
    t_loop0 = perf()
    k = 0
    for k in range(n_steps + 1):
        t0 = perf()
        state = world_state()
        t1 = perf()
        t_physics += t1 - t0
        if forces_row is not None:
            world.contact_forces(forces_row)
            forces_row = None
        # Also folds the previous step's applied thrust into the peak (the zeros of a fresh world
        # at k = 0), so the peak covers every step, the last one included.
        roll, pitch, yaw, base_z, foot_z = step_check(geom, state.base_pos_m, state.base_quat_xyzw, state.joint_q_rad,
                                                      world.last_thrust_n, peak_thrust, pos_row, rpy_row, feet_row)
        abs_roll, abs_pitch = abs(roll), abs(pitch)
        if abs_roll > max_roll:  # the value max(max_roll, abs_roll) picks, NaN included
            max_roll = abs_roll
        if abs_pitch > max_pitch:
            max_pitch = abs_pitch
        if (k == n_steps or base_z - top_z < min_height or abs_roll > MAX_TILT_RAD or abs_pitch > MAX_TILT_RAD
                or foot_z < foot_limit or foot_z_before < foot_limit):
            out.fail = failure_reason(state, world, (roll, pitch))
            if out.fail is not None or k == n_steps:  # the state after the last step is judged too
                break
        foot_z_before = foot_z
        sample = k % sample_every == 0
        if sample:  # base position, attitude and feet are in the rows already (step_check)
            i = trace.n
            trace.t_s[i] = state.t_s
        t2 = perf()
        torque, thrust = compute(state)
        if not thrust_on:
            thrust = zero_thrust
        t3 = perf()
        world_step(torque, thrust)
        t4 = perf()
        t_physics += t4 - t3
        t_controller += t3 - t2
        if sample:
            trace.thrust_n[i] = world.last_thrust_n
            forces_row = trace.contact_force_rows[i]
            trace.n += 1
            pos_row, rpy_row, feet_row = trace.next_rows()
        if recorder is not None:
            recorder.capture(world.t_s)
            t_record += perf() - t4
        if progress and k % 100 == 99:
            bar.update(100)
    out.wall_s = perf() - t_loop0
    bar.update(k - bar.n)
    bar.close()
    out.state, out.steps_done = state, k
    if out.fail is not None:
        out.t_fail_s = state.t_s
        _log.info("%s failed at t = %.3f s: %s", desc, state.t_s, out.fail)
    out.physics_s, out.controller_s, out.record_s = t_physics, t_controller, t_record
    out.max_abs_roll_rad, out.max_abs_pitch_rad = max_roll, max_pitch
    return out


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
        outcome = _step_loop(world, controller, recorder, n_steps, options, spec.name)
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


def _summary(options: RunOptions, spec: ScenarioSpec, world_config: WorldConfig, outcome: _LoopOutcome,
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
