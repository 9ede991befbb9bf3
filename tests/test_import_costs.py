"""What the replay and the report load: never the controller (nor its compiled kernels) nor pyplot,
and the replay harness not pandas either until it writes results; the worker protocol starts
children before qpsolvers is imported."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import qpsolvers

from qpbench_husky.bench.sources import load_source
from replay_support import write_npz_run


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
                         check=True, capture_output=True, text=True).stdout
    return set(json.loads(out.splitlines()[-1]))


def test_replay_and_report_commands_do_not_import_the_controller_numba_or_pyplot() -> None:
    loaded = _modules_after("import qpbench_husky.cli.replay, qpbench_husky.bench.replay, "
                            "qpbench_husky.cli.report, qpbench_husky.report.build")
    assert not {m for m in loaded if m.startswith(("qpbench_husky.controller", "numba", "matplotlib.pyplot"))}
    assert "pandas" not in _modules_after("import qpbench_husky.bench.replay")


def test_worker_protocol_imports_no_solver_stack() -> None:
    loaded = _modules_after("import qpbench_husky.bench.worker, qpbench_husky.execution")
    assert not {m for m in loaded if m.split(".")[0] in ("qpsolvers", "numpy", "scipy", "pandas")}


def test_reading_a_dataset_does_not_import_pandas(tmp_path) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    write_npz_run(tmp_path / "run", [qpsolvers.Problem(np.eye(3), rng.standard_normal(3), G=np.eye(3),
                                                       h=np.ones(3), lb=-np.ones(3), ub=np.ones(3))
                                     for _ in range(3)])
    subprocess.run([sys.executable, "-c", "from qpbench_husky.cli.main import main; main()", "import",
                    str(tmp_path / "run"), "--out", str(tmp_path / "ds")], check=True, capture_output=True)
    loaded = _modules_after(f"from qpbench_husky.bench.sources import load_source\n"
                            f"s = load_source({str(tmp_path / 'ds')!r})\nassert len(s.instances) == 3")
    assert "pandas" not in loaded
    source = load_source(tmp_path / "ds")  # and the data read that way is the data written
    assert np.array_equal(source.instances[2].problem.ub, np.ones(3))
