"""Point 1: the closed loop's home, explicit scenario registry, observers, one-way imports."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from qpbench_husky.closedloop import scenarios, scenarios_walking
from qpbench_husky.closedloop.runner import run_scenario
from qpbench_husky.closedloop.spec import RunOptions

PACKAGE = Path(__file__).resolve().parent.parent / "qpbench_husky"


def _loaded_after(code: str) -> set[str]:
    """Modules of this package (and pybullet) loaded in a fresh interpreter after ``code``."""
    probe = (f"{code}\nimport sys\nprint(' '.join(m for m in sys.modules "
             "if m.startswith('qpbench_husky') or m == 'pybullet'))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
    return set(out.stdout.split())


def test_the_controller_never_imports_pybullet() -> None:
    loaded = _loaded_after("import qpbench_husky.controller.walking, qpbench_husky.controller.stand, "
                           "qpbench_husky.controller.delay")
    assert "pybullet" not in loaded
    assert not any(m.startswith("qpbench_husky.sim") for m in loaded)
    for path in (PACKAGE / "controller").glob("*.py"):
        assert "sim.world" not in path.read_text(), path


def test_the_run_loop_imports_neither_log_nor_report() -> None:
    loaded = _loaded_after("import qpbench_husky.closedloop.runner, qpbench_husky.closedloop.scenarios")
    assert not any(m.startswith(("qpbench_husky.log", "qpbench_husky.report")) for m in loaded), loaded
    for module in ("runner.py", "stepping.py"):
        source = (PACKAGE / "closedloop" / module).read_text()
        assert "..log" not in source and "..report" not in source, module


MODULES = ("spec", "scenarios_walking", "scenarios", "stepping", "runner", "observers", "experiment", "results",
           "execute", "benchmark", "tables", "child")


def test_every_closedloop_module_imports_alone() -> None:
    """No import cycle: each module imports first in a fresh interpreter (all started at once)."""
    procs = {m: subprocess.Popen([sys.executable, "-c", f"import qpbench_husky.closedloop.{m}"],
                                 stderr=subprocess.PIPE, text=True) for m in MODULES}
    for module, proc in procs.items():
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 0, f"{module}: {err.strip().splitlines()[-1:]}"


def test_nothing_below_closedloop_imports_it() -> None:
    for layer in ("robot", "sim", "controller", "log", "execution", "bench"):
        for path in (PACKAGE / layer).rglob("*.py"):
            imports = [ln for ln in path.read_text().splitlines() if ln.strip().startswith(("import ", "from "))]
            assert not [ln for ln in imports if "closedloop" in ln], path


#: What the closed loop takes from the replay's package: its accuracy checks, settings profiles and results
#: store. Child processes, their protocol and the pools are the execution layer's (``qpbench_husky.execution``).
BENCH_MODULES_THE_CLOSED_LOOP_USES = frozenset({"profiles", "classify", "kkt", "reference", "results", "results_check"})


def test_the_closed_loop_takes_only_accuracy_and_results_from_the_replay() -> None:
    import ast

    taken = set()
    for path in (PACKAGE / "closedloop").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 2 and (node.module or "").startswith("bench"):
                module = (node.module or "").partition(".")[2]
                taken.update({module} if module else {alias.name for alias in node.names})
            elif isinstance(node, ast.ImportFrom | ast.Import):
                names = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                assert not [n for n in names if n.startswith("qpbench_husky.bench")], path  # relative imports only
    assert taken and taken <= BENCH_MODULES_THE_CLOSED_LOOP_USES, taken - BENCH_MODULES_THE_CLOSED_LOOP_USES


def test_the_registry_is_built_explicitly() -> None:
    assert set(scenarios.build_registry()) == {"stand", "trot", "beam", "push"}
    assert scenarios.build_registry() is not scenarios.SCENARIOS  # a fresh registry each call
    walking = scenarios_walking.walking_scenarios()
    assert [s.name for s in walking] == ["trot", "beam", "push"]
    # the walking module has no registry of its own to fill as a side effect
    assert not hasattr(scenarios_walking, "SCENARIOS") and not hasattr(scenarios_walking, "register_scenario")


class _Recorder:
    """An observer that counts the hook calls and sees the result."""

    def __init__(self) -> None:
        self.steps = 0
        self.result = "unset"

    def start(self, options, spec, world_config):  # noqa: ANN001, ANN201 - the RunObserver protocol
        def hook(problem, outcome, meta):  # noqa: ANN001, ANN202
            self.steps += 1
        return hook

    def before_loop(self) -> None:
        self.ready_at_steps = self.steps  # the loop has not started: no MPC step yet

    def finish(self, result) -> None:  # noqa: ANN001
        self.result = result


def test_observers_get_a_hook_per_mpc_step_and_the_result() -> None:
    rec = _Recorder()
    result = run_scenario(RunOptions("trot", duration_s=0.2), observers=[rec])
    assert rec.steps == 20 and rec.result is result and rec.ready_at_steps == 0


def test_a_qp_log_observer_writes_one_dataset(tmp_path: Path) -> None:
    from qpbench_husky.closedloop.observers import QPLogObserver
    from qpbench_husky.log.reader import open_dataset

    run_scenario(RunOptions("trot", duration_s=0.1), observers=[QPLogObserver(tmp_path / "log")])
    assert len(open_dataset(tmp_path / "log")) == 10
