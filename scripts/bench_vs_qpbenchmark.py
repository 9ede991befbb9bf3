#!/usr/bin/env python3
"""Issue 12: import + replay + report of the 30 LIPMWALK problems against qpbenchmark's own run.

Both sides work on the same problems (``../shared/foreign/mpc_qpbenchmark/LIPMWALK*.npz``), the
same six solvers and the four profiles, in this session, alternating which side goes first:

* ours, three commands: ``qpbench-husky import DIR --out DS``, ``qpbench-husky replay DS --settings
  all`` (timing on: >= 5 repeats per cell, reference solution per instance, our KKT check of every
  answer), ``qpbench-husky report``;
* ours, one command: ``qpbench-husky replay DIR --settings all --report REPORT`` (the replay reads the
  .npz folder with the import command's loader, validating every problem as ``import`` does, and
  writes the same report at its end: the same work in one process);
* qpbenchmark: ``qpbenchmark SET.py run`` (its single-shot timing, one call per cell; it writes
  its report at the end), on a test-set file this script writes (it loads the same .npz files and
  keeps the same six solvers).

Each side is a fresh subprocess, so interpreter and import start-up is paid by both. The figure is
the median over rounds of (our wall time / qpbenchmark's wall time), with its spread, for each of
our two ways; target <= 0.5. It also prints a floor: the solver calls the timing rules require (timed
repeats and evaluated first calls, from the results) plus a bare interpreter importing qpsolvers,
over qpbenchmark's run, and what the target leaves for every other cost. Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/bench_vs_qpbenchmark.py \
        [--rounds 3] [--foreign DIR] [--json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported, here and in every subprocess

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

DEFAULT_FOREIGN = Path(__file__).resolve().parents[2] / "shared" / "foreign" / "mpc_qpbenchmark"
SOLVERS = ("quadprog", "daqp", "piqp", "proxqp", "osqp", "clarabel")
TARGET_RATIO = 0.5
#: Our side: what the qpbench-husky executable runs.
_OURS = [sys.executable, "-c", "from qpbench_husky.cli.main import console_main; console_main()"]

#: A qpbenchmark test set over a folder of .npz problems (written into the temporary directory).
_TEST_SET = '''"""The LIPMWALK problems as a qpbenchmark test set (written by bench_vs_qpbenchmark.py)."""
from pathlib import Path

import qpsolvers
from qpbenchmark.problem import Problem
from qpbenchmark.test_set import TestSet

PROBLEM_DIR = Path({problem_dir!r})
SOLVERS = {solvers!r}


class LipmWalk(TestSet):
    """Same problems, same six solvers as the qpbench-husky side."""

    @property
    def description(self) -> str:
        return "LIPMWALK problems of mpc_qpbenchmark"

    @property
    def title(self) -> str:
        return "LIPMWALK"

    @property
    def sparse_only(self) -> bool:
        return False

    def __init__(self):
        super().__init__()
        self.solvers = set(SOLVERS) & set(self.solvers)

    def __iter__(self):
        for path in sorted(PROBLEM_DIR.glob("LIPMWALK*.npz")):
            p = qpsolvers.Problem.load(str(path))
            yield Problem(p.P, p.q, p.G, p.h, p.A, p.b, p.lb, p.ub, name=path.stem)
'''


def _run(cmd: list[str], cwd: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def ours_s(foreign: Path, work: Path) -> dict[str, float]:
    """Wall times of import, replay (4 profiles, timing, reference, KKT) and report, seconds."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    exe = _OURS
    return {
        "import": _run([*exe, "import", str(foreign), "--out", str(work / "ds")], work),
        "replay": _run([*exe, "replay", str(work / "ds"), "--solvers", ",".join(SOLVERS), "--settings", "all",
                        "--out", str(work / "results.parquet"), "--no-progress"], work),
        "report": _run([*exe, "report", str(work / "results.parquet"), "--out", str(work / "report")], work),
    }


def ours_one_command_s(foreign: Path, work: Path) -> tuple[float, dict[str, float]]:
    """Wall time of ``replay DIR --report`` (the same work as :func:`ours_s`, one process), seconds,
    and where it went, from the results' own clocks: ``startup`` (process start to the first row),
    ``cells`` (first to last row: the timing worker's busy span), ``after`` (last row to exit:
    compaction, summary, the report), and within ``cells`` the solver calls' own time
    (``timed_calls``: median x repeats of every measured cell; ``first_calls``: the evaluated calls;
    ``measured_cells`` and their ``repeats_median``)."""
    from qpbench_husky.bench.results import read_results

    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    exe = _OURS
    started = time.time()
    wall = _run([*exe, "replay", str(foreign), "--solvers", ",".join(SOLVERS), "--settings", "all",
                 "--out", str(work / "results.parquet"), "--report", str(work / "report"), "--no-progress"], work)
    df, _ = read_results(work / "results.parquet")
    measured = df[df["timing_shared_with"].isna() & df["timing_shared_mode"].isna()]
    first, last = float(df["finished_unix_s"].min()), float(df["finished_unix_s"].max())
    return wall, {"startup": first - started, "cells": last - first, "after": started + wall - last,
                  "timed_calls": float((measured["runtime_median_s"] * measured["repeats"]).sum()),
                  "first_calls": float(measured["first_call_s"].sum()),
                  "measured_cells": float(len(measured)), "repeats_median": float(measured["repeats"].median())}


def _one(walls: list[float], splits: list[dict[str, float]], foreign: Path, work: Path) -> None:
    wall, split = ours_one_command_s(foreign, work)
    walls.append(wall)
    splits.append(split)


def theirs_s(foreign: Path, work: Path) -> float:
    """Wall time of qpbenchmark's ``run`` (all settings, fresh results, report written), seconds."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    test_set = work / "lipm_walk.py"
    test_set.write_text(_TEST_SET.format(problem_dir=str(foreign), solvers=list(SOLVERS)))
    exe = [str(Path(sys.executable).parent / "qpbenchmark")]
    results = ["--results-path", str(work / "results.csv")]
    # ``run`` writes its report at the end (``--author`` answers the question it would ask).
    return _run([*exe, *results, str(test_set), "run", "--author", "qpbench-husky"], work)


def bare_start_s() -> float:
    """Wall time of a bare interpreter importing qpsolvers (every solver) and exiting, seconds: what any
    Python harness pays before its first solve, ours and qpbenchmark alike."""
    return _run([sys.executable, "-c", "import qpsolvers"], Path.cwd())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--foreign", type=Path, default=DEFAULT_FOREIGN)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if not sorted(args.foreign.glob("LIPMWALK*.npz")):
        print(f"bench_vs_qpbenchmark: error: {args.foreign}: no LIPMWALK*.npz problems", file=sys.stderr)
        return 2
    steps: list[dict[str, float]] = []
    one: list[float] = []
    one_split: list[dict[str, float]] = []
    theirs: list[float] = []
    bare: list[float] = []
    with tempfile.TemporaryDirectory(prefix="qpbench-vs-qpb-") as tmp:
        for r in range(args.rounds):
            # Alternate which side goes first, so a load change on this shared machine hits both.
            ours_first = r % 2 == 0
            if ours_first:
                steps.append(ours_s(args.foreign, Path(tmp) / "ours"))
                _one(one, one_split, args.foreign, Path(tmp) / "ours-one")
            theirs.append(theirs_s(args.foreign, Path(tmp) / "theirs"))
            bare.append(bare_start_s())
            if not ours_first:
                _one(one, one_split, args.foreign, Path(tmp) / "ours-one")
                steps.append(ours_s(args.foreign, Path(tmp) / "ours"))
    ours = [sum(s.values()) for s in steps]
    out: dict[str, Any] = {"rounds": args.rounds, "solvers": list(SOLVERS), "ours_s": ours, "ours_steps_s": steps,
                           "ours_one_command_s": one, "ours_one_command_split_s": one_split,
                           "qpbenchmark_s": theirs, "target": TARGET_RATIO}
    # The timing worker's busy span alone, over qpbenchmark's whole run.
    out["cells_over_qpbenchmark"] = statistics.median(p["cells"] / t for p, t in zip(one_split, theirs))
    # A lower bound of any run under the timing rules: the solver calls they require (the timed
    # repeats and the evaluated first calls, as measured) plus a bare interpreter's import of the
    # solvers; every other cost (hand-offs, references, KKT checks, results, report) comes on top.
    floors = [p["timed_calls"] + p["first_calls"] + b for p, b in zip(one_split, bare)]
    out["bare_start_s"] = bare
    out["floor_over_qpbenchmark"] = statistics.median(f / t for f, t in zip(floors, theirs))
    out["budget_left_s"] = statistics.median(TARGET_RATIO * t - f for f, t in zip(floors, theirs))
    for name, values in (("three_commands", ours), ("one_command", one)):
        ratios = [o / t for o, t in zip(values, theirs)]
        out[name] = {"ratio_median": statistics.median(ratios), "ratio_min": min(ratios), "ratio_max": max(ratios)}
    out["ok"] = min(out["three_commands"]["ratio_median"], out["one_command"]["ratio_median"]) <= TARGET_RATIO
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for name, label in (("three_commands", "import + replay + report"), ("one_command", "replay DIR --report")):
            r = out[name]
            print(f"ours ({label}) / qpbenchmark (run with report): median {r['ratio_median']:.3f} "
                  f"(min {r['ratio_min']:.3f}, max {r['ratio_max']:.3f}) over {args.rounds} rounds; "
                  f"target <= {TARGET_RATIO}")
        print(f"  ours, three commands {', '.join(f'{v:.2f}' for v in ours)} s; one command "
              f"{', '.join(f'{v:.2f}' for v in one)} s; qpbenchmark {', '.join(f'{v:.2f}' for v in theirs)} s")
        for name in ("import", "replay", "report"):
            print(f"  ours, {name}: {', '.join(f'{s[name]:.2f}' for s in steps)} s")
        for name in ("startup", "cells", "after", "timed_calls", "first_calls"):
            print(f"  ours, one command, {name}: {', '.join(f'{p[name]:.2f}' for p in one_split)} s")
        cells = ", ".join(f"{p['measured_cells']:.0f}" for p in one_split)
        repeats = ", ".join(f"{p['repeats_median']:.0f}" for p in one_split)
        print(f"  ours, one command: {cells} measured cells, median repeats {repeats}")
        print(f"  the cells alone (first to last result row) / qpbenchmark: median "
              f"{out['cells_over_qpbenchmark']:.3f}")
        print(f"  bare interpreter importing qpsolvers: {', '.join(f'{b:.2f}' for b in bare)} s")
        print(f"  floor (required solver calls + bare import) / qpbenchmark: median "
              f"{out['floor_over_qpbenchmark']:.3f}; the target leaves {out['budget_left_s']:.2f} s for every "
              "other cost (cell hand-offs, references, KKT checks, results, the report)")
    return 0 if out["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
