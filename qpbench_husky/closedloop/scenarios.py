"""The scenario registry and the validation of a run's options. Layer: closedloop.

:func:`build_registry` makes the registry explicitly: ``stand`` (here) plus the walking scenarios of
:mod:`.scenarios_walking`; :data:`SCENARIOS` is the registry every command uses. Nothing registers
itself on import. :func:`check_options` rejects bad options with an
:class:`~qpbench_husky.errors.InputError` *before* any simulation starts, so a typo never costs a
long run. :class:`RunOptions` and :class:`ScenarioSpec` live in :mod:`.spec`.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

from ..controller.base import Controller
from ..controller.delay import ON_MISS
from ..errors import InputError
from ..sim.world import WorldConfig
from ..solvers import check_solver
from .scenarios_walking import walking_scenarios
from .spec import FORMULATIONS, RunOptions, ScenarioSpec

__all__ = ["ScenarioSpec", "RunOptions", "SCENARIOS", "build_registry", "register_scenario", "check_options",
           "check_creatable_dir", "parse_latency", "FORMULATIONS", "RECORD_SUFFIXES", "MAX_RECORD_FPS"]

RECORD_SUFFIXES: tuple[str, ...] = (".gif", ".mp4")
#: Frames are grabbed on simulator steps; above this rate a video is just slow, not smoother.
MAX_RECORD_FPS = 120


def _make_stand_controller(options: RunOptions, world_config: WorldConfig) -> Controller:
    # Imported here so that listing scenarios does not load Pinocchio.
    from ..controller.stand import StandController

    return StandController(params=world_config.params)


STAND = ScenarioSpec(
    name="stand", description="stand still on flat ground (joint PD + gravity feed-forward)",
    terrain="flat", default_duration_s=5.0, pushes=(), make_controller=_make_stand_controller)


def build_registry() -> dict[str, ScenarioSpec]:
    """Every scenario by name: ``stand`` and the walking scenarios (trot, beam, push)."""
    registry: dict[str, ScenarioSpec] = {}
    for spec in (STAND, *walking_scenarios()):
        register_scenario(spec, registry=registry)
    return registry


def register_scenario(spec: ScenarioSpec, replace: bool = False,
                      registry: dict[str, ScenarioSpec] | None = None) -> ScenarioSpec:
    """Add ``spec`` to ``registry`` (default :data:`SCENARIOS`); a second spec of the same name
    needs ``replace=True``."""
    registry = SCENARIOS if registry is None else registry
    if spec.terrain not in ("flat", "beam"):
        raise ValueError(f"scenario {spec.name!r}: unknown terrain {spec.terrain!r}")
    if spec.name in registry and not replace:
        raise ValueError(f"scenario {spec.name!r} is already registered")
    registry[spec.name] = spec
    return spec


SCENARIOS: dict[str, ScenarioSpec] = build_registry()


def parse_latency(text: str) -> tuple[str, float | None]:
    """``off`` | ``measured`` | ``recorded`` -> (mode, None); ``fixed:MS`` -> ("fixed", seconds)."""
    mode, _, value = str(text).partition(":")
    if mode in ("off", "measured", "recorded") and not value:
        return mode, None
    if mode == "fixed":
        try:
            ms = float(value)
        except ValueError:
            ms = math.nan
        if not (math.isfinite(ms) and ms >= 0):
            raise InputError(f"latency {text!r}: fixed:MS needs a non-negative number of milliseconds")
        return "fixed", ms / 1000.0
    raise InputError(f"unknown latency {text!r} (off, measured, fixed:MS, recorded:RESULTS)")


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


def check_creatable_dir(what: str, path: Path) -> None:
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
    if ":" not in options.solver:  # "module:function" test solvers are resolved when they run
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
    if not (math.isfinite(options.period_ms) and options.period_ms > 0):
        raise InputError(f"period must be a positive number of milliseconds, got {options.period_ms}")
    mode, _ = parse_latency(options.latency)
    if not (isinstance(options.slowdown, (int, float)) and math.isfinite(options.slowdown) and options.slowdown > 0):
        raise InputError(f"slowdown must be a positive number, got {options.slowdown}")
    if options.on_miss not in ON_MISS:
        raise InputError(f"unknown on-miss policy {options.on_miss!r} (known: {', '.join(ON_MISS)})")
    if mode == "recorded" and options.recorded_latency_s is None:
        raise InputError("latency 'recorded' needs the recorded latencies of a run")
    if options.record_path is not None:
        _check_record_path(Path(options.record_path), options.record_fps)
    return spec
