"""What one closed-loop run is: :class:`RunOptions` (everything a user chooses) and
:class:`ScenarioSpec` (the world to build and the controller that drives the robot), plus the seeded
perturbation of a run's start. Layer: closedloop. No registry here: :mod:`.scenarios` builds it."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..controller.base import Controller
from ..sim.world import Push, WorldConfig
from ..vocabulary import FORMULATIONS

__all__ = ["RunOptions", "ScenarioSpec", "ControllerFactory", "Perturbation", "perturbation",
           "FORMULATIONS", "LATENCY_MODES", "PERTURB_POS_M", "PERTURB_ANGLE_RAD", "PERTURB_PUSH_S"]

#: Latency emulation modes (``fixed:MS`` carries its value); see :mod:`qpbench_husky.controller.delay`.
LATENCY_MODES: tuple[str, ...] = ("off", "measured", "fixed", "recorded", "target")
#: Seeded start perturbation: uniform in +-PERTURB_POS_M per base axis (m), +-PERTURB_ANGLE_RAD
#: per base angle (rad), and push onsets shifted by a uniform +-PERTURB_PUSH_S (s).
PERTURB_POS_M = 0.003
PERTURB_ANGLE_RAD = 0.003
PERTURB_PUSH_S = 0.02


@dataclass(frozen=True)
class Perturbation:
    """A run's seeded start offsets: base position (3,) m, roll/pitch/yaw (3,) rad, push onset s."""

    base_pos_m: np.ndarray
    base_rpy_rad: np.ndarray
    push_shift_s: float


def perturbation(seed: int) -> Perturbation:
    """The offsets of seed ``seed``, drawn from ``np.random.default_rng(seed)`` in a fixed order."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-PERTURB_POS_M, PERTURB_POS_M, 3)
    rpy = rng.uniform(-PERTURB_ANGLE_RAD, PERTURB_ANGLE_RAD, 3)
    return Perturbation(pos, rpy, float(rng.uniform(-PERTURB_PUSH_S, PERTURB_PUSH_S)))


@dataclass(frozen=True)
class RunOptions:
    """One run's choices. ``duration_s`` None means the scenario's default; ``record_path`` a .gif or
    .mp4 file to render (``record_fps`` frames per simulated second). Plots and QP logs are not
    options: they attach to a run as observers (:mod:`.observers`)."""

    scenario: str
    duration_s: float | None = None
    seed: int = 0
    solver: str = "quadprog"
    formulation: str = "dense"
    horizon: int = 5
    thrust: bool = True
    record_path: Path | None = None
    record_fps: int = 30
    progress: bool = False
    #: Magnitude (N) of the scenario's pushes, keeping their direction and timing; None = default.
    push_force_n: float | None = None
    #: Warm-start each MPC solve with the previous plan shifted one step.
    warm_start: bool = False
    #: Solver keyword arguments (a settings profile's, see ``bench.profiles.solver_kwargs``).
    solver_settings: Mapping[str, Any] = field(default_factory=dict)
    #: The seed perturbs the start (base pose, push onset; :func:`perturbation`) when True.
    perturb: bool = False
    #: MPC period (ms): the re-planning interval and the deadline of each solve.
    period_ms: float = 10.0
    #: Latency emulation: "off", "measured" (solve wall time x slowdown), "fixed:MS", "recorded"
    #: (``recorded_latency_s``, one entry per MPC step, e.g. from an earlier run's results),
    #: "target:NAME@CLOCK..." (processor in the loop: :mod:`.processor`, the run's caller supplies it).
    latency: str = "off"
    slowdown: float = 1.0
    on_miss: str = "hold"
    recorded_latency_s: tuple[float, ...] | None = None
    #: Narrow-path scenarios: touchdown targets are clamped to this distance from the centre line
    #: (m); None = the scenario's default (0.03 m: the foot sphere stays on the 0.1 m beam).
    path_half_width_m: float | None = None
    #: Let ``record_path`` replace a file qpbench-husky did not write (``--force``; see
    #: :mod:`qpbench_husky.output`).
    replace_outputs: bool = False


#: ``make_controller(options, world_config) -> Controller``.
ControllerFactory = Callable[[RunOptions, WorldConfig], Controller]


def _with_magnitude(force_n: tuple[float, float, float], magnitude_n: float) -> tuple[float, float, float]:
    """``force_n`` (N, world frame) scaled to the magnitude ``magnitude_n`` (N), same direction."""
    fx, fy, fz = (float(v) for v in np.asarray(force_n) * (magnitude_n / max(float(np.linalg.norm(force_n)), 1e-12)))
    return fx, fy, fz


@dataclass(frozen=True)
class ScenarioSpec:
    """A named scenario: terrain ``"flat"`` or ``"beam"``, default duration (s), external pushes,
    and the factory of its controller. ``world_options`` are extra :class:`WorldConfig` fields
    (e.g. ``{"beam_length_m": 4.0}``)."""

    name: str
    description: str
    terrain: str
    default_duration_s: float
    pushes: tuple[Push, ...]
    make_controller: ControllerFactory
    world_options: Mapping[str, Any] = field(default_factory=dict)

    def world_config(self, options: RunOptions) -> WorldConfig:
        """The :class:`WorldConfig` of a run of this scenario with ``options``."""
        pushes = self.pushes
        if options.push_force_n is not None:
            pushes = tuple(replace(p, force_n=_with_magnitude(p.force_n, options.push_force_n)) for p in pushes)
        world_options = dict(self.world_options)
        if options.path_half_width_m is not None and "initial_foot_half_width_m" in world_options:
            world_options["initial_foot_half_width_m"] = min(world_options["initial_foot_half_width_m"],
                                                             options.path_half_width_m)
        if options.perturb and pushes:
            shift = perturbation(options.seed).push_shift_s
            pushes = tuple(replace(p, start_s=p.start_s + shift) for p in pushes)
        return WorldConfig(terrain=self.terrain, pushes=pushes, seed=options.seed, **world_options)

    def duration_s(self, options: RunOptions) -> float:
        """Simulated seconds to run: the option if given, else the scenario default."""
        return self.default_duration_s if options.duration_s is None else float(options.duration_s)
