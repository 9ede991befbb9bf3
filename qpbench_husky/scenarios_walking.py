"""The paper's walking scenarios (section V), registered into :data:`~qpbench_husky.scenarios.SCENARIOS`.

- ``trot``: trot on flat ground at 0.25 m/s, feet under the hips.
- ``beam``: trot along a 0.1 m x 0.1 m beam for 10 s, feet on the beam.
- ``push``: narrow-path trot on flat ground with a 40 N lateral push on the CoM from t = 1.0 s to
  1.5 s (toward -y, the robot's right, so the right pair of thrusters answers first, as in the
  paper's figure); ``--no-thrust`` is the baseline.

Narrow path: the paper gives no foot placement for narrow-path walking. We put the feet 0.03 m
from the centre line and clamp every touchdown target to +-0.03 m of it by default (the path
half-width), so the whole foot sphere (radius 0.02 m) stays on top of the 0.1 m beam. The push
scenario walks the same 0.1 m path on flat ground. ``RunOptions.path_half_width_m`` widens the
clamp (the feet still start 0.03 m from the centre line, or closer if the path is narrower): with
+-0.05 m (foot centres allowed to the path's edge) the robot walks without thrust, with +-0.03 m it
does not (measured; the prototype found the same threshold between 0.03 and 0.035 m).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .controller.base import Controller
from .scenarios import RunOptions, ScenarioSpec, register_scenario
from .sim.world import Push, WorldConfig

if TYPE_CHECKING:
    from .controller.walking import WalkingConfig

__all__ = ["NARROW_PATH_HALF_WIDTH_M", "NARROW_FOOT_HALF_WIDTH_M", "PUSH_FORCE_N", "PUSH_START_S", "PUSH_DURATION_S", "walking_config"]

NARROW_PATH_HALF_WIDTH_M = 0.03
#: Nominal distance of each foot from the centre line on a narrow path (m).
NARROW_FOOT_HALF_WIDTH_M = 0.03
PUSH_FORCE_N = 40.0
PUSH_START_S = 1.0
PUSH_DURATION_S = 0.5


def walking_config(options: RunOptions, world_config: WorldConfig, narrow: bool) -> WalkingConfig:
    """The controller settings of a walking scenario for one run's options."""
    # Imported here so that listing scenarios does not load Pinocchio and the solvers.
    from .controller.mpc_qp import MPCConfig
    from .controller.walking import WalkingConfig

    path = options.path_half_width_m if options.path_half_width_m is not None else (
        NARROW_PATH_HALF_WIDTH_M if narrow else None)
    feet = None if path is None else min(NARROW_FOOT_HALF_WIDTH_M, path)
    return WalkingConfig(
        mpc=MPCConfig(horizon=options.horizon, use_thrust=options.thrust,
                      thrust_max_n=world_config.thrust_max_n),
        formulation=options.formulation,
        solver=options.solver,
        warm_start=options.warm_start,
        foot_half_width_m=feet,
        foot_y_limit_m=path,
        terrain_top_z_m=world_config.ground_top_z_m,
        scenario=options.scenario,
    )


def _factory(narrow: bool):
    def make(options: RunOptions, world_config: WorldConfig) -> Controller:
        from .controller.walking import WalkingController

        return WalkingController(walking_config(options, world_config, narrow), world_config.timestep_s,
                                 params=world_config.params)
    return make


register_scenario(ScenarioSpec(
    name="trot", description="trot on flat ground at 0.25 m/s (feet under the hips)",
    terrain="flat", default_duration_s=5.0, pushes=(), make_controller=_factory(narrow=False)))
register_scenario(ScenarioSpec(
    name="beam", description="trot 10 s along a 0.1 m wide, 0.1 m tall beam, feet on the beam",
    terrain="beam", default_duration_s=10.0, pushes=(), make_controller=_factory(narrow=True),
    world_options={"initial_foot_half_width_m": NARROW_FOOT_HALF_WIDTH_M}))
register_scenario(ScenarioSpec(
    name="push", description="narrow-path trot, 40 N lateral push on the CoM from 1.0 s to 1.5 s",
    terrain="flat", default_duration_s=5.0,
    pushes=(Push((0.0, -PUSH_FORCE_N, 0.0), PUSH_START_S, PUSH_DURATION_S),),
    make_controller=_factory(narrow=True),
    world_options={"initial_foot_half_width_m": NARROW_FOOT_HALF_WIDTH_M}))
