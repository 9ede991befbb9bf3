"""The stepping loop of a run and its failure rule (layer: closedloop).

Failure rule (checked on the measured state before every step, and on the final state):

* the base origin is lower than ``0.5 x`` the nominal standing height above the surface the robot
  started on (ground, or the beam's top): it collapsed;
* ``|roll|`` or ``|pitch|`` exceeds 0.8 rad: it tipped over;
* on the beam only: a foot-sphere centre is more than 0.02 m below the beam's top surface, i.e. a
  foot slipped off the beam (a foot standing on the beam has its centre one radius above it).

A run ends at the first failure. Trace samples are taken every 10 ms of simulated time; sample
``k`` holds the state measured at ``t_s[k]`` and the thrust applied and contact forces PyBullet
solved over the step that follows. :func:`~.runner.run_scenario` builds the world and the controller
around :func:`step_loop` and summarises what it measured.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from ..controller.base import Controller
from ..sim.world import BEAM_HEIGHT_M, World
from ..state import RobotState, roll_pitch_yaw_rad
from .spec import RunOptions

__all__ = ["failure_reason", "step_loop", "Trace", "LoopOutcome", "MIN_HEIGHT_FRACTION", "MAX_TILT_RAD",
           "FOOT_DROP_M", "FOOT_PRECHECK_MARGIN_M", "TRACE_PERIOD_S"]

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


class Trace:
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


@dataclass
class LoopOutcome:
    """What the stepping loop measured (wall seconds per part, extremes, the last state)."""

    state: RobotState
    trace: Trace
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


def step_loop(world: World, controller: Controller, recorder: Any, n_steps: int, options: RunOptions,
              desc: str) -> LoopOutcome:
    """Step ``n_steps`` times or until the failure rule fires. Hot path (cProfile: its per-step
    bookkeeping was a sixth of the beam walk's wall time): bound methods in locals, the attitude,
    the lowest foot and the thrust peak in one compiled call (:func:`.loop_kernels.step_check`), the
    failure rule pre-checked on its floats (:func:`failure_reason`, which builds the message and
    judges the feet on PyBullet's own link states, runs only when a threshold is crossed, or nearly
    so for the feet, and on the final state), no per-step temporaries."""
    from ..robot.kinematics import leg_geometry_of_urdf
    from .loop_kernels import step_check

    sample_every = max(1, int(round(TRACE_PERIOD_S / world.config.timestep_s)))
    out = LoopOutcome(state=world.state(), trace=Trace(n_steps // sample_every + 2))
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
