"""The scenario registry and the validation of a run's options. Layer: closedloop.

:func:`build_registry` makes the registry explicitly: ``stand`` (here) plus the walking scenarios of
:mod:`.scenarios_walking`; :data:`SCENARIOS` is the registry every command uses. Nothing registers
itself on import. :func:`check_options` rejects bad options with an
:class:`~qpbench_husky.errors.InputError` *before* any simulation starts, so a typo never costs a
long run. :class:`RunOptions` and :class:`ScenarioSpec` live in :mod:`.spec`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from ..controller.base import Controller
from ..controller.delay import ON_MISS
from ..controller.mpc_qp import MAX_HORIZON
from ..errors import InputError
from ..output import OutputDir
from ..sim.world import WorldConfig
from ..solvers import check_solver
from ..vocabulary import check_formulation
from .scenarios_walking import walking_scenarios
from .spec import FORMULATIONS, RunOptions, ScenarioSpec
from .target_latency import is_target_latency, parse_target_latency

__all__ = ["ScenarioSpec", "RunOptions", "SCENARIOS", "build_registry", "register_scenario", "check_options",
           "parse_latency", "FORMULATIONS", "RECORD_SUFFIXES", "MAX_RECORD_FPS", "MAX_DURATION_S", "MAX_HORIZON",
           "MAX_PERIOD_MS", "MAX_RECORD_FRAMES"]

RECORD_SUFFIXES: tuple[str, ...] = (".gif", ".mp4")
#: Frames are grabbed on simulator steps; above this rate a video is just slow, not smoother.
MAX_RECORD_FPS = 120
#: Most frames a recording may hold: they stay in memory until encoded (230 kB each at 320 x 240), so
#: 3000 frames (100 s at 30 fps) take about 0.7 GB.
MAX_RECORD_FRAMES = 3000
#: Longest run accepted (simulated s): one hour, 360 000 MPC steps (a 10 s walk takes tens of seconds
#: here); beyond that a typo (1e9) would only end in a wall-time limit or an overflow.
MAX_DURATION_S = 3600.0
#: Longest MPC period accepted (ms): one second, a hundred times the paper's.
MAX_PERIOD_MS = 1000.0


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
    """``off`` | ``measured`` | ``recorded`` -> (mode, None); ``fixed:MS`` -> ("fixed", seconds);
    ``target:NAME[-PRECISION][@CLOCK][:cpi=low|high]`` -> ("target", None), its target and clock
    checked (:func:`~.target_latency.parse_target_latency` gives the rest)."""
    if is_target_latency(text):
        parse_target_latency(text)
        return "target", None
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
    raise InputError(f"unknown latency {text!r} (off, measured, fixed:MS, recorded:RESULTS, "
                     "target:NAME@CLOCK[:cpi=low|high])")


def _check_record_path(path: Path, fps: int, force: bool, duration_s: float) -> None:
    if path.suffix.lower() not in RECORD_SUFFIXES:
        raise InputError(f"record path {str(path)!r} must end in .gif or .mp4")
    if not os.path.lexists(path.absolute().parent):  # one file: its folder is the user's, not ours to create
        raise InputError(f"record path {str(path)!r}: directory {str(path.parent)!r} does not exist")
    # The output policy, now: the file is written at the end of the run.
    OutputDir(path.absolute().parent, f"record path {str(path)!r}", force=force).check([path.name])
    if not 1 <= fps <= MAX_RECORD_FPS:
        raise InputError(f"record fps must be between 1 and {MAX_RECORD_FPS}, got {fps}")
    frames = math.floor(duration_s * fps) + 1
    if frames > MAX_RECORD_FRAMES:
        raise InputError(f"record: {duration_s:g} s at {fps} fps is {frames} frames, above the {MAX_RECORD_FRAMES} a "
                         "recording holds in memory; lower --fps or --duration")


def _is_number(value: object) -> bool:
    """A finite int or float (not a bool: TOML's true is no duration)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_options(options: RunOptions) -> ScenarioSpec:
    """Validate every option and return the scenario's spec; raises :class:`InputError` naming the
    first bad option. Creates nothing."""
    spec = SCENARIOS.get(options.scenario)
    if spec is None:
        raise InputError(f"unknown scenario {options.scenario!r} (known: {', '.join(sorted(SCENARIOS))})")
    if options.duration_s is not None and not (_is_number(options.duration_s) and 0 < options.duration_s <= MAX_DURATION_S):
        raise InputError(f"duration must be a positive number of seconds, at most {MAX_DURATION_S:g}, "
                         f"got {options.duration_s!r}")
    if not isinstance(options.seed, int) or isinstance(options.seed, bool) or not 0 <= options.seed < 2**32:
        raise InputError(f"seed must be a non-negative integer below 2**32, got {options.seed!r}")
    if not isinstance(options.solver, str):
        raise InputError(f"solver must be a name, got {options.solver!r}")
    from ..target.build import TARGET_SOLVERS

    if not (is_target_latency(options.latency) and options.solver in TARGET_SOLVERS):  # a C build: the processor's
        check_solver(options.solver, allow_test_solvers=True)  # a "module:function" must import and be callable
    if not isinstance(options.horizon, int) or isinstance(options.horizon, bool) or not 1 <= options.horizon <= MAX_HORIZON:
        raise InputError(f"horizon must be an integer >= 1 and <= {MAX_HORIZON}, got {options.horizon!r}")
    check_formulation(options.formulation, options.horizon, "formulation")
    for name in ("thrust", "warm_start"):
        if not isinstance(getattr(options, name), bool):
            raise InputError(f"{name} must be true or false, got {getattr(options, name)!r}")
    if options.path_half_width_m is not None and not (
            _is_number(options.path_half_width_m) and 0.0 < options.path_half_width_m <= 0.15):
        raise InputError(f"path half-width must be in (0, 0.15] m, got {options.path_half_width_m}")
    if options.push_force_n is not None:
        if not spec.pushes:
            raise InputError(f"scenario {spec.name!r} has no push to set a force for")
        if not (_is_number(options.push_force_n) and options.push_force_n >= 0):
            raise InputError(f"push force must be a non-negative number of newtons, got {options.push_force_n}")
    if not (_is_number(options.period_ms) and 0 < options.period_ms <= MAX_PERIOD_MS):
        raise InputError(f"period must be a positive number of milliseconds, at most {MAX_PERIOD_MS:g}, "
                         f"got {options.period_ms!r}")
    mode, _ = parse_latency(options.latency)
    if not (_is_number(options.slowdown) and options.slowdown > 0):
        raise InputError(f"slowdown must be a positive number, got {options.slowdown}")
    if options.on_miss not in ON_MISS:
        raise InputError(f"unknown on-miss policy {options.on_miss!r} (known: {', '.join(ON_MISS)})")
    if mode == "recorded" and options.recorded_latency_s is None:
        raise InputError("latency 'recorded' needs the recorded latencies of a run")
    if options.record_path is not None:
        _check_record_path(Path(options.record_path), options.record_fps, options.replace_outputs,
                           spec.duration_s(options))
    return spec
