"""The latency of a processor-in-the-loop run, and the target a pick is judged on: which emulated
core runs the C solver, in which precision, at which clock, with which cycle estimate.

Layer: closedloop. Text form (``closed-loop --latency``; ``pick --target`` takes it without the
``target:`` prefix and the ``cpi`` part)::

    target:NAME[-float32|-float64][@CLOCK][:cpi=low|high]

- ``NAME``: a target of the targets table (:mod:`qpbench_husky.target.table`), emulated (not a board).
- precision: ``-float32`` / ``-float64`` name the build as the replay's ``target:NAME-float32`` does;
  without a suffix the target's FPU precision (``float32`` on the ``cortex-m4f``, ``float64`` on the
  ``cortex-m7``): the build the part would run. (The replay's bare ``target:NAME`` is its float64
  build, since a replay compares both; in the loop the default is what the part would fly.) Rows
  always record the explicit form, ``target:cortex-m4f-float32@168MHz:cpi=high``.
- ``CLOCK``: a number and a unit, ``Hz``, ``kHz``, ``MHz`` or ``GHz`` (``168MHz``, ``1.5GHz``), between
  :data:`MIN_CLOCK_HZ` and :data:`MAX_CLOCK_HZ`; without it the reference part's clock.
- ``cpi``: the cycle estimate that becomes the latency, ``high`` (default: the manual's worst case)
  or ``low``.

The latency of an MPC step is then the counted cycles of its QP (that estimate, applied to the exact
instruction mix) divided by the clock.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace

from ..errors import InputError

__all__ = ["TargetLatency", "parse_target_latency", "parse_target_option", "format_clock", "parse_clock",
           "is_target_latency", "MIN_CLOCK_HZ", "MAX_CLOCK_HZ", "CPI_CHOICES", "TARGET_LATENCY_PREFIX"]

TARGET_LATENCY_PREFIX = "target:"
#: Slowest and fastest clock accepted (Hz): below 1 MHz every MPC QP takes seconds; above 10 GHz no
#: such core exists (a typo such as 168e9).
MIN_CLOCK_HZ = 1e6
MAX_CLOCK_HZ = 1e10
CPI_CHOICES: tuple[str, ...] = ("low", "high")
_UNITS = {"hz": 1.0, "khz": 1e3, "mhz": 1e6, "ghz": 1e9}
_CLOCK = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([a-zA-Z]+)\s*$")
_PRECISIONS = ("float32", "float64")


@dataclass(frozen=True)
class TargetLatency:
    """A target, the precision of its build, the clock (Hz) and the cycle estimate used."""

    target: str
    precision: str
    clock_hz: float
    cpi: str = "high"

    @property
    def text(self) -> str:
        """The explicit form rows record (``target:NAME-PRECISION@CLOCK:cpi=CPI``)."""
        return f"{TARGET_LATENCY_PREFIX}{self.target}-{self.precision}@{format_clock(self.clock_hz)}:cpi={self.cpi}"

    @property
    def replay_path(self) -> str:
        """The replay path of the same build (``target:NAME`` float64, ``target:NAME-float32``)."""
        return f"{TARGET_LATENCY_PREFIX}{self.target}" + ("-float32" if self.precision == "float32" else "")

    def at_clock(self, clock_hz: float) -> TargetLatency:
        """The same target and build at another clock (Hz)."""
        return replace(self, clock_hz=float(clock_hz))


def format_clock(clock_hz: float) -> str:
    """``168MHz``, ``1.5GHz``: six significant digits, which :func:`parse_clock` reads back."""
    if clock_hz >= 1e9:
        return f"{clock_hz / 1e9:.6g}GHz"
    return f"{clock_hz / 1e6:.6g}MHz"


def parse_clock(text: str, where: str) -> float:
    """A clock such as ``168MHz`` in Hz; :class:`InputError` naming ``where`` unless it is a finite
    number with a unit, within [MIN_CLOCK_HZ, MAX_CLOCK_HZ]."""
    m = _CLOCK.match(text)
    unit = _UNITS.get(m.group(2).lower()) if m else None
    if m is None or unit is None:
        raise InputError(f"{where}: clock {text!r} must be a number and a unit (Hz, kHz, MHz, GHz), e.g. 168MHz")
    hz = float(m.group(1)) * unit
    if not (math.isfinite(hz) and MIN_CLOCK_HZ <= hz <= MAX_CLOCK_HZ):
        raise InputError(f"{where}: clock {text!r} is outside {format_clock(MIN_CLOCK_HZ)} to "
                         f"{format_clock(MAX_CLOCK_HZ)}")
    return hz


def _target_and_precision(name: str, where: str, default_fpu: bool) -> tuple[str, str | None]:
    """(target name, precision or None) of ``NAME[-float32|-float64]``, the target checked."""
    from ..target.table import get_target, load_targets

    precision = None
    for suffix in _PRECISIONS:
        if name.endswith("-" + suffix) and name not in load_targets():
            name, precision = name[: -len(suffix) - 1], suffix
    if not name:
        raise InputError(f"{where}: no target named (target:NAME@CLOCK, e.g. target:cortex-m4f@168MHz)")
    target = get_target(name, option=where)
    if not target.emulated:
        raise InputError(f"{where}: target {name} is a board, not emulated here: the loop needs an emulated core "
                         "(its results come in through `qpbench-husky target import`)")
    if precision is None and default_fpu:
        precision = target.fpu_precision
    return name, precision


def _split(body: str, where: str) -> tuple[str, str | None, str | None]:
    """(name part, clock text or None, cpi or None) of ``NAME[@CLOCK][:cpi=X]``."""
    body, _, cpi_part = body.partition(":")
    cpi = None
    if cpi_part:
        key, sep, cpi = cpi_part.partition("=")
        if key != "cpi" or not sep or cpi not in CPI_CHOICES:
            raise InputError(f"{where}: {cpi_part!r} is not cpi=low or cpi=high")
    name, at, clock = body.partition("@")
    if at and not clock:
        raise InputError(f"{where}: nothing after '@' (give the clock, e.g. @168MHz)")
    return name, (clock if at else None), cpi


def parse_target_latency(text: str, option: str = "--latency") -> TargetLatency:
    """The :class:`TargetLatency` of ``target:NAME[-PRECISION][@CLOCK][:cpi=low|high]`` (see the
    module docstring); :class:`InputError` naming ``option`` and the problem."""
    where = f"{option} {text}"
    if not str(text).startswith(TARGET_LATENCY_PREFIX):
        raise InputError(f"{where}: a target latency starts with {TARGET_LATENCY_PREFIX!r}")
    name_part, clock, cpi = _split(str(text)[len(TARGET_LATENCY_PREFIX):], where)
    name, precision = _target_and_precision(name_part, where, default_fpu=True)
    from ..target.table import get_target

    clock_hz = parse_clock(clock, where) if clock is not None else get_target(name).clock_hz
    assert precision is not None
    return TargetLatency(name, precision, clock_hz, cpi or "high")


def parse_target_option(text: str, option: str = "--target") -> tuple[str, str | None, float]:
    """``NAME[-PRECISION][@CLOCK]`` of ``pick --target``: (target, precision or None for both,
    clock Hz, the part's when omitted)."""
    where = f"{option} {text}"
    name_part, clock, cpi = _split(str(text).removeprefix(TARGET_LATENCY_PREFIX), where)
    if cpi is not None:
        raise InputError(f"{where}: the pick judges the high cycle estimate; drop ':cpi={cpi}'")
    name, precision = _target_and_precision(name_part, where, default_fpu=False)
    from ..target.table import get_target

    return name, precision, (parse_clock(clock, where) if clock is not None else get_target(name).clock_hz)


def is_target_latency(text: str) -> bool:
    """Whether a latency text names a target (``target:...``)."""
    return str(text).startswith(TARGET_LATENCY_PREFIX)
