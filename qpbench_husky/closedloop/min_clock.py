"""The lowest clock at which the beam walk survives with the solver's C build on the emulated core
(experiment ``min_clock``): a number a hardware engineer can read, where the desktop's
``max_slowdown`` would need a guessed multiplier.

Layer: closedloop. Each trial is a processor-in-the-loop run (:mod:`.processor`) of the
configuration at one clock; the instruction counts do not depend on the clock, the latencies
(cycles / clock) do, and with them the walk. From the configuration's own clock the search steps by
factors of :data:`BRACKET_FACTOR` (down while the robot survives, up while it falls, within
:data:`~.target_latency.MIN_CLOCK_HZ` and :data:`~.target_latency.MAX_CLOCK_HZ`), then bisects
geometrically until the bracket is within :data:`CLOCK_RESOLUTION`. ``min_clock_hz`` is the lowest
clock survived; the row's run columns are that trial's.

Measured only where the latency acted: a trial the robot survives with every answer past its
deadline (the walk did not need the solver in time) ends the search with ``min_clock_hz`` null and
``error`` "not measurable: ..."; a configuration that falls even at the highest clock has
``min_clock_hz`` null and says so.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from .results import not_measurable_error
from .target_latency import MAX_CLOCK_HZ, MIN_CLOCK_HZ, format_clock, parse_clock, parse_target_latency

__all__ = ["min_clock_row", "bisect_geometric", "CLOCK_RESOLUTION", "BRACKET_FACTOR"]

#: The search stops when hi / lo <= this (5 %).
CLOCK_RESOLUTION = 1.05
#: Steps of the bracketing phase (x4 clock).
BRACKET_FACTOR = 4.0


def min_clock_row(config: Any, simulate: Callable[..., tuple[Any, Any]], metrics_row: Callable[[Any, Any], dict],
                  every_deadline_missed: Callable[[Any], bool]) -> dict[str, Any]:
    """The row of a ``min_clock`` configuration (a :class:`~.experiment.RunConfig` with a target
    latency), see the module docstring. ``simulate(config, reference, latency=TEXT)``,
    ``metrics_row(result, metrics)`` and ``every_deadline_missed(result)`` are the closed-loop
    experiment's (:mod:`.experiment`, which calls this)."""
    spec = parse_target_latency(config.latency)

    def rounded(clock_hz: float) -> float:  # the clock a trial's latency text names (6 digits)
        return parse_clock(format_clock(clock_hz), "min clock")

    def trial(clock_hz: float) -> tuple[bool, Any, Any]:
        result, metrics = simulate(config, False, latency=spec.at_clock(clock_hz).text)
        return bool(result.summary["survived"]), result, metrics

    def unmeasurable(clock_hz: float, res: Any, met: Any) -> dict[str, Any]:
        return {**metrics_row(res, met), "min_clock_hz": None,
                "error": not_measurable_error(f"at {format_clock(clock_hz)}", config.period_ms)}

    def row(best: tuple[Any, Any], clock_hz: float | None, note: str | None = None) -> dict[str, Any]:
        out = {**metrics_row(*best), "min_clock_hz": clock_hz}
        if note:
            out["error"] = note
        return out

    clock = spec.clock_hz
    ok, res, met = trial(clock)
    if ok and every_deadline_missed(res):
        return unmeasurable(clock, res, met)
    if ok:  # survives: step down until it falls
        hi, best = clock, (res, met)
        while True:
            if hi <= MIN_CLOCK_HZ:
                return row(best, hi, f"survives at the lowest clock tried, {format_clock(MIN_CLOCK_HZ)}")
            lo = rounded(max(MIN_CLOCK_HZ, hi / BRACKET_FACTOR))
            ok, res, met = trial(lo)
            if ok and every_deadline_missed(res):
                return unmeasurable(lo, res, met)
            if not ok:
                break
            hi, best = lo, (res, met)
    else:  # falls: step up until it survives
        lo, first = clock, (res, met)
        while True:
            if lo >= MAX_CLOCK_HZ:
                return row(first, None, f"falls at every clock tried, up to {format_clock(MAX_CLOCK_HZ)}")
            hi = rounded(min(MAX_CLOCK_HZ, lo * BRACKET_FACTOR))
            ok, res, met = trial(hi)
            if ok:
                if every_deadline_missed(res):
                    return unmeasurable(hi, res, met)
                best = (res, met)
                break
            lo = hi
    hi, best, lost = bisect_geometric(hi, lo, CLOCK_RESOLUTION, trial, best, every_deadline_missed, rounded)
    return unmeasurable(*lost) if lost else row(best, hi)


def bisect_geometric(good: float, bad: float, resolution: float, trial: Callable[[float], tuple[bool, Any, Any]],
                     best: tuple[Any, Any], every_deadline_missed: Callable[[Any], bool],
                     rounded: Callable[[float], float] = float) -> tuple[float, tuple[Any, Any], tuple[Any, ...] | None]:
    """Narrow the bracket between a value the robot survives (``good``) and one it does not (``bad``,
    either side of it) geometrically until their ratio is within ``resolution``; ``trial(value) ->
    (survived, result, metrics)``. Returns (the last good value, its (result, metrics), None), or
    (..., (value, result, metrics)) of a trial survived with every answer late (not measurable)."""
    while max(good, bad) / min(good, bad) > resolution:
        mid = rounded(math.sqrt(good * bad))
        if mid in (good, bad):
            break
        ok, res, met = trial(mid)
        if ok and every_deadline_missed(res):
            return good, best, (mid, res, met)
        if ok:
            good, best = mid, (res, met)
        else:
            bad = mid
    return good, best, None
