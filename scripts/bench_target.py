#!/usr/bin/env python3
"""The target replay's wall time, QEMU's emulation rate here, and the per-build facts table.

1. Logs the demo's 300 QPs (the 1.5 s beam walk and the 1.5 s walk with a 15 N push, quadprog in
   the loop, as ``runners/demo.toml``) into ``--work`` unless they are there (``--datasets``
   replaces them, e.g. the shipped ``problems/beam-dense``).
2. Builds every image first (cached; the build time is printed apart), then times one replay
   (``qpbench_husky.bench.replay``, the same harness, KKT check and |du0| as any replay) of those
   QPs for ``--solvers`` (daqp, osqp, qoco) on ``--targets`` (cortex-m7, cortex-m4f), float64 and
   float32: the figure the issue's 2 min target is about.
3. Prints QEMU's instructions per second (instructions counted / the emulator's wall time per QP,
   summed over the QPs of each build) and the facts per build (``qpbench_husky.target.facts``):
   instructions per QP (median, p99, max), time at the part's clock (high estimate), footprint,
   allocation after setup, double-precision code of float32 builds, |du0|.
4. The emulator session's host work per QP and the cost of ``-icount``: on the first 20 QPs, for
   DAQP and OSQP on the Cortex-M4F in float32, the median time to encode a QP, to parse a reply
   line, and of a whole ``EmulatorSession.solve`` call with icount on and off (instructions per
   second of the call in each).
5. Where the replay's time goes: cell time (the session calls) and instructions per build; and the
   floor: the replay's instructions over the emulator's own rate on one core (QOCO's Cortex-M4F
   float64 build, the largest share, on its first QPs, one session at a time, with ``-icount`` as
   the replay runs it and without) times the workers.

Exit status 0 when the replay took at most ``--budget-s`` (default 120 s), 1 otherwise.

Example::

    .venv/bin/python scripts/bench_target.py --workers 2 [--json]
"""

from __future__ import annotations

from qpbench_husky.threads import pin_threads_env

pin_threads_env()  # before numpy is imported

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
#: The demo's two logged walks (runners/demo.toml): (scenario, folder, extra options).
DEMO_WALKS = (("beam", "beam-dense", ()), ("push", "push-dense", ("--push-force", "15")))


def _demo_logs(work: Path) -> list[Path]:
    out = []
    for scenario, name, extra in DEMO_WALKS:
        log = work / name
        if not (log / "_manifest.json").exists():
            subprocess.run([str(Path(sys.executable).with_name("qpbench-husky")), "simulate", scenario, "--duration", "1.5",
                            "--log", str(log), "--no-progress", *extra], check=True, cwd=ROOT,
                           stdout=subprocess.DEVNULL)
        out.append(log)
    return out


def _session_overhead(dataset: Path) -> list[dict[str, float | str]]:
    import statistics

    from qpbench_husky.bench.sources import load_source
    from qpbench_husky.bench.warmstart import layout_from_meta
    from qpbench_husky.target.build import built_image
    from qpbench_husky.target.frames import parse_line
    from qpbench_husky.target.session import EmulatorSession
    from qpbench_husky.target.table import get_target

    target = get_target("cortex-m4f")
    insts = load_source(dataset, 20).instances
    out = []
    for solver in ("daqp", "osqp"):
        image = built_image(solver, target, "float32", "dense", 5)
        row: dict[str, float | str] = {"solver": solver}
        for icount in (True, False):
            transcript = Path(tempfile.mkdtemp(prefix="qpbench-bench-target-")) / "transcript.log"
            encode, call, insns = [], [], []
            with EmulatorSession(image, target, icount=icount, transcript=transcript) as session:
                session.start()
                for inst in insts:
                    layout = layout_from_meta(inst.meta)
                    t0 = time.perf_counter()
                    session.encode(inst.problem, layout)
                    encode.append(time.perf_counter() - t0)
                    reply = session.solve(inst.problem, layout)
                    call.append(reply.host_s)
                    insns.append(reply.instructions or 0)
            lines = [ln for ln in transcript.read_text().splitlines() if ln.startswith("QPT1 r")]
            shutil.rmtree(transcript.parent)
            t0 = time.perf_counter()
            for line in lines:
                parse_line(line, 4)
            key = "icount" if icount else "no_icount"
            row.update({"encode_s": statistics.median(encode), "parse_s": (time.perf_counter() - t0) / len(lines),
                        f"call_{key}_s": statistics.median(call), f"ips_{key}": sum(insns) / sum(call)})
        out.append(row)
    return out


def _emulator_rate(dataset: Path, n: int = 4) -> dict[str, float]:
    """Instructions per second of one session alone (QOCO, Cortex-M4F, float64), icount on and off."""
    from qpbench_husky.bench.sources import load_source
    from qpbench_husky.bench.warmstart import layout_from_meta
    from qpbench_husky.codegen.runtime import c_tolerances
    from qpbench_husky.target.build import built_image
    from qpbench_husky.target.session import EmulatorSession
    from qpbench_husky.target.table import get_target

    target = get_target("cortex-m4f")
    image = built_image("qoco", target, "float64")
    insts = load_source(dataset, n).instances
    out = {}
    for icount in (True, False):
        with EmulatorSession(image, target, icount=icount, settings=c_tolerances("qoco", "float64", "default")) as s:
            s.start()
            t0 = time.perf_counter()
            ins = sum(s.solve(i.problem, layout_from_meta(i.meta)).instructions or 0 for i in insts)
            out["icount" if icount else "no_icount"] = ins / (time.perf_counter() - t0)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", nargs="*", type=Path, default=None, help="Instead of the demo's logs.")
    parser.add_argument("--work", type=Path, default=Path("/tmp/qpbench-bench-target"), help="Logs and results.")
    parser.add_argument("--solvers", default="daqp,osqp,qoco")
    parser.add_argument("--targets", default="cortex-m7,cortex-m4f")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--limit", type=int, default=None)
    parser.add_argument("--budget-s", type=float, default=120.0)
    parser.add_argument("--json", action="store_true",
                        help="Print the figures as one JSON document on stdout (the text goes to stderr).")
    args = parser.parse_args()
    if not args.json:
        document, replay_s = _run(args)
        return 0 if replay_s <= args.budget_s else 1
    with contextlib.redirect_stdout(sys.stderr):
        document, replay_s = _run(args)
    print(json.dumps(document, indent=1))
    return 0 if replay_s <= args.budget_s else 1


def _run(args: argparse.Namespace) -> tuple[dict, float]:
    """Steps 1-5 of the module docstring, printed; the figures as a JSON-ready dict and the replay's wall time."""

    from qpbench_husky.bench.plan import CampaignConfig
    from qpbench_husky.bench.replay import replay
    from qpbench_husky.bench.results import read_results
    from qpbench_husky.bench.sources import load_source
    from qpbench_husky.target.build import built_image
    from qpbench_husky.target.facts import target_facts
    from qpbench_husky.target.table import get_target

    args.work.mkdir(parents=True, exist_ok=True)
    datasets = args.datasets or _demo_logs(args.work)
    solvers = tuple(args.solvers.split(","))
    paths = tuple(f"target:{t}{suffix}" for t in args.targets.split(",") for suffix in ("", "-float32"))
    n_qps = sum(len(load_source(d, args.limit).instances) for d in datasets)

    t0 = time.monotonic()
    for t in args.targets.split(","):
        for solver in solvers:
            for precision in ("float64", "float32"):
                built_image(solver, get_target(t), precision, "dense", 5)
    build_s = time.monotonic() - t0

    out = args.work / "target.parquet"
    for stale in [out, *out.parent.glob(out.name + ".parts")]:
        if stale.is_dir():
            for p in stale.iterdir():
                p.unlink()
            stale.rmdir()
        elif stale.exists():
            stale.unlink()
    config = CampaignConfig(solvers=solvers, paths=paths, timing=False, timeout_s=10.0)
    t0 = time.monotonic()
    replay(datasets, config, out, n_workers=args.workers, limit=args.limit, progress=True)
    replay_s = time.monotonic() - t0
    df = read_results(out)[0]
    rows = df[df["path"].str.startswith("target:")]
    emulated_s = float(rows["first_call_s"].sum())
    instructions = float(rows["target_instructions"].sum())
    facts = target_facts(df)

    print(f"{n_qps} QPs x {len(solvers)} solvers x {len(paths)} target builds = {len(rows)} rows; "
          f"images built in {build_s:.1f} s (cached after the first run)")
    print(f"replay wall time {replay_s:.1f} s with {args.workers} workers (budget {args.budget_s:.0f} s); "
          f"outcomes {rows['outcome'].value_counts().to_dict()}")
    print(f"QEMU here: {instructions / emulated_s:.3g} instructions per second of the cells' host time "
          f"({instructions:.3g} instructions in {emulated_s:.1f} s, host overhead per QP included)")
    for r in facts.itertuples():
        print(f"  {r.solver:5s} {r.target:10s} {r.precision}  insns median {r.instructions_median:>12,.0f}  "
              f"p99 {r.instructions_p99:>12,.0f}  max {r.instructions_max:>12,.0f}  "
              f"time p99 (high) {r.time_high_p99_s * 1e3:8.2f} ms  code {r.code_bytes:>6} B  "
              f"static {r.static_ram_bytes:>7} B  heap {r.heap_peak_bytes:>7} B  stack {r.stack_peak_bytes:>5} B  "
              f"alloc {r.allocates_after_setup}  double {r.double_routines}  solved {r.solved_fraction:.3f}  "
              f"|du0| median {r.du0_median_n:.2g} max {r.du0_max_n:.2g} N")
    per_build = rows.groupby(["solver", "path"]).agg(cell_s=("first_call_s", "sum"),
                                                     instructions=("target_instructions", "sum"))
    per_build = per_build.sort_values("cell_s", ascending=False)
    print("cell time per build (s, summed over the workers) and instructions:")
    for (solver, path), r in per_build.iterrows():
        print(f"  {solver:5s} {path:26s} {r.cell_s:8.1f} s  {r.instructions:.3g} instructions")
    rate = _emulator_rate(datasets[0])
    floor_s = instructions / (args.workers * rate["icount"])
    soft = per_build[per_build.index.get_level_values("path") == "target:cortex-m4f"]
    print(f"the Cortex-M4F float64 builds (doubles in software): {soft.cell_s.sum() / per_build.cell_s.sum():.0%} of "
          f"the cell time, {soft.instructions.sum() / instructions:.0%} of the instructions")
    print(f"emulator alone on one core (QOCO, Cortex-M4F, float64): {rate['icount']:.3g} instructions/s with -icount "
          f"(as the replay runs it), {rate['no_icount']:.3g} without; floor of this replay on {args.workers} workers: "
          f"{floor_s:.0f} s ({instructions / (args.workers * rate['no_icount']):.0f} s without -icount)")
    overhead = _session_overhead(datasets[0])
    for o in overhead:
        print(f"  session {o['solver']}: encode {o['encode_s'] * 1e6:.0f} us, parse {o['parse_s'] * 1e6:.0f} us, "
              f"solve call {o['call_icount_s'] * 1e3:.1f} ms with icount ({o['ips_icount']:.3g} instr/s), "
              f"{o['call_no_icount_s'] * 1e3:.1f} ms without ({o['ips_no_icount']:.3g} instr/s)")
    document = {"n_qps": n_qps, "rows": len(rows), "build_s": build_s, "replay_s": replay_s, "budget_s": args.budget_s,
                "workers": args.workers, "session": overhead, "emulator_rate": rate, "floor_s": floor_s,
                "per_build": json.loads(per_build.reset_index().to_json(orient="records")),
                "instructions_per_s": instructions / emulated_s,
                "facts": json.loads(facts.to_json(orient="records", double_precision=15))}
    return document, replay_s


if __name__ == "__main__":
    sys.exit(main())
