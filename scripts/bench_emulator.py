#!/usr/bin/env python3
"""Where an emulated QP's time goes: QEMU's own speed, our counting plugin's cost, ``-icount``'s,
and the session's host work, on the QPs of one closed-loop walk.

1. Logs a beam walk (``--duration``, default 10 s, DAQP in the loop: every MPC QP) into ``--work``
   unless it is there, and writes its QPs as a frames file for DAQP's Cortex-M4F float32 image
   (``qpbench-husky target export``).
2. Runs the firmware on that file straight from QEMU (no host in between: semihosting file I/O,
   as ``target emulate`` does) with no plugin, with our plugin and, with ``--baseline-rev REV``, with
   the plugin of that git revision (built from ``git show``), each with and without ``-icount``,
   alternating, ``--repeats`` times; prints the median CPU seconds (user + sys of QEMU) and the
   solver instructions per CPU second.
3. Runs the same QPs through an ``EmulatorSession`` (FIFOs, one call per QP: encode, emulation,
   reply), icount off as the loop runs it, and times a session's boot.

    .venv/bin/python scripts/bench_emulator.py [--repeats 3] [--baseline-rev bb12df6~1]
"""

from __future__ import annotations

from qpbench_husky.threads import pin_threads_env

pin_threads_env()  # before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _qemu_cpu_s(cmd: list[str]) -> float:
    """CPU seconds (user + sys) of one QEMU run."""
    before = os.times()
    subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    after = os.times()
    return (after.children_user - before.children_user) + (after.children_system - before.children_system)


def _baseline_plugin(rev: str, out: Path) -> Path:
    """The counting plugin of git revision ``rev``, built here."""
    src = out / "qpt_counter.c"
    for name in ("qpt_counter.c", "qpt_plugin_api.h"):
        text = subprocess.run(["git", "show", f"{rev}:qpbench_husky/target/plugin/{name}"], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout
        (out / name).write_text(text)
    lib = out / "libbaseline.so"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", f"-I{out}", str(src), "-o", str(lib)], check=True)
    return lib


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("/tmp/qpbench-bench-emulator"))
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--baseline-rev", default=None, help="Also time the plugin of this git revision.")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    from qpbench_husky.bench.sources import load_source
    from qpbench_husky.bench.warmstart import layout_from_meta
    from qpbench_husky.target.build import built_image, plugin_library
    from qpbench_husky.target.session import EmulatorSession
    from qpbench_husky.target.table import get_target
    from qpbench_husky.target.toolchain import tool_path

    args.work.mkdir(parents=True, exist_ok=True)
    log = args.work / f"beam-{args.duration:g}s"
    exe = str(Path(sys.executable).with_name("qpbench-husky"))
    if not (log / "_manifest.json").exists():
        subprocess.run([exe, "simulate", "beam", "--duration", str(args.duration), "--solver", "daqp", "--log", str(log),
                        "--no-progress"], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    frames = args.work / "daqp-m4f-float32.bin"
    subprocess.run([exe, "target", "export", str(log), "--target", "cortex-m4f", "--solver", "daqp", "--precision",
                    "float32", "--out", str(frames)], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    target = get_target("cortex-m4f")
    image = built_image("daqp", target, "float32")
    meta = image.meta
    insts = load_source(log, None).instances
    base = [tool_path(target.qemu or ""), "-M", target.machine or "", "-cpu", target.cpu or "", "-display", "none",
            "-monitor", "none", "-serial", "null", "-nodefaults", "-semihosting-config",
            f"enable=on,target=native,arg=image,arg={frames},arg={args.work / 'emulated.log'}", "-kernel", str(image.elf)]
    sink = args.work / "plugin.out"
    plugins = {"none": None, "ours": plugin_library()}
    with tempfile.TemporaryDirectory() as tmp:
        if args.baseline_rev:
            plugins[f"plugin of {args.baseline_rev}"] = _baseline_plugin(args.baseline_rev, Path(tmp))
        times: dict[str, list[float]] = {}
        for _ in range(args.repeats):
            for name, lib in plugins.items():
                for icount in (False, True):
                    cmd = list(base)
                    if lib is not None:
                        sink.write_bytes(b"")
                        cmd += ["-plugin", f"{lib},begin={meta['mark_begin']:#x},end={meta['mark_end']:#x},"
                                           f"phase={meta['mark_phase']:#x},isa=thumb,out={sink}"]
                    if icount:
                        cmd += ["-icount", "shift=0,align=off"]
                    times.setdefault(f"{name}, icount {'on' if icount else 'off'}", []).append(_qemu_cpu_s(cmd))
    with EmulatorSession(image, target, icount=False) as session:
        t0 = time.perf_counter()
        session.start()
        boot_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        replies = [session.solve(i.problem, layout_from_meta(i.meta)) for i in insts]
        session_s = time.perf_counter() - t0
    instructions = sum(r.instructions or 0 for r in replies)
    medians = {k: statistics.median(v) for k, v in times.items()}
    print(f"{len(insts)} QPs of a {args.duration:g} s beam walk, DAQP on the Cortex-M4F (float32): "
          f"{instructions:.3g} solver instructions ({instructions / len(insts):,.0f} per QP)")
    for key, cpu in medians.items():
        print(f"  QEMU from the frames file, {key:32s}: {cpu:6.2f} CPU s, {instructions / cpu:.3g} solver instructions "
              f"per CPU s ({cpu / medians['none, icount off']:.2f}x QEMU alone)")
    print(f"  session (FIFOs, host encode and parse, icount off): {session_s:.2f} s wall, "
          f"{session_s / len(insts) * 1e3:.2f} ms per QP; boot {boot_s:.2f} s")
    if args.json is not None:
        args.json.write_text(json.dumps({"qps": len(insts), "instructions": instructions, "cpu_s": medians,
                                         "session_s": session_s, "boot_s": boot_s}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
