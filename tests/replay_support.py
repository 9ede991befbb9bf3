"""Shared helpers of the replay-harness tests (problems with known solutions, datasets, CLI runs)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import qpsolvers

__all__ = ["TESTS_DIR", "FOREIGN_DIR", "requires_foreign", "fake", "env_with_fakes", "box_qp", "write_npz_run", "write_dataset",
           "run_cli"]

TESTS_DIR = Path(__file__).resolve().parent
#: Foreign test data (never copied into the repository): ``../shared/foreign`` beside the repository.
FOREIGN_DIR = TESTS_DIR.parent.parent / "shared" / "foreign" / "mpc_qpbenchmark"
#: Skips a test that needs the foreign data, saying where it was looked for.
requires_foreign = pytest.mark.skipif(
    not FOREIGN_DIR.is_dir(), reason=f"foreign test data absent: {FOREIGN_DIR} (../shared/foreign beside the repository)")


def fake(name: str) -> str:
    """Solver name of a test solver in replay_fake_solvers."""
    return f"replay_fake_solvers:{name}"


def env_with_fakes() -> dict[str, str]:
    """Environment in which worker processes can import replay_fake_solvers."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(TESTS_DIR), env.get("PYTHONPATH")) if p)
    return env


def box_qp(c: np.ndarray, upper: float = 1.0) -> tuple[qpsolvers.Problem, np.ndarray, np.ndarray]:
    """min 1/2 |x - c|^2 s.t. x <= upper: solution x* = min(c, upper), multipliers z* = max(c - upper, 0)."""
    n = c.size
    problem = qpsolvers.Problem(np.eye(n), -np.asarray(c, float), np.eye(n), np.full(n, float(upper)))
    return problem, np.minimum(c, upper), np.maximum(c - upper, 0.0)


def write_npz_run(directory: Path, problems: list[qpsolvers.Problem], stem: str = "STEP") -> Path:
    """Save problems as <stem><k>.npz (a foreign-style run, step k)."""
    directory.mkdir(parents=True, exist_ok=True)
    for k, problem in enumerate(problems):
        problem.save(str(directory / f"{stem}{k}"))
    return directory


def write_dataset(directory: Path, n_steps: int, formulation: str = "dense", seed: int = 0) -> Path:
    """A dataset of MPC-shaped random QPs written by the instance logger (one run, steps 0..n-1)."""
    from qpbench_husky.log.synthetic import mpc_shaped_problem, mpc_step_meta, solved_outcome
    from qpbench_husky.log.writer import InstanceLogger

    rng = np.random.default_rng(seed)
    with InstanceLogger(directory, {"seed": seed}, fsync=False) as logger:
        for k in range(n_steps):
            problem = mpc_shaped_problem(rng, formulation)
            logger(problem, solved_outcome(problem, rng), mpc_step_meta(rng, k, run_id="r1", formulation=formulation))
    return directory


def run_cli(*args: str, timeout_s: float = 240.0) -> subprocess.CompletedProcess[str]:
    """Run ``qpbench-husky ARGS`` in a subprocess (with the fake solvers importable)."""
    code = "from qpbench_husky.cli.main import console_main; console_main()"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env_with_fakes(),
                          timeout=timeout_s, cwd=TESTS_DIR.parent)


def replay_logged_beam(out: Path, solvers: tuple[str, ...], limit: int = 3) -> object:
    """The first ``limit`` instances of both shipped beam datasets through the replay harness (default and
    mid-accuracy profiles, cold and warm, qpsolvers and native paths, two timed repeats); the results
    with a ``ds`` column naming the dataset."""
    from qpbench_husky.bench.plan import CampaignConfig
    from qpbench_husky.bench.replay import replay
    from qpbench_husky.bench.results import read_results
    from qpbench_husky.bench.timing import RepeatPolicy

    problems = TESTS_DIR.parent / "problems"
    config = CampaignConfig(solvers=solvers, profiles=("default", "mid_accuracy"), modes=("cold", "warm"),
                            paths=("qpsolvers", "native"), policy=RepeatPolicy(min_repeats=2, min_total_s=0.0,
                                                                              max_repeats=2), timeout_s=5.0)
    replay([problems / "beam-dense", problems / "beam-sparse"], config, out, limit=limit)
    df, _ = read_results(out)
    return df.assign(ds=df["dataset"].map(lambda d: Path(d).name))
