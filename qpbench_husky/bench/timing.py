"""Timing of sub-millisecond calls: repeats policy, garbage collector off, timer resolution, overhead.

Every figure is in seconds, from ``time.perf_counter``. A measurement is: one warm-up call (discarded;
it pays for first-touch page faults and lazy imports), then repeated calls, each timed on its own,
until both ``min_repeats`` calls were made and their total reaches ``min_total_s`` (capped at
``max_repeats``). The garbage collector is off during the timed calls so that a collection triggered
by someone else's allocations is not charged to the solver. We keep the minimum (best case, the
solver's own cost) and the median (typical cost) of the repeats.

Layer: bench.
"""

from __future__ import annotations

import gc
import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

__all__ = ["RepeatPolicy", "Timing", "gc_disabled", "time_call", "timer_resolution_s",
           "harness_overhead_s"]

T = TypeVar("T")


@dataclass(frozen=True)
class RepeatPolicy:
    """How often to call a function under test.

    ``min_repeats`` timed calls at least, more while their total is below ``min_total_s`` seconds,
    never more than ``max_repeats``; ``warmup`` untimed calls first.
    """

    min_repeats: int = 5
    min_total_s: float = 2e-3
    max_repeats: int = 200
    warmup: int = 1

    def __post_init__(self) -> None:
        if self.min_repeats < 1 or self.max_repeats < self.min_repeats or self.warmup < 0:
            raise ValueError(f"bad repeat policy {self}")


@dataclass(frozen=True)
class Timing:
    """Per-call wall times of the timed repeats, seconds; ``records`` holds ``record(result)`` of each
    timed call (when a ``record`` function was given) and ``last`` the last call's return value."""

    times_s: tuple[float, ...]
    records: tuple[Any, ...]
    last: Any

    @property
    def min_s(self) -> float:
        """Fastest repeat, seconds."""
        return min(self.times_s)

    @property
    def median_s(self) -> float:
        """Median repeat, seconds."""
        return statistics.median(self.times_s)


@contextmanager
def gc_disabled() -> Iterator[None]:
    """Collect the young generations, then keep the garbage collector off inside the block (restored
    afterwards). Only generations 0 and 1: a full collection costs ~7 ms once numpy, scipy and the
    solvers are loaded, more than most of the solves it would precede (the worker freezes the
    long-lived objects at start-up instead, see ``gc.freeze``)."""
    was_enabled = gc.isenabled()
    gc.collect(1)
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def time_call(fn: Callable[[], T], policy: RepeatPolicy, record: Callable[[T], Any] | None = None) -> Timing:
    """Time ``fn()`` under ``policy``: warm-up calls, then timed calls until both ``min_repeats``
    were made and their total reaches ``min_total_s``, at most ``max_repeats``.

    Only the call sits between the two clock reads. Each result is dropped before the next call
    (``record`` may keep a small summary of it): keeping whole results alive would make every call
    allocate fresh, cache-cold memory, which costs a solver like PIQP ~5 % on these QPs.
    """
    for _ in range(policy.warmup):
        fn()
    times: list[float] = []
    records: list[Any] = []
    total = 0.0
    result: Any = None
    clock = time.perf_counter
    with gc_disabled():
        for i in range(policy.max_repeats):
            result = None  # free the previous answer first, as a plain loop would
            t0 = clock()
            result = fn()
            dt = clock() - t0
            times.append(dt)
            if record is not None:
                records.append(record(result))
            total += dt
            if i + 1 >= policy.min_repeats and total >= policy.min_total_s:
                break
    return Timing(tuple(times), tuple(records), result)


def timer_resolution_s(samples: int = 20000) -> dict[str, float]:
    """Resolution of ``time.perf_counter``: the declared one, and the smallest non-zero step and the
    median of back-to-back differences measured here (the latter is the cost of reading the clock)."""
    clock = time.perf_counter
    diffs = []
    for _ in range(samples):
        t0 = clock()
        t1 = clock()
        diffs.append(t1 - t0)
    nonzero = [d for d in diffs if d > 0.0]
    return {
        "declared_s": time.get_clock_info("perf_counter").resolution,
        "min_step_s": min(nonzero) if nonzero else float("nan"),
        "median_back_to_back_s": statistics.median(diffs),
    }


def _noop() -> None:
    return None


def harness_overhead_s(samples: int = 5000) -> float:
    """Median time :func:`time_call` reports for a function that does nothing, seconds: what the
    timing loop itself adds to every figure (two clock reads and one Python call)."""
    policy = RepeatPolicy(min_repeats=samples, min_total_s=0.0, max_repeats=samples, warmup=1)
    return time_call(_noop, policy).median_s
