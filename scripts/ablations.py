"""Measure the controller decisions of the decisions table in docs/robot-and-controller.md (each against its alternative).

    python scripts/ablations.py [--json] [--json-out reports/ablations.json]

1. MPC inertia: body + hip links (default) vs the whole-body composite inertia: standing 2 s.
2. Lever-arm origin: whole-body CoM (default) vs base origin: standing pitch, and beam 10 s thrust.
3. Input cost: deviation from the nominal input (default) vs the paper's plain u' R u: standing 2 s.
4. Leg plan rate: 100 Hz (default) vs 1 kHz: wall time of the 10 s beam walk.
Threads pinned to 1; quadprog, dense, horizon 5, 1 kHz simulation.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import numpy as np  # noqa: E402

from qpbench_husky.closedloop.scenarios_walking import NARROW_FOOT_HALF_WIDTH_M, NARROW_PATH_HALF_WIDTH_M  # noqa: E402
from qpbench_husky.closedloop.stepping import failure_reason  # noqa: E402
from qpbench_husky.controller.gait import TrotGait  # noqa: E402
from qpbench_husky.controller.mpc_qp import MPCConfig  # noqa: E402
from qpbench_husky.controller.walking import WalkingConfig, WalkingController  # noqa: E402
from qpbench_husky.sim.world import World, WorldConfig  # noqa: E402


def run(config: WalkingConfig, terrain: str, duration_s: float, narrow: bool) -> dict:
    """One closed-loop run with ``config``; the same loop and failure rule as the runner."""
    world = World(WorldConfig(terrain=terrain,
                              initial_foot_half_width_m=NARROW_FOOT_HALF_WIDTH_M if narrow else None))
    if narrow:
        config = replace(config, foot_half_width_m=NARROW_FOOT_HALF_WIDTH_M, foot_y_limit_m=NARROW_PATH_HALF_WIDTH_M)
    config = replace(config, terrain_top_z_m=world.config.ground_top_z_m)
    ctrl = WalkingController(config, world.config.timestep_s)
    ctrl.reset(world.state())
    peak_thrust, fail, t0 = 0.0, None, time.perf_counter()
    for _ in range(int(round(duration_s / world.config.timestep_s))):
        state = world.state()
        fail = failure_reason(state, world)
        if fail:
            break
        torque, thrust = ctrl.compute(state)
        world.step(torque, thrust)
        peak_thrust = max(peak_thrust, float(world.last_thrust_n.max()))
    wall = time.perf_counter() - t0
    state = world.state()
    world.close()
    return {"survived": fail is None, "t_end_s": round(state.t_s, 3), "fail": fail,
            "pitch_rad": round(float(state.rpy_rad[1]), 4), "height_m": round(float(state.base_pos_m[2]), 4),
            "peak_thrust_n": round(peak_thrust, 2), "wall_s": round(wall, 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--json-out", help="also write the figures as a record the guide publishes "
                                       "(reports/ablations.json: command, load, commit)")
    args = ap.parse_args()
    import sys

    from qpbench_husky.envinfo import load_average, write_record
    from qpbench_husky.robot import DEFAULT_PARAMS, Kinematics

    load_before = load_average()

    kin = Kinematics()
    base = np.array([0.0, 0.0, DEFAULT_PARAMS.stand_height_m])
    kin.update(base, np.array([0.0, 0.0, 0.0, 1.0]), DEFAULT_PARAMS.nominal_joint_angles_rad())
    inertia = {"trunk_diag_kg_m2": np.round(np.diag(kin.trunk_inertia(base)), 4).tolist(),
               "composite_diag_kg_m2": np.round(np.diag(kin.composite_inertia()), 4).tolist(),
               "com_minus_base_m": np.round(kin.com() - base, 4).tolist()}
    stand = WalkingConfig(gait=TrotGait(start_s=1e9), v_des_m_s=0.0)  # the gait never starts
    walk = WalkingConfig()
    out = {
        "model_at_the_standing_pose": inertia,
        "stand_trunk_inertia": run(stand, "flat", 2.0, False),
        "stand_composite_inertia": run(replace(stand, inertia_model="composite"), "flat", 2.0, False),
        "stand_com_origin": run(stand, "flat", 2.0, False),
        "stand_base_origin": run(replace(stand, lever_arm_origin="base"), "flat", 2.0, False),
        "beam_com_origin": run(walk, "beam", 10.0, True),
        "beam_base_origin": run(replace(walk, lever_arm_origin="base"), "beam", 10.0, True),
        "stand_nominal_input_cost": run(stand, "flat", 2.0, False),
        "stand_absolute_input_cost": run(replace(stand, mpc=MPCConfig(input_cost="absolute")), "flat", 2.0, False),
        "beam_leg_plan_100hz": run(walk, "beam", 10.0, True),
        "beam_leg_plan_1khz": run(replace(walk, leg_plan_rate_hz=1000.0), "beam", 10.0, True),
    }
    if args.json_out:
        write_record(args.json_out, out, sys.argv, load_before)
    if args.json:
        print(json.dumps(out))
        return
    for name, r in out.items():
        print(f"{name:28s} " + "  ".join(f"{k}={v}" for k, v in r.items()))


if __name__ == "__main__":
    main()
