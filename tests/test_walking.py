"""Closed-loop behaviour of the walking MPC in PyBullet (each test simulates 2-10 s)."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from qpbench_husky.closedloop.runner import run_scenario
from qpbench_husky.closedloop.scenarios import RunOptions
from qpbench_husky.controller import solve as solve_module
from qpbench_husky.controller.gait import TrotGait
from qpbench_husky.controller.walking import WalkingConfig, WalkingController
from qpbench_husky.sim import World, WorldConfig

M_G = 6.6 * 9.81


def _stand_with_mpc(duration_s: float = 2.0, **config):
    """Run the MPC with a gait that never starts: all four legs in stance."""
    world = World(WorldConfig())
    ctrl = WalkingController(WalkingConfig(gait=TrotGait(start_s=1e9), v_des_m_s=0.0, **config),
                             world.config.timestep_s)
    ctrl.reset(world.state())
    forces = []
    for _ in range(int(duration_s / world.config.timestep_s)):
        state = world.state()
        world.step(*ctrl.compute(state))
        forces.append(world.contact_forces()[:, 2].sum())
    state = world.state()
    world.close()
    return state, ctrl, np.array(forces)


def test_standing_mpc_forces_hold_the_robot_up():
    state, ctrl, fz = _stand_with_mpc()
    assert abs(state.base_pos_m[2] - 0.28) < 0.02
    assert np.max(np.abs(state.rpy_rad[:2])) < 0.05
    # The MPC commands (and the ground returns) the weight: the tau = -J^T u_g sign is right.
    u0 = np.array(ctrl.mpc_trace["u0"])
    assert u0[-50:, [2, 5, 8, 11]].sum(axis=1).mean() == pytest.approx(M_G, rel=0.03)
    assert fz[-500:].mean() == pytest.approx(M_G, rel=0.03)
    assert ctrl.stats["qp_failures"] == 0


def test_hook_receives_every_problem_with_its_metadata():
    seen = []

    def hook(problem, outcome, meta):
        seen.append((problem, outcome, meta))

    result = run_scenario(RunOptions("trot", duration_s=0.5), hooks=[hook])
    assert result.summary["survived"]
    assert len(seen) == 50  # 0.5 s at 100 Hz
    problem, outcome, meta = seen[-1]
    assert isinstance(problem, qpsolvers.Problem) and outcome.status == "solved"
    assert [m.step_index for _, _, m in seen] == list(range(50))
    assert meta.contact_schedule.shape == (5, 4) and meta.x_ref.shape == (5, 12)
    # u_0's thrust entries, read through first_input_index, are what the sim applied next.
    idx = meta.first_input_index[12:]
    assert np.all(idx >= 0)
    np.testing.assert_allclose(outcome.solution.x[idx], result.trace["controller/u0"][-1][12:])


def test_trot_walks_forward_on_flat_ground():
    s = run_scenario(RunOptions("trot", duration_s=3.0)).summary
    assert s["survived"] and s["qp_failures"] == 0
    result = run_scenario(RunOptions("trot", duration_s=3.0))
    x_end = result.trace["base_pos_m"][-1, 0]
    assert x_end > 0.4  # ramped to 0.25 m/s after 0.3 s of standing
    assert s["rms_height_err_m"] < 0.03 and s["max_abs_roll_rad"] < 0.1


def test_beam_walk_keeps_the_feet_on_the_beam_with_thrust():
    result = run_scenario(RunOptions("beam"))
    s = result.summary
    assert s["survived"] and s["t_end_s"] == pytest.approx(10.0)
    assert s["rms_lateral_m"] < 0.01
    assert s["rms_height_err_m"] < 0.04
    feet = result.trace["foot_pos_m"]
    assert np.abs(feet[:, :, 1]).max() < 0.05  # every foot-sphere centre above the beam's top
    u0 = result.trace["controller/u0"]
    assert np.all(u0[:, 12:] <= 20.0 + 1e-6)


def test_beam_walk_without_thrust_falls():
    s = run_scenario(RunOptions("beam", thrust=False)).summary
    assert not s["survived"] and s["t_fail_s"] < 5.0


def test_push_without_thrust_falls_and_thrust_raises_the_push_survived():
    # 10 N on the 0.1 m path with foot centres allowed to its edges: survived only with thrust.
    with_thrust = run_scenario(RunOptions("push", push_force_n=10.0, path_half_width_m=0.05)).summary
    without = run_scenario(RunOptions("push", push_force_n=10.0, path_half_width_m=0.05, thrust=False)).summary
    assert with_thrust["survived"]
    assert not without["survived"] and without["t_fail_s"] < 2.5
    assert max(with_thrust["peak_thrust_n"]) > 5.0


def test_solver_failures_use_the_fallback_and_are_counted(monkeypatch):
    real = qpsolvers.solve_problem
    calls = {"n": 0}

    def flaky(problem, solver, initvals=None, **kw):
        calls["n"] += 1
        if calls["n"] % 4 == 0:
            raise RuntimeError("injected failure")
        if calls["n"] % 4 == 2:
            return None
        return real(problem, solver, initvals=initvals, **kw)

    monkeypatch.setattr(solve_module.qpsolvers, "solve_problem", flaky)
    s = run_scenario(RunOptions("trot", duration_s=1.0)).summary
    assert s["qp_failures"] == 50  # half of 100 MPC steps
    assert s["survived"]


def test_warm_start_changes_nothing_for_an_active_set_solver_answer():
    cold = run_scenario(RunOptions("trot", duration_s=1.0, solver="proxqp")).summary
    warm = run_scenario(RunOptions("trot", duration_s=1.0, solver="proxqp", warm_start=True)).summary
    assert cold["survived"] and warm["survived"]
    assert warm["final_height_m"] == pytest.approx(cold["final_height_m"], abs=2e-3)
