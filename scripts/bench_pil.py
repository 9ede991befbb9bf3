#!/usr/bin/env python3
"""Processor in the loop against the plain run: the same 10 s beam walk with the desktop solver, then
with its C build solving every MPC QP on the emulated core, side by side in one run.

Each repeat runs, in this process and alternating, the plain walk (``--solver`` through qpsolvers,
latency off) and the processor-in-the-loop walk (``--latency``, default
``target:cortex-m4f@168MHz``: the Cortex-M4F float32 build at 168 MHz, high cycle estimate), both
without the per-step reference solve (it costs both the same and would hide the ratio). Wall time
of a run = :func:`qpbench_husky.closedloop.experiment.run_config`'s (world and controller set-up,
the emulator's boot, the stepping loop). Printed: per repeat both times and the ratio; the median
ratio; where the processor-in-the-loop run's time goes (the emulator session's calls: encoding,
emulation, reply; the rest of the loop); the emulator's instructions per second.

Issue 19's target: median ratio <= ``--max-ratio`` (3). Exit status 0 when it holds, 1 otherwise.

    .venv/bin/python scripts/bench_pil.py [--repeats 3] [--solver daqp] [--latency target:cortex-m7@480MHz]
"""

from __future__ import annotations

from qpbench_husky.threads import pin_threads_env

pin_threads_env()  # before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402


def _plain(config):  # noqa: ANN001, ANN202
    from qpbench_husky.closedloop.experiment import run_config

    return run_config(config)


def _pil(config):  # noqa: ANN001, ANN202
    """The processor-in-the-loop run, with the processor's own tally of its session calls."""
    from qpbench_husky.closedloop import experiment
    from qpbench_husky.closedloop.processor import ProcessorInLoop

    seen: dict = {}
    original = ProcessorInLoop.__exit__

    def keep(self, *exc):  # noqa: ANN001, ANN202 - note the processor's tallies before it closes
        seen.update(host_s=self.host_s, instructions=sum(self.instructions), qps=len(self.latencies_s))
        return original(self, *exc)

    ProcessorInLoop.__exit__ = keep  # type: ignore[method-assign]
    try:
        t0 = time.perf_counter()
        row = experiment.run_config(config)
        wall = time.perf_counter() - t0
    finally:
        ProcessorInLoop.__exit__ = original  # type: ignore[method-assign]
    return row, wall, seen


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver", default="daqp")
    parser.add_argument("--latency", default="target:cortex-m4f@168MHz")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--max-ratio", type=float, default=3.0)
    parser.add_argument("--json", action="store_true", help="Print one JSON object.")
    args = parser.parse_args()

    from qpbench_husky.closedloop.experiment import RunConfig
    from qpbench_husky.closedloop.target_latency import parse_target_latency

    latency = parse_target_latency(args.latency).text
    plain = RunConfig(solver=args.solver, scenario="beam", duration_s=args.duration, reference=False)
    pil = replace(plain, latency=latency)
    plain.check()
    pil.check()
    _plain(plain)  # warm-up: imports, compiled kernels, the image built (cached)
    _pil(replace(pil, duration_s=0.5))
    repeats = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        row_plain = _plain(plain)
        t_plain = time.perf_counter() - t0
        row_pil, t_pil, seen = _pil(pil)
        repeats.append({"plain_s": t_plain, "pil_s": t_pil, "ratio": t_pil / t_plain,
                        "session_s": seen["host_s"], "rest_s": t_pil - seen["host_s"], "qps": seen["qps"],
                        "instructions": seen["instructions"], "plain_survived": row_plain["survived"],
                        "pil_survived": row_pil["survived"], "deadline_misses": row_pil["deadline_misses"]})
    ratio = statistics.median(r["ratio"] for r in repeats)
    out = {"solver": args.solver, "latency": latency, "duration_s": args.duration, "repeats": repeats,
           "median_ratio": ratio, "max_ratio": args.max_ratio, "ok": ratio <= args.max_ratio}
    if args.json:
        print(json.dumps(out))
    else:
        for r in repeats:
            print(f"plain {r['plain_s']:.2f} s, processor in the loop {r['pil_s']:.2f} s (ratio {r['ratio']:.2f}): "
                  f"session calls {r['session_s']:.2f} s for {r['qps']} QPs ({r['session_s'] / max(r['qps'], 1) * 1e3:.2f} "
                  f"ms each, {r['instructions'] / max(r['session_s'], 1e-9):.3g} solver instructions/s), rest "
                  f"{r['rest_s']:.2f} s; survived {r['plain_survived']} / {r['pil_survived']}, "
                  f"{r['deadline_misses']} deadline misses")
        print(f"median ratio {ratio:.2f} (target <= {args.max_ratio:g}): {'met' if out['ok'] else 'NOT met'}")
    return 0 if out["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
