#!/usr/bin/env python3
"""Mutation testing of the modules whose mistakes would change a published verdict (not part of
``make test``; the scores are in docs/MUTATION.md).

For each module: the repository's tracked files are copied into a temporary directory (the work tree
is never touched), a ``[tool.mutmut]`` section naming the module and the tests that cover it is
added to the copy's pyproject.toml, and ``mutmut run`` (PyPI ``mutmut``, the ``mutation`` extra)
mutates the module and runs those tests against every mutant, one at a time under ``nice -n 10``
(the machine's two cores are shared). Printed per module: mutants killed / total and the score;
``--survivors`` prints each surviving mutant's diff. ``--json-out reports/mutation.json`` writes the
counts as the record docs/MUTATION.md publishes (modules not run keep their earlier entry; each entry
says when it was measured and the load before it).

    pip install -e '.[mutation]'
    python scripts/mutation.py                 # every module below
    python scripts/mutation.py pick delay      # some of them
    python scripts/mutation.py delay --survivors
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Target:
    """A file to mutate, the tests that cover it, and (optionally) the functions to mutate in it
    (mutmut mutant-name globs; all functions when empty)."""

    path: str
    tests: tuple[str, ...]
    functions: tuple[str, ...] = ()


_LATENCY_TESTS = ("tests/test_closedloop_latency.py", "tests/test_delay.py")
#: The exact-step tests: every answer's first step, for recorded and measured latencies (a few
#: seconds per mutant instead of the whole latency file's half minute).
_LATENCY_FAST = tuple(f"tests/test_closedloop_latency.py::test_{name}" for name in (
    "each_answer_first_acts_at_its_tick_plus_its_latency", "measured_latencies_act_at_the_step_their_latency_gives",
    "input_delay_rules", "without_latency_each_answer_acts_at_its_own_tick",
    "a_run_of_missed_deadlines_uses_up_the_plan_then_the_weight_share",
    "a_failed_solve_falls_back_at_its_tick_and_is_counted", "the_joint_law_is_timed_as_leg_control",
    "a_delayed_answer_refreshes_the_leg_plan_when_it_lands")) + (
    "tests/test_bit_identical.py::test_beam_walk_bit_identical",)  # the leg plan's schedule, to the bit

TARGETS: dict[str, Target] = {
    "classify": Target("qpbench_husky/bench/classify.py", ("tests/test_classify.py",)),
    "kkt": Target("qpbench_husky/bench/kkt.py", ("tests/test_kkt.py",)),
    "delay": Target("qpbench_husky/controller/delay.py", _LATENCY_TESTS),
    # Where the closed loop applies the delay: the controller's step and re-plan.
    "walking-delay": Target("qpbench_husky/controller/walking.py", _LATENCY_FAST,
                            ("*WalkingController*compute__mutmut_*", "*WalkingController*_hand_over__mutmut_*",
                             "*WalkingController*_accept_plan__mutmut_*")),
    "pick": Target("qpbench_husky/report/pick.py", ("tests/test_pick.py",)),
    "results": Target("qpbench_husky/bench/results.py", ("tests/test_replay_results.py",
                                                          "tests/test_reliability_store.py")),
}


def _tracked_files() -> list[str]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    return [p for p in out.decode().split("\0") if p]


def _copy_tree(dest: Path) -> None:
    for rel in _tracked_files():
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def _config(target: Target) -> str:
    def toml_list(values: tuple[str, ...] | list[str]) -> str:
        return "[" + ", ".join(json.dumps(v) for v in values) + "]"

    return f"""

[tool.mutmut]
source_paths = ["qpbench_husky"]
only_mutate = {toml_list([target.path])}
pytest_add_cli_args_test_selection = {toml_list(target.tests)}
pytest_add_cli_args = ["-p", "no:cacheprovider", "-p", "no:randomly"]
"""


def run_target(name: str, target: Target, survivors: bool, keep: Path | None) -> dict[str, object]:
    """Mutate one target in a fresh copy of the tree; its counts (and survivors' names)."""
    work = Path(tempfile.mkdtemp(prefix=f"qpbench-mutation-{name}-")) if keep is None else keep / name
    work.mkdir(parents=True, exist_ok=True)
    _copy_tree(work)
    with open(work / "pyproject.toml", "a") as fh:
        fh.write(_config(target))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    mutmut = [sys.executable, "-m", "mutmut"]
    t0 = time.perf_counter()
    run = subprocess.run(["nice", "-n", "10", *mutmut, "run", "--max-children", "1", *target.functions],
                         cwd=work, env=env, capture_output=True, text=True)
    wall_s = time.perf_counter() - t0
    if run.returncode != 0:
        raise SystemExit(f"mutation: mutmut run failed for {name} (exit {run.returncode}):\n{run.stderr[-2000:]}")
    subprocess.run([*mutmut, "export-cicd-stats"], cwd=work, env=env, capture_output=True, check=True)
    stats = json.loads((work / "mutants" / "mutmut-cicd-stats.json").read_text())
    listing = subprocess.run([*mutmut, "results", "--all", "true"], cwd=work, env=env, capture_output=True,
                             text=True).stdout
    states = dict(re.findall(r"^\s*(\S+): (.+?)\s*$", listing, flags=re.M))
    if target.functions:  # counts of the selected functions only
        import fnmatch

        states = {k: v for k, v in states.items() if any(fnmatch.fnmatch(k, f) for f in target.functions)}
        stats = {"killed": sum(v == "killed" for v in states.values()),
                 "survived": sum(v == "survived" for v in states.values()), "total": len(states),
                 "no_tests": sum(v == "no tests" for v in states.values()),
                 "timeout": sum(v == "timeout" for v in states.values())}
    surviving = sorted(k for k, v in states.items() if v == "survived")
    killed = int(stats["killed"]) + int(stats.get("timeout", 0))
    total = int(stats["total"]) - int(stats.get("skipped", 0))
    result = {"module": name, "path": target.path, "tests": list(target.tests), "functions": list(target.functions),
              "killed": killed, "total": total, "survived": len(surviving), "no_tests": int(stats.get("no_tests", 0)),
              "score": killed / total if total else None, "wall_s": round(wall_s, 1), "survivors": surviving}
    print(f"{name:14s} {target.path:42s} killed {killed:4d} / {total:4d} = "
          f"{100.0 * killed / total if total else float('nan'):5.1f} %  ({wall_s:.0f} s)", flush=True)
    if survivors:
        for mutant in surviving:
            diff = subprocess.run([*mutmut, "show", mutant], cwd=work, env=env, capture_output=True, text=True)
            print(diff.stdout, flush=True)
    if keep is None:
        shutil.rmtree(work, ignore_errors=True)
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", help=f"of {', '.join(TARGETS)} (default: all)")
    parser.add_argument("--survivors", action="store_true", help="print the diff of every surviving mutant")
    parser.add_argument("--keep", type=Path, help="work in DIR/<module> and keep it (mutmut browse there)")
    parser.add_argument("--json-out", type=Path, help="write the counts per module to this JSON file")
    args = parser.parse_args()
    unknown = [m for m in args.modules if m not in TARGETS]
    if unknown:
        print(f"mutation: error: unknown module {unknown[0]!r} (known: {', '.join(TARGETS)})", file=sys.stderr)
        return 2
    if shutil.which("nice") is None:
        print("mutation: error: needs nice(1)", file=sys.stderr)
        return 2
    try:
        import mutmut  # noqa: F401
    except ImportError:
        print("mutation: error: mutmut is not installed (pip install -e '.[mutation]')", file=sys.stderr)
        return 2
    from qpbench_husky.envinfo import load_average, write_record

    load_before = load_average()
    results = []
    for module in args.modules or list(TARGETS):
        load = load_average()
        results.append({**run_target(module, TARGETS[module], args.survivors, args.keep),
                        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "load_before": load})
    if args.json_out:  # a record docs/MUTATION.md publishes (command, load, commit)
        # Modules not run now keep their earlier entry (each entry says when it was measured).
        done = {r["module"] for r in results}
        earlier = []
        if args.json_out.exists():
            earlier = [r for r in json.loads(args.json_out.read_text()).get("result", []) if r["module"] not in done]
        order = list(TARGETS)
        merged = sorted(earlier + results, key=lambda r: order.index(r["module"]) if r["module"] in order else 99)
        write_record(args.json_out, merged, sys.argv, load_before)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
