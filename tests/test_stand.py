"""Standing controller, scenario registry, option checks and the run loop (runner)."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pybullet
import pytest

from qpbench_husky.closedloop import runner, scenarios
from qpbench_husky.closedloop.observers import QPLogObserver
from qpbench_husky.closedloop.runner import roll_pitch_yaw_rad, run_scenario
from qpbench_husky.closedloop.scenarios import (
    SCENARIOS,
    RunOptions,
    check_options,
    register_scenario,
)
from qpbench_husky.closedloop.stepping import failure_reason
from qpbench_husky.controller.stand import GRAVITY_M_S2, StandController
from qpbench_husky.errors import InputError
from qpbench_husky.output import check_output_dir
from qpbench_husky.robot.params import DEFAULT_PARAMS
from qpbench_husky.sim.world import BEAM_HEIGHT_M, Push, World, WorldConfig
from qpbench_husky.state import RobotState

NOMINAL_HEIGHT_M = DEFAULT_PARAMS.stand_height_m

SUMMARY_KEYS = {
    "scenario", "solver", "formulation", "horizon", "seed", "thrust_enabled", "survived", "t_end_s",
    "t_fail_s", "fail_reason", "final_height_m", "final_roll_rad", "final_pitch_rad", "rms_lateral_m",
    "rms_height_err_m", "max_abs_roll_rad", "max_abs_pitch_rad", "peak_thrust_n", "max_friction_ratio",
    "qp_failures", "wall_s", "sim_steps", "real_time_factor", "timing_s"}


class _Scripted:
    """A controller for run-loop tests: fixed torques and thrusts, records hooks it is given."""

    def __init__(self, torque_nm: np.ndarray | None = None, thrust_n: np.ndarray | None = None,
                 hold_pose: bool = False) -> None:
        self.torque_nm = np.zeros(12) if torque_nm is None else torque_nm
        self.thrust_n = np.zeros(4) if thrust_n is None else thrust_n
        self.stand = StandController() if hold_pose else None
        self.hooks: list[Any] = []
        self.calls = 0

    def add_hook(self, hook: Any) -> None:
        self.hooks.append(hook)

    def reset(self, state: RobotState) -> None:
        self.calls = 0

    def compute(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        self.calls += 1
        torque = self.stand.compute(state)[0] if self.stand else self.torque_nm
        return torque, self.thrust_n.copy()

    @property
    def stats(self) -> dict[str, Any]:
        return {"qp_failures": 3, "timing_s": {"solve": 0.125}}


@pytest.fixture
def temp_scenario(monkeypatch: pytest.MonkeyPatch):
    """Register scenarios for one test only."""
    monkeypatch.setattr(scenarios, "SCENARIOS", dict(SCENARIOS))

    def add(name: str, controller: Any, **changes: Any) -> Any:
        register_scenario(dataclasses.replace(SCENARIOS["stand"], name=name,
                                              make_controller=lambda options, world_config: controller,
                                              **changes))
        return controller

    return add


@pytest.fixture(scope="module")
def stand_run() -> runner.RunResult:
    return run_scenario(RunOptions(scenario="stand", duration_s=5.0))


def test_standing_five_seconds_holds_height_roll_and_pitch(stand_run: runner.RunResult) -> None:
    s = stand_run.summary
    assert s["survived"] and s["t_fail_s"] is None and s["fail_reason"] is None
    assert s["t_end_s"] == pytest.approx(5.0) and s["sim_steps"] == 5000
    assert abs(s["final_height_m"] - NOMINAL_HEIGHT_M) < 0.02
    assert abs(s["final_roll_rad"]) < 0.05 and abs(s["final_pitch_rad"]) < 0.05
    assert s["max_abs_roll_rad"] < 0.05 and s["max_abs_pitch_rad"] < 0.05
    trace = stand_run.trace
    np.testing.assert_array_less(np.abs(trace["base_pos_m"][:, 2] - NOMINAL_HEIGHT_M), 0.02)
    np.testing.assert_array_less(np.abs(trace["rpy_rad"][:, :2]), 0.05)
    # Standing still: the four feet carry the whole weight at the end, with little friction.
    weight_n = DEFAULT_PARAMS.total_mass_kg * GRAVITY_M_S2
    assert trace["contact_force_n"][-50:, :, 2].sum(axis=1).mean() == pytest.approx(weight_n, rel=0.02)
    assert 0.0 <= s["max_friction_ratio"] < 0.6
    assert s["peak_thrust_n"] == [0.0, 0.0, 0.0, 0.0]


def test_summary_is_complete_json_and_trace_is_sampled_every_10_ms(stand_run: runner.RunResult) -> None:
    s = stand_run.summary
    assert SUMMARY_KEYS <= set(s)
    assert json.loads(json.dumps(s)) == s
    assert {"physics", "controller", "record", "rest", "kinematics"} <= set(s["timing_s"])
    assert s["timing_s"]["kinematics"] <= s["timing_s"]["controller"]
    assert s["real_time_factor"] == pytest.approx(s["t_end_s"] / s["wall_s"], rel=0.01)
    trace = stand_run.trace
    n = 500
    np.testing.assert_allclose(trace["t_s"], np.arange(n) * 0.01, atol=1e-9)
    assert trace["base_pos_m"].shape == (n, 3) and trace["rpy_rad"].shape == (n, 3)
    assert trace["thrust_n"].shape == (n, 4)
    assert trace["contact_force_n"].shape == (n, 4, 3) and trace["foot_pos_m"].shape == (n, 4, 3)
    rms_y = np.sqrt(np.mean(trace["base_pos_m"][:, 1] ** 2))
    assert s["rms_lateral_m"] == pytest.approx(rms_y, abs=1e-6)


def test_feedforward_is_minus_jacobian_transpose_times_weight_share() -> None:
    ctrl = StandController()
    q = DEFAULT_PARAMS.nominal_joint_angles_rad()
    state = RobotState(t_s=0.0, base_pos_m=np.array([0.0, 0.0, NOMINAL_HEIGHT_M]),
                       base_quat_xyzw=np.array([0.0, 0.0, 0.0, 1.0]), base_lin_vel_m_s=np.zeros(3),
                       base_ang_vel_rad_s=np.zeros(3), joint_q_rad=q, joint_qd_rad_s=np.zeros(12),
                       foot_contact=np.ones(4, dtype=bool))
    torque, thrust = ctrl.compute(state)  # at the nominal pose the PD part is zero
    ctrl.kinematics.update(state.base_pos_m, state.base_quat_xyzw, q)
    jac = ctrl.kinematics.foot_jacobians()
    f = np.array([0.0, 0.0, DEFAULT_PARAMS.total_mass_kg * GRAVITY_M_S2 / 4])
    np.testing.assert_allclose(torque, np.concatenate([-jac[leg].T @ f for leg in range(4)]), atol=1e-12)
    np.testing.assert_array_equal(thrust, np.zeros(4))
    # Physically: the knee (bent backward) must push the foot down, i.e. extend against gravity;
    # the abduction joints carry nothing with the feet straight under the hips.
    assert np.all(torque[2::3] > 0.5) and np.allclose(torque[0::3], 0.0, atol=1e-9)


def test_feedforward_removes_most_of_the_pd_sag(temp_scenario) -> None:
    heights = {}
    for ff in (True, False):
        temp_scenario(f"stand_ff_{ff}", StandController(feedforward=ff))
        heights[ff] = run_scenario(RunOptions(f"stand_ff_{ff}", duration_s=1.0)).summary["final_height_m"]
    assert abs(heights[True] - NOMINAL_HEIGHT_M) < 0.25 * abs(heights[False] - NOMINAL_HEIGHT_M)


def test_a_limp_robot_fails_the_height_rule_and_the_run_stops_early(temp_scenario) -> None:
    temp_scenario("limp", _Scripted())
    result = run_scenario(RunOptions("limp", duration_s=3.0))
    s = result.summary
    assert not s["survived"] and "base height" in s["fail_reason"]
    assert 0.0 < s["t_fail_s"] < 1.0 and s["t_end_s"] == s["t_fail_s"]
    assert s["sim_steps"] == round(s["t_fail_s"] / 1e-3)
    assert s["final_height_m"] < 0.5 * NOMINAL_HEIGHT_M
    assert len(result.trace["t_s"]) == s["sim_steps"] // 10 + (s["sim_steps"] % 10 > 0)
    assert s["qp_failures"] == 3 and s["timing_s"]["solve"] == 0.125  # merged from controller.stats


def test_a_lateral_push_from_the_scenario_tips_the_robot_over(temp_scenario) -> None:
    temp_scenario("shove", StandController(), pushes=(Push((0.0, 60.0, 0.0), 0.2, 0.3),))
    s = run_scenario(RunOptions("shove", duration_s=2.0)).summary
    assert not s["survived"] and "roll" in s["fail_reason"]
    assert s["t_fail_s"] > 0.2  # nothing happens before the push starts
    assert s["max_abs_roll_rad"] > 0.8  # the failing state counts in the extremes


def test_foot_below_the_beam_top_is_a_slip_failure() -> None:
    with World(WorldConfig(terrain="beam")) as world:
        assert failure_reason(world.state(), world) is None
        # Beside the beam, 5 cm lower: the base is still high, but the feet hang below its top.
        world.set_base_pose(np.array([0.0, 0.3, BEAM_HEIGHT_M + NOMINAL_HEIGHT_M - 0.05]),
                            np.array([0.0, 0.0, 0.0, 1.0]))
        reason = failure_reason(world.state(), world)
    assert reason is not None and "slipped off the beam" in reason


def test_the_run_loop_stops_at_the_first_step_whose_feet_pybullet_puts_below_the_beam(temp_scenario) -> None:
    # Feet 12 cm off the centre line hang beside the 0.1 m beam: the limp robot drops until a foot
    # is 2 cm below the beam's top. The loop pre-checks the feet on closed-form kinematics; the step
    # it stops at must be the one the rule on PyBullet's link states picks, checked every step here.
    temp_scenario("straddle", _Scripted(), terrain="beam", world_options={"initial_foot_half_width_m": 0.12})
    options = RunOptions("straddle", duration_s=0.5)
    s = run_scenario(options).summary
    with World(scenarios.check_options(options).world_config(options)) as world:
        while (reason := failure_reason(world.state(), world)) is None:
            world.step(np.zeros(12), np.zeros(4))
        t_ref = world.t_s
    assert not s["survived"] and "slipped off the beam" in s["fail_reason"]
    assert s["fail_reason"] == reason and s["t_fail_s"] == pytest.approx(t_ref, abs=1e-9) and t_ref > 0.05


def test_tilt_rule_uses_roll_and_pitch() -> None:
    with World() as world:
        for axis, name in ((0, "roll"), (1, "pitch")):
            angles = [0.0, 0.0, 0.0]
            angles[axis] = 0.85
            world.set_base_pose(np.array([0.0, 0.0, 0.5]), np.array(pybullet.getQuaternionFromEuler(angles)))
            assert name in failure_reason(world.state(), world)


def test_thrust_is_zeroed_when_disabled_and_hooks_reach_the_controller(temp_scenario) -> None:
    ctrl = temp_scenario("thruster", _Scripted(thrust_n=np.array([0.0, 5.0, 0.0, 30.0]), hold_pose=True))
    hook = object()
    on = run_scenario(RunOptions("thruster", duration_s=0.05), hooks=[hook]).summary
    assert ctrl.hooks == [hook] and ctrl.calls == 50
    assert on["peak_thrust_n"] == [0.0, 5.0, 0.0, 20.0]  # clipped to the 20 N limit
    off = run_scenario(RunOptions("thruster", duration_s=0.05, thrust=False)).summary
    assert off["peak_thrust_n"] == [0.0, 0.0, 0.0, 0.0] and off["thrust_enabled"] is False


def test_roll_pitch_yaw_matches_pybullet() -> None:
    rng = np.random.default_rng(5)
    for _ in range(100):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        np.testing.assert_allclose(roll_pitch_yaw_rad(quat), pybullet.getEulerFromQuaternion(quat), atol=1e-6)


@pytest.mark.parametrize("changes, message", [
    ({"scenario": "moonwalk"}, "unknown scenario 'moonwalk' (known: "),
    ({"duration_s": -1.0}, "duration must be a positive"),
    ({"duration_s": 0.0}, "duration must be a positive"),
    ({"duration_s": float("nan")}, "duration must be a positive"),
    ({"solver": "nosuchsolver"}, "unknown solver 'nosuchsolver' (available: "),
    ({"formulation": "banded"}, "unknown formulation 'banded'"),
    ({"horizon": 0}, "horizon must be an integer >= 1"),
    ({"seed": -3}, "seed must be a non-negative integer"),
    ({"record_path": Path("run.avi")}, "must end in .gif or .mp4"),
    ({"record_path": Path("/nonexistent-dir/run.gif")}, "does not exist"),
    ({"record_path": Path("run.gif"), "record_fps": 0}, "record fps must be between 1 and"),
])
def test_bad_options_are_rejected_before_any_simulation(monkeypatch: pytest.MonkeyPatch, changes: dict,
                                                        message: str) -> None:
    def no_world(*args: object, **kwargs: object) -> None:
        raise AssertionError("a World was built before the options were checked")

    monkeypatch.setattr(runner, "World", no_world)
    options = dataclasses.replace(RunOptions("stand"), **changes)
    with pytest.raises(InputError) as err:
        run_scenario(options)
    assert message in str(err.value)
    if changes.get("scenario"):
        assert "stand" in str(err.value)  # the known scenarios are listed


def test_output_paths_under_a_file_are_rejected(tmp_path: Path) -> None:
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a directory")
    with pytest.raises(InputError, match="record path .* not a directory"):
        check_options(RunOptions("stand", record_path=blocker / "run.gif"))
    with pytest.raises(InputError, match="plot directory .* cannot be created"):
        check_output_dir(blocker / "plots", f"plot directory {blocker / 'plots'}")
    with pytest.raises(InputError, match="log directory .* exists and is not a directory"):
        QPLogObserver(blocker)
    # A directory that does not exist yet under a writable parent is fine, and is not created.
    check_output_dir(tmp_path / "a" / "b", "plot directory")
    QPLogObserver(tmp_path / "a" / "c")
    assert not (tmp_path / "a").exists()


def test_registering_a_duplicate_scenario_needs_replace(temp_scenario) -> None:
    with pytest.raises(ValueError, match="already registered"):
        register_scenario(SCENARIOS["stand"])
    with pytest.raises(ValueError, match="unknown terrain"):
        register_scenario(dataclasses.replace(SCENARIOS["stand"], name="lava", terrain="lava"))


class _Stall:
    """Adds ``stall_s`` of sleep to every call of a method and clocks it on its own timer: the time
    the run must charge to that method's bucket."""

    def __init__(self, method: Any, stall_s: float = 1e-3) -> None:
        self.method, self.stall_s, self.total_s = method, stall_s, 0.0

    def __get__(self, obj: Any, owner: Any = None) -> Any:
        def call(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            time.sleep(self.stall_s)
            self.total_s += time.perf_counter() - t0
            return self.method(obj, *args, **kwargs)

        return call


_CAPTURE = _Stall(lambda self, t_s: True)


class _SlowRecorder:
    """Stands in for the frame recorder: each capture sleeps 1 ms (no rendering)."""

    capture = _CAPTURE

    def __init__(self, world: Any, path: Any, fps: int = 30, force: bool = False) -> None:
        pass

    def close(self) -> None:
        return None

    def abort(self) -> None:
        return None


@pytest.mark.parametrize("bucket", ["physics", "controller", "record", "rest"])
def test_each_timing_bucket_holds_the_time_spent_in_its_part(bucket: str, monkeypatch: pytest.MonkeyPatch,
                                                             tmp_path: Path) -> None:
    """1 ms of sleep is added to every call of one part of the loop (World.step, the controller's
    compute, the recorder's capture, or the contact-force read that belongs to no timed part), clocked
    by its own timer. That time must be in the part's bucket and in no other: each bucket is measured,
    not the remainder of the others."""
    from qpbench_husky.sim import record

    options = RunOptions(scenario="stand", duration_s=0.2)
    if bucket == "physics":
        stall = _Stall(World.step)
        monkeypatch.setattr(World, "step", stall)
    elif bucket == "controller":
        stall = _Stall(StandController.compute)
        monkeypatch.setattr(StandController, "compute", stall)
    elif bucket == "rest":
        stall = _Stall(World.contact_forces)
        monkeypatch.setattr(World, "contact_forces", stall)
    else:
        stall = _CAPTURE
        stall.total_s = 0.0
        monkeypatch.setattr(record, "Recorder", _SlowRecorder)
        options = dataclasses.replace(options, record_path=tmp_path / "run.gif")
    t0 = time.perf_counter()
    s = run_scenario(options).summary
    elapsed_s = time.perf_counter() - t0
    timing = s["timing_s"]
    assert stall.total_s >= 0.018  # every step (200) or every sample (20) stalled at least 1 ms
    assert timing[bucket] >= stall.total_s
    for other in {"physics", "controller", "record", "rest"} - {bucket}:
        assert timing[other] < s["wall_s"] - stall.total_s, other  # the stall is not counted twice
    assert s["wall_s"] <= elapsed_s  # the loop's wall time is inside the test's own clock
