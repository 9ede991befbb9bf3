"""Thrust-aware centroidal MPC walking controller (paper, sections III-IV).

Every ``mpc.dt_s`` it measures the state, updates d_i, r_i and e_i (the dense re-plan: in closed form,
inside its one compiled build call; the sparse one: from Pinocchio), builds the MPC QP
(:func:`~qpbench_husky.controller.mpc_qp.build_mpc_problem`), solves it
(:func:`~qpbench_husky.controller.solve.solve_checked`), hands (problem, outcome, meta) to its hooks,
and holds u_0 until the next re-plan. Every simulator step it turns the held forces into joint torques:

- stance legs: tau = -J_i^T u_g,i - K_d qd (J_i = d foot / d q of that leg; the leg pushes on the
  ground with -u_g,i so that the ground pushes on the robot with u_g,i), plus light damping;
- swing legs: joint PD (K_p, K_d) to the IK solution of a Bezier swing towards a Raibert target.

The MPC's thrusts drive the simulator's thrusters.

Layer: controller.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import qpsolvers

from ..robot import lever_kernels as _lever_kernels_loaded_at_import  # noqa: F401 - see build_kernels below
from ..robot.kinematics import Kinematics
from ..robot.params import DEFAULT_PARAMS, LEG_SIGN_Y, RobotParams
from ..state import RobotState
from . import build_kernels as _loaded_at_import  # noqa: F401 - the compiled build loads at set-up, not in a step
from .centroidal import GRAVITY_M_S2, CentroidalModel
from .delay import InputDelay
from .gait import TrotGait
from .lazy_kernels import build_kernels
from .leg_plan_kernels import PLAN_CONSTANTS, Q_DES, plan_legs, step_commands
from .mpc_qp import (
    DecisionLayout,
    MPCConfig,
    build_mpc_problem,
    decision_layout,
    dense_kernel_inputs,
    dense_problem,
    nominal_inputs,
)
from .solve import shift_plan, solve_checked
from .types import SolveOutcome, StepHook, StepMeta

__all__ = ["WalkingConfig", "WalkingController"]

#: Swing IK settings (tolerance m, iterations, damping) and the regularisation of the swing-rate
#: solve (J + reg I)^-1 v.
_IK_TOL_M, _IK_MAX_ITER, _IK_DAMPING, _JAC_REG = 1e-4, 5, 1e-4, 1e-6
_perf = time.perf_counter


@dataclass(frozen=True)
class WalkingConfig:
    """Controller settings (SI units). Defaults are those the prototype found to walk."""

    mpc: MPCConfig = field(default_factory=MPCConfig)
    gait: TrotGait = field(default_factory=TrotGait)
    formulation: str = "dense"
    solver: str = "quadprog"
    solver_settings: dict[str, Any] = field(default_factory=dict)
    warm_start: bool = False
    v_des_m_s: float = 0.25
    #: The commanded speed ramps from 0 at the gait start to v_des over this time.
    speed_ramp_s: float = 0.5
    swing_height_m: float = 0.06
    raibert_gain: float = 0.1
    #: Lateral offset of each foot's nominal position from the path's centre line (m); None = under
    #: the hip (0.07 m). Narrow-path gaits put the feet closer to the centre line.
    foot_half_width_m: float | None = None
    #: Feet targets are clamped to |y - y_path| <= this (m); None = no clamp.
    foot_y_limit_m: float | None = None
    path_y_m: float = 0.0
    terrain_top_z_m: float = 0.0
    swing_kp: float = 30.0
    swing_kd: float = 1.0
    stance_kd: float = 0.3
    #: Rate of the leg plan (swing IK, J^T f); the joint PD runs every simulator step in between.
    #: The MPC rate by default: gait events fall on MPC steps, and a 1 kHz leg plan walks the beam
    #: with a thrust peak of 11.3 N against 6.05 N (``scripts/ablations.py``; at about the same
    #: wall time since the plan is compiled, where the numpy/Pinocchio plan doubled it).
    leg_plan_rate_hz: float = 100.0
    #: "com" (the paper): d_i, r_i and the state's position are taken from Pinocchio's whole-body
    #: CoM, which sits 2.7 cm behind and 4.6 cm below the base origin here (knees point back).
    #: "base": the base origin. The prototype preferred "base"; in our model "base" stands with a
    #: steady 0.09 rad pitch error (the MPC balances the wrong point) and its beam walk peaks at
    #: 18.4 N of thrust against 6.05 N with "com" (``scripts/ablations.py``), so we follow the paper.
    lever_arm_origin: str = "com"
    #: "trunk" or "composite"; see WalkingController._model_inertia.
    inertia_model: str = "trunk"
    scenario: str = "walk"
    run_id: str = ""


class WalkingController:
    """Implements :class:`~qpbench_husky.controller.base.Controller` for the walking MPC."""

    def __init__(self, config: WalkingConfig, sim_dt_s: float, params: RobotParams = DEFAULT_PARAMS,
                 kinematics: Kinematics | None = None) -> None:
        self.config = config if config.run_id else replace(config, run_id=uuid.uuid4().hex[:12])
        self.params = params
        self.kin = kinematics or Kinematics(params=params)
        self.sim_dt_s = sim_dt_s
        self.replan_every = max(1, int(round(config.mpc.dt_s / sim_dt_s)))
        q_nom = params.nominal_joint_angles_rad(config.foot_half_width_m)
        self.kin.update(np.array([0.0, 0.0, params.stand_height_m]), np.array([0.0, 0.0, 0.0, 1.0]), q_nom)
        # Height of the whole-body CoM above the base origin at the nominal pose (negative: legs hang).
        self._com_drop_m = float(self.kin.com()[2] - params.stand_height_m)
        self.model = CentroidalModel(mass_kg=self.kin.mass_kg, inertia_body_kg_m2=self._model_inertia(params))
        self._hooks: list[StepHook] = []
        self._step = 0
        self._mpc_step = 0
        self._u0 = np.zeros(16)
        self._plan: np.ndarray | None = None       # (N, 16) inputs of the last accepted plan
        self._plan_states: np.ndarray | None = None
        self._plan_age = 0                          # MPC steps since the last accepted plan
        self._swing_start = np.zeros((4, 3))
        self._was_stance = np.ones(4, dtype=bool)
        # Leg plan (refreshed every leg_plan_every simulator steps): one (5, 12) array, rows
        # feed-forward torque, joint targets, their rates and the per-joint gains (rows TAU_FF,
        # Q_DES, QD_DES, KP, KD of leg_plan_kernels).
        self.leg_plan_every = max(1, int(round(1.0 / (config.leg_plan_rate_hz * sim_dt_s))))
        self._leg_plan_t_s = 0.0
        self._leg_plan = np.zeros((5, 12))
        self._leg_plan[Q_DES] = q_nom
        # The commands compute() returns, refilled every step: joint torques (12,), thrusts (4,).
        self._tau, self._thrust = np.zeros(12), np.zeros(4)
        # Per-leg nominal foot position under the hip in the base frame (4, 3), with the
        # narrow-path lateral offset applied: the swing's Raibert reference.
        self._hip_base = np.array([params.hip_position_m(leg) for leg in range(4)])
        if config.foot_half_width_m is not None:
            self._hip_base[:, 1] = np.array(LEG_SIGN_Y) * config.foot_half_width_m
        gait = config.gait
        constants = {
            "swing_duration_s": gait.swing_duration_s, "stance_duration_s": gait.stance_duration_s,
            "swing_height_m": config.swing_height_m, "raibert_gain": config.raibert_gain,
            "ground_z_m": config.terrain_top_z_m + params.foot_radius_m,
            "foot_y_limit_m": np.nan if config.foot_y_limit_m is None else config.foot_y_limit_m,
            "path_y_m": config.path_y_m, "swing_kp": config.swing_kp, "swing_kd": config.swing_kd,
            "stance_kd": config.stance_kd, "ik_tol_m": _IK_TOL_M, "ik_max_iter": _IK_MAX_ITER,
            "ik_damping": _IK_DAMPING, "jac_reg": _JAC_REG, "gait_start_s": gait.start_s,
            "gait_period_s": gait.period_s, "gait_duty": gait.duty}
        for leg_name, offset in zip(("fl", "fr", "rl", "rr"), gait.offsets):
            constants[f"gait_offset_{leg_name}"] = offset
        self._plan_constants = np.array([constants[name] for name in PLAN_CONSTANTS], dtype=float)
        self._load_kernels(q_nom)
        # The dense re-plan computes the CoM and the lever arms in closed form inside its compiled
        # build call (no Pinocchio in the MPC step); the sparse re-plan reads them from Pinocchio.
        self._closed_form_replan = config.formulation == "dense"
        #: Decision layouts (with the dense kernel's per-layout inputs) by contact schedule bytes.
        self._layouts_by_schedule: dict[bytes, tuple[DecisionLayout, Any]] = {}
        self._timing = {"kinematics": 0.0, "qp_build": 0.0, "solve": 0.0, "leg_control": 0.0, "hooks": 0.0}
        self._counts = {"mpc_steps": 0, "qp_failures": 0, "ik_failures": 0}
        self.mpc_trace: dict[str, list] = {"t_s": [], "u0": [], "contact": [], "status": []}
        #: Emulated solve latency (None: answers apply at their tick); see controller/delay.py.
        self.input_delay: InputDelay | None = None

    def _load_kernels(self, q_nom: np.ndarray) -> None:
        """Call the compiled leg kernels once on scratch data at the nominal pose, so that loading
        them (from numba's on-disk cache, or compiling them on a first install) is part of building
        the controller, not of its first control step."""
        plan, h = self._leg_plan.copy(), self.params.stand_height_m
        plan_legs(self.kin.leg_geometry, self.kin.gravity_m_s2, np.array([0.0, 0.0, h]), np.array([0.0, 0.0, 0.0, 1.0]),
                  np.zeros(3), q_nom.copy(), np.zeros(16), 0.0, 0.0, self._plan_constants, self._hip_base,
                  np.zeros((4, 3)), np.ones(4, dtype=bool), plan)
        step_commands(plan, 0.0, q_nom.copy(), np.zeros(12), np.zeros(16), np.empty(12), np.empty(4))

    def _model_inertia(self, params: RobotParams) -> np.ndarray:
        """The MPC's body inertia (3, 3), at the nominal pose.

        "trunk" (default): body + hip links about the base origin. In stance the feet are pinned, so
        the legs do not turn with the body; the composite inertia of the whole robot (Pinocchio's
        CCRBA, about diag(0.054, 0.138, 0.127) kg m^2) then overstates what the ground forces act
        against by about 3x, and the MPC's corrections overshoot by that factor: we measured a
        period-2 oscillation at the MPC rate and a fall after 1.07 s of standing
        (``scripts/ablations.py``).
        "composite": the whole-body composite inertia about the CoM.
        """
        if self.config.inertia_model == "composite":
            return self.kin.composite_inertia()
        return self.kin.trunk_inertia(np.array([0.0, 0.0, params.stand_height_m]))

    # -- Controller protocol -------------------------------------------------------------------
    #: Solves the centroidal MPC's QP every MPC step.
    solves_qp = True

    def add_hook(self, hook: StepHook) -> None:
        """Call ``hook(problem, outcome, meta)`` after every MPC solve."""
        self._hooks.append(hook)

    @property
    def trace(self) -> Mapping[str, Sequence[Any]]:
        """Per MPC step: ``t_s``, ``u0`` (16,) applied first inputs in N, ``contact`` (4,), ``status``."""
        return self.mpc_trace

    @property
    def stats(self) -> dict[str, Any]:
        return {**self._counts, "timing_s": dict(self._timing)}

    def reset(self, state: RobotState) -> None:
        self.kin.update(state.base_pos_m, state.base_quat_xyzw, state.joint_q_rad)
        self._swing_start = self.kin.foot_positions()

    def compute(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """Joint torques (12,) (N m) and thrusts (4,) (N) for ``state``. Both arrays belong to the
        controller and are refilled by the next call: copy them to keep them."""
        step = self._step
        replan = step % self.replan_every == 0
        plan_legs = step % self.leg_plan_every == 0
        if self.input_delay is not None:
            arrived = self.input_delay.due(step)
            if arrived is not None:  # a delayed answer lands: the stance feed-forward needs it now
                self._accept_plan(*arrived)
                plan_legs = True
        if replan:
            self._update_kinematics(state)
            self._replan(state)
        t0 = _perf()
        if plan_legs:
            self._plan_legs(state)
        # Joint-level law, every simulator step: tau = tau_ff + Kp (q_d + qd_d lag - q) + Kd (qd_d - qd),
        # with q_d moving along qd_d between leg plans, and u0's thrusts; one compiled call.
        tau, thrust = self._tau, self._thrust
        step_commands(self._leg_plan, state.t_s - self._leg_plan_t_s, state.joint_q_rad, state.joint_qd_rad_s,
                      self._u0, tau, thrust)
        self._timing["leg_control"] += _perf() - t0
        self._step = step + 1
        return tau, thrust

    # -- internals -----------------------------------------------------------------------------
    def _update_kinematics(self, state: RobotState) -> None:
        """Pinocchio's placements at ``state`` for the re-plan, timed as "kinematics". Not for the
        dense re-plan, whose kinematics (CoM, feet, thrusters, axes) is part of its compiled build
        call and so counted in "qp_build", as the lever arms were before."""
        if self._closed_form_replan:
            return
        t0 = time.perf_counter()
        self.kin.update(state.base_pos_m, state.base_quat_xyzw, state.joint_q_rad)
        self._timing["kinematics"] += time.perf_counter() - t0

    def _v_des(self, t_s: float) -> float:
        gait = self.config.gait
        if t_s < gait.start_s:
            return 0.0
        ramp = self.config.speed_ramp_s
        return self.config.v_des_m_s * (min(1.0, (t_s - gait.start_s) / ramp) if ramp > 0 else 1.0)

    def _mpc_state(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """x0 (12,) and the lever-arm origin (3,). With the CoM as origin, its velocity is the
        base's carried to the CoM as a rigid body (v + w x (c - p)); leg motion is neglected.
        (One compiled pass, ``build_kernels.mpc_state``.)"""
        com = self.config.lever_arm_origin == "com"
        origin = self.kin.com() if com else state.base_pos_m
        x0 = build_kernels().mpc_state(state.rpy_rad, origin, state.base_pos_m, state.base_lin_vel_m_s,
                                       state.base_ang_vel_rad_s, com)
        return x0, origin

    def _reference(self, x0: np.ndarray, t_s: float) -> np.ndarray:
        """x_ref (N, 12): the commanded forward speed (ramped from the gait start), its integral
        from x0's position, the path's y and the standing height (``build_kernels.ramp_reference``:
        scalar math over the N steps, in the operation order of the vector form
        t = t_s + dt k, v = v_des clip((t - t_0) / T, 0, 1), x = x0 + cumsum(v) dt)."""
        cfg = self.config
        height = cfg.terrain_top_z_m + self.params.stand_height_m
        if cfg.lever_arm_origin == "com":
            height += self._com_drop_m
        return build_kernels().ramp_reference(float(x0[3]), float(t_s), cfg.mpc.horizon, cfg.mpc.dt_s,
                                              cfg.gait.start_s, cfg.speed_ramp_s, cfg.v_des_m_s,
                                              float(cfg.path_y_m), float(height))

    def _dense_step(self, state: RobotState, layout: DecisionLayout,
                    kernel_inputs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                    ) -> tuple[np.ndarray, np.ndarray, qpsolvers.Problem] | None:
        """(x0, x_ref, problem) of the dense formulation: what :meth:`_mpc_state`, lever arms,
        ``model.discrete``, :meth:`_reference` and ``build_mpc_problem`` give (the same QP to
        rounding: the CoM, feet, thrusters and thrust axes come from the closed-form kinematics of
        ``robot/lever_kernels.py`` instead of Pinocchio), with the kinematics and the numeric steps
        in one compiled call (``build_kernels.dense_replan``: each separate call costs ~10 us in the
        loop, the caches being cold after the physics steps). Its time is counted in "qp_build".
        ``kernel_inputs`` is ``dense_kernel_inputs(layout)`` when the caller holds it. None when
        the dynamics lack the structure the compiled build relies on (never for this model); then
        Pinocchio is brought up to ``state`` here for the generic build that follows."""
        cfg, mpc = self.config, self.config.mpc
        com = cfg.lever_arm_origin == "com"
        height = cfg.terrain_top_z_m + self.params.stand_height_m
        if com:
            height += self._com_drop_m
        all_cols, var_step, g_template = kernel_inputs or dense_kernel_inputs(layout)
        nu = all_cols.shape[0]
        P, q = np.empty((nu, nu)), np.empty(nu)
        model, kin = self.model, self.kin
        u_scale = model.mass_kg * GRAVITY_M_S2 if mpc.input_cost == "nominal" else 0.0
        x0, x_ref, ok = build_kernels().dense_replan(
            kin.leg_geometry, kin.body_table, state.base_pos_m, state.base_quat_xyzw, state.joint_q_rad,
            state.base_lin_vel_m_s, state.base_ang_vel_rad_s, com, model.inverse_inertia_body, model.mass_kg,
            GRAVITY_M_S2, float(state.t_s), mpc.horizon, mpc.dt_s, cfg.gait.start_s, cfg.speed_ramp_s,
            cfg.v_des_m_s, float(cfg.path_y_m), float(height), layout.state_w, layout.r_diag, layout.fz_share,
            u_scale, all_cols, var_step, P, q)
        if not ok:
            kin.update(state.base_pos_m, state.base_quat_xyzw, state.joint_q_rad)
            return None
        return x0, x_ref, dense_problem(P, q, layout, g_template)

    def _replan(self, state: RobotState) -> None:
        cfg, mpc = self.config, self.config.mpc
        t_s = state.t_s
        t0 = time.perf_counter()
        schedule = cfg.gait.contact_schedule(t_s, mpc.horizon, mpc.dt_s)
        # Layouts (and the dense kernel's per-layout inputs) by schedule: the config and the
        # formulation are fixed per controller, so the schedule's bytes are the whole key.
        layouts = self._layouts_by_schedule
        key = schedule.tobytes()
        cached = layouts.get(key)
        if cached is None:
            layout = decision_layout(schedule, mpc, cfg.formulation)
            cached = layouts[key] = (layout, dense_kernel_inputs(layout) if cfg.formulation == "dense" else None)
        layout, kernel_inputs = cached
        built = self._dense_step(state, layout, kernel_inputs) if kernel_inputs is not None else None
        if built is None:
            x0, origin = self._mpc_state(state)
            d, r, e = self.kin.lever_arms(origin)
            dyn = self.model.discrete(float(x0[2]), d, r, e, mpc.dt_s)
            x_ref = self._reference(x0, t_s)
            problem = build_mpc_problem(dyn, x0, x_ref, schedule, mpc, self.model.mass_kg, cfg.formulation, layout)
        else:
            x0, x_ref, problem = built
        initvals = None
        if cfg.warm_start and self._plan is not None:
            initvals = shift_plan(self._plan, self._plan_states, layout)
        self._timing["qp_build"] += time.perf_counter() - t0
        outcome = solve_checked(problem, cfg.solver, initvals, cfg.solver_settings)
        self._timing["solve"] += outcome.solve_time_s
        outcome = self._hand_over(outcome, layout, schedule)
        self._counts["mpc_steps"] += 1
        tr = self.mpc_trace
        tr["t_s"].append(t_s)
        tr["u0"].append(self._u0.copy())
        tr["contact"].append(schedule[0].copy())
        tr["status"].append(outcome.status)
        if self._hooks:
            t1 = time.perf_counter()
            meta = StepMeta(run_id=cfg.run_id, scenario=cfg.scenario, formulation=cfg.formulation,
                            horizon=mpc.horizon, dt_s=mpc.dt_s, step_index=self._mpc_step, t_s=t_s,
                            contact_schedule=schedule, gait_phase=cfg.gait.gait_phase(t_s), x0=x0,
                            x_ref=x_ref, solver=cfg.solver, solver_settings=dict(cfg.solver_settings),
                            first_input_index=layout.first_input_index)
            for hook in self._hooks:
                hook(problem, outcome, meta)
            self._timing["hooks"] += time.perf_counter() - t1
        self._mpc_step += 1

    def _hand_over(self, outcome: SolveOutcome, layout: DecisionLayout, schedule: np.ndarray) -> SolveOutcome:
        """What this tick's answer does to the applied input (the latency/deadline rule of
        :mod:`.delay` when ``input_delay`` is set): a solved answer is applied now, later (pending) or
        dropped on a missed deadline; a failed or dropped one applies the previous plan's next input
        (the nominal weight share once the plan is used up). Returns the outcome, a failure marked as
        having used the fallback."""
        cfg, delay, verdict = self.config, self.input_delay, "now"
        if delay is not None:
            latency_s = delay.latency_of(self._mpc_step, outcome.solve_time_s)
        if outcome.status == "solved":
            assert outcome.solution is not None  # "solved" carries its answer (controller/types.py)
            plan = layout.inputs(outcome.solution.x)
            states = layout.states(outcome.solution.x) if layout.state_steps else None
            if delay is not None:
                verdict = delay.submit(self._step, self._mpc_step, latency_s, (plan, states))
            if verdict == "now":
                self._accept_plan(plan, states)
        else:
            self._counts["qp_failures"] += 1
            outcome = SolveOutcome(outcome.solution, outcome.status, outcome.solve_time_s, True, outcome.error)
        if outcome.status != "solved" or verdict == "dropped":
            self._plan_age += 1
            if self._plan is not None and self._plan_age < cfg.mpc.horizon:
                self._u0 = self._plan[self._plan_age]
            else:  # nothing left to fall back on: carry the weight on the planned stance legs
                self._u0 = nominal_inputs(schedule[:1], self.model.mass_kg)[0]
        return outcome

    def _accept_plan(self, plan: np.ndarray, states: np.ndarray | None) -> None:
        """Apply a solved plan: inputs (N, 16), and the state variables (len(layout.state_steps), 12)
        of a formulation that has them, else None."""
        self._plan, self._plan_states, self._plan_age = plan, states, 0
        self._u0 = plan[0]

    def _plan_legs(self, state: RobotState) -> None:
        """Refresh the leg plan (one compiled call, :func:`~.leg_plan_kernels.plan_legs`): stance legs
        get tau_ff = g(q) - J^T u_g and light damping (the legs are 2.6 kg of the 6.6 kg: without
        compensating their own weight, -J^T f over-extends the stance legs, prototype finding 4);
        swing legs get the IK of their Bezier point towards the Raibert target as the joint target
        and J^-1 v as its rate. A swing IK that fails keeps the last reachable target and is counted."""
        t_s = state.t_s
        self._leg_plan_t_s = t_s
        kin = self.kin
        self._counts["ik_failures"] += plan_legs(
            kin.leg_geometry, kin.gravity_m_s2, state.base_pos_m, state.base_quat_xyzw, state.base_lin_vel_m_s,
            state.joint_q_rad, self._u0, t_s, self._v_des(t_s), self._plan_constants, self._hip_base,
            self._swing_start, self._was_stance, self._leg_plan)
