"""Scenarios a run can simulate, the options of a run, and their validation.

A :class:`ScenarioSpec` says what world to build and which controller drives the robot;
:data:`SCENARIOS` maps names to specs (only ``stand`` here; walking scenarios register themselves
with :func:`register_scenario`). :class:`RunOptions` is everything a user chooses for one run, and
:func:`check_options` rejects bad options with an :class:`~qpbench_husky.errors.InputError` *before*
any simulation starts, so a typo never costs a long run.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .controller.base import Controller
from .errors import InputError
from .sim.world import Push, WorldConfig
from .solvers import check_solver
from .vocabulary import FORMULATIONS

__all__ = ["ScenarioSpec", "RunOptions", "SCENARIOS", "register_scenario", "check_options",
           "FORMULATIONS", "RECORD_SUFFIXES", "MAX_RECORD_FPS"]

RECORD_SUFFIXES: tuple[str, ...] = (".gif", ".mp4")
#: Frames are grabbed on simulator steps; above this rate a video is just slow, not smoother.
MAX_RECORD_FPS = 120


@dataclass(frozen=True)
class RunOptions:
    """One run's choices. ``duration_s`` None means the scenario's default; ``record_path`` a .gif or
    .mp4 file to render (``record_fps`` frames per simulated second); ``plot_dir`` / ``log_dir``
    where plots and the QP-instance log go (None: none)."""

    scenario: str
    duration_s: float | None = None
    seed: int = 0
    solver: str = "quadprog"
    formulation: str = "dense"
    horizon: int = 5
    thrust: bool = True
    record_path: Path | None = None
    record_fps: int = 30
    plot_dir: Path | None = None
    log_dir: Path | None = None
    progress: bool = False
    #: Magnitude (N) of the scenario's pushes, keeping their direction and timing; None = default.
    push_force_n: float | None = None
    #: Warm-start each MPC solve with the previous plan shifted one step.
    warm_start: bool = False
    #: Narrow-path scenarios: touchdown targets are clamped to this distance from the centre line
    #: (m); None = the scenario's default (0.03 m: the foot sphere stays on the 0.1 m beam).
    path_half_width_m: float | None = None


#: ``make_controller(options, world_config) -> Controller``.
ControllerFactory = Callable[[RunOptions, WorldConfig], Controller]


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
            pushes = tuple(replace(p, force_n=tuple(float(v) for v in np.asarray(p.force_n) * (
                options.push_force_n / max(float(np.linalg.norm(p.force_n)), 1e-12)))) for p in pushes)
        world_options = dict(self.world_options)
        if options.path_half_width_m is not None and "initial_foot_half_width_m" in world_options:
            world_options["initial_foot_half_width_m"] = min(world_options["initial_foot_half_width_m"],
                                                             options.path_half_width_m)
        return WorldConfig(terrain=self.terrain, pushes=pushes, seed=options.seed, **world_options)

    def duration_s(self, options: RunOptions) -> float:
        """Simulated seconds to run: the option if given, else the scenario default."""
        return self.default_duration_s if options.duration_s is None else float(options.duration_s)


def _make_stand_controller(options: RunOptions, world_config: WorldConfig) -> Controller:
    # Imported here so that listing scenarios does not load Pinocchio.
    from .controller.stand import StandController

    return StandController(params=world_config.params)


SCENARIOS: dict[str, ScenarioSpec] = {}


def register_scenario(spec: ScenarioSpec, replace: bool = False) -> ScenarioSpec:
    """Add ``spec`` to :data:`SCENARIOS`; a second spec of the same name needs ``replace=True``."""
    if spec.terrain not in ("flat", "beam"):
        raise ValueError(f"scenario {spec.name!r}: unknown terrain {spec.terrain!r}")
    if spec.name in SCENARIOS and not replace:
        raise ValueError(f"scenario {spec.name!r} is already registered")
    SCENARIOS[spec.name] = spec
    return spec


register_scenario(ScenarioSpec(
    name="stand", description="stand still on flat ground (joint PD + gravity feed-forward)",
    terrain="flat", default_duration_s=5.0, pushes=(), make_controller=_make_stand_controller))


def _probe_writable_dir(directory: Path) -> str | None:
    """None if a file can be created in ``directory``, else the reason it cannot."""
    if not directory.exists():
        return "does not exist"
    if not directory.is_dir():
        return "is not a directory"
    try:
        # Actually create a file: permission bits alone say nothing for root or read-only mounts.
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def _check_creatable_dir(what: str, path: Path) -> None:
    """An output directory must exist and be writable, or be creatable under a writable ancestor."""
    if path.exists():
        if not path.is_dir():
            raise InputError(f"{what} {str(path)!r} exists and is not a directory")
        reason = _probe_writable_dir(path)
        if reason:
            raise InputError(f"{what} {str(path)!r} is not writable: {reason}")
        return
    ancestor = path.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    reason = _probe_writable_dir(ancestor)
    if reason:
        raise InputError(f"{what} {str(path)!r} cannot be created: {str(ancestor)!r} {reason}")


def _check_record_path(path: Path, fps: int) -> None:
    if path.suffix.lower() not in RECORD_SUFFIXES:
        raise InputError(f"record path {str(path)!r} must end in .gif or .mp4")
    if path.is_dir():
        raise InputError(f"record path {str(path)!r} is a directory")
    parent = path.absolute().parent
    reason = _probe_writable_dir(parent)
    if reason:
        raise InputError(f"record path {str(path)!r} is not writable: directory {str(parent)!r} {reason}")
    if not 1 <= fps <= MAX_RECORD_FPS:
        raise InputError(f"record fps must be between 1 and {MAX_RECORD_FPS}, got {fps}")


def check_options(options: RunOptions) -> ScenarioSpec:
    """Validate every option and return the scenario's spec; raises :class:`InputError` naming the
    first bad option. Creates nothing."""
    spec = SCENARIOS.get(options.scenario)
    if spec is None:
        raise InputError(f"unknown scenario {options.scenario!r} (known: {', '.join(sorted(SCENARIOS))})")
    if options.duration_s is not None and not (math.isfinite(options.duration_s) and options.duration_s > 0):
        raise InputError(f"duration must be a positive number of seconds, got {options.duration_s}")
    if not isinstance(options.seed, int) or options.seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {options.seed}")
    check_solver(options.solver)
    if options.formulation not in FORMULATIONS:
        raise InputError(f"unknown formulation {options.formulation!r} (known: {', '.join(FORMULATIONS)})")
    if not isinstance(options.horizon, int) or options.horizon < 1:
        raise InputError(f"horizon must be an integer >= 1, got {options.horizon}")
    if options.path_half_width_m is not None and not (
            math.isfinite(options.path_half_width_m) and 0.0 < options.path_half_width_m <= 0.15):
        raise InputError(f"path half-width must be in (0, 0.15] m, got {options.path_half_width_m}")
    if options.push_force_n is not None:
        if not spec.pushes:
            raise InputError(f"scenario {spec.name!r} has no push to set a force for")
        if not (math.isfinite(options.push_force_n) and options.push_force_n >= 0):
            raise InputError(f"push force must be a non-negative number of newtons, got {options.push_force_n}")
    if options.record_path is not None:
        _check_record_path(Path(options.record_path), options.record_fps)
    if options.plot_dir is not None:
        _check_creatable_dir("plot directory", Path(options.plot_dir))
    if options.log_dir is not None:
        _check_creatable_dir("log directory", Path(options.log_dir))
    return spec



# The walking scenarios (trot, beam, push) register themselves on import.
from . import scenarios_walking  # noqa: E402,F401
