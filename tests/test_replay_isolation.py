"""Worker processes contain segfaults and hangs, restart, and run with threads pinned to one."""

from __future__ import annotations

import time

import numpy as np
import pytest

from qpbench_husky.bench.plan import CampaignConfig
from qpbench_husky.bench.protocol import SolveReply, SolveRequest
from qpbench_husky.bench.replay import replay
from qpbench_husky.bench.timing import RepeatPolicy
from qpbench_husky.bench.worker import SolverWorker
from qpbench_husky.errors import InputError
from qpbench_husky.execution import WorkerFailure
from replay_support import box_qp, env_with_fakes, fake, write_npz_run


@pytest.fixture(autouse=True)
def _fakes_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PYTHONPATH", env_with_fakes()["PYTHONPATH"])


def _request(solver: str, timing: bool = False, initvals: np.ndarray | None = None) -> SolveRequest:
    problem, _, _ = box_qp(np.array([0.5, 2.0, -1.0]))
    return SolveRequest(solver=solver, profile="default", path="qpsolvers", problem=problem, initvals=initvals,
                        kwargs={}, timing=timing, policy=RepeatPolicy(min_repeats=5, min_total_s=0.0))


def test_segfault_becomes_crashed_and_the_worker_restarts() -> None:
    with SolverWorker(timeout_s=2.0) as worker:
        before = worker.solve(_request("quadprog"))
        assert isinstance(before, SolveReply) and before.found
        crash = worker.solve(_request(fake("segfault")))
        assert isinstance(crash, WorkerFailure)
        assert crash.outcome == "crashed" and "SIGSEGV" in crash.error
        after = worker.solve(_request("quadprog", timing=True))
        assert isinstance(after, SolveReply) and after.found
        assert after.worker_pid != before.worker_pid  # a fresh child
        np.testing.assert_allclose(after.answer.x, [0.5, 1.0, -1.0], atol=1e-12)
        assert len(after.times_s) == 5


def test_hang_becomes_timeout_after_the_timeout() -> None:
    with SolverWorker(timeout_s=0.5) as worker:
        worker.solve(_request("quadprog"))  # start-up is not charged to the timeout
        t0 = time.monotonic()
        hang = worker.solve(_request(fake("hang")))
        elapsed = time.monotonic() - t0
        assert isinstance(hang, WorkerFailure) and hang.outcome == "timeout"
        assert elapsed >= 0.5  # not cut short; the upper bound is only liveness (timing under load varies)
        assert elapsed < 30.0
        after = worker.solve(_request("daqp"))
        assert isinstance(after, SolveReply) and after.found


def test_python_exception_is_recorded_and_the_worker_survives() -> None:
    with SolverWorker(timeout_s=2.0) as worker:
        first = worker.solve(_request("quadprog"))
        err = worker.solve(_request(fake("raises")))
        assert isinstance(err, SolveReply) and err.found is False
        assert err.exception == "ValueError: matrix G is not positive definite"
        again = worker.solve(_request("quadprog"))
        assert isinstance(again, SolveReply) and again.worker_pid == first.worker_pid


def test_solver_printing_to_stdout_does_not_corrupt_the_protocol() -> None:
    # HiGHS prints a banner from C code on its first call.
    with SolverWorker(timeout_s=5.0) as worker:
        reply = worker.solve(_request("highs", timing=True))
        assert isinstance(reply, SolveReply) and reply.found
        np.testing.assert_allclose(reply.answer.x, [0.5, 1.0, -1.0], atol=1e-6)


def test_worker_threads_are_pinned_to_one(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OMP_NUM_THREADS", "4")  # the child must override what the parent has
    with SolverWorker(timeout_s=5.0) as worker:
        reply = worker.solve(_request(fake("thread_probe")))
    assert isinstance(reply, SolveReply)
    assert reply.answer.status == "1,1"


def test_warm_start_reaches_the_solver_only_when_given() -> None:
    with SolverWorker(timeout_s=2.0) as worker:
        cold = worker.solve(_request(fake("echo_initvals")))
        warm = worker.solve(_request(fake("echo_initvals"), initvals=np.array([0.25, 0.5, 0.75])))
    assert cold.answer.status == "none"
    assert warm.answer.status == "0.25,0.5,0.75"
    np.testing.assert_array_equal(cold.answer.x, warm.answer.x)


def test_qpsolvers_build_solve_split_is_reported() -> None:
    with SolverWorker(timeout_s=2.0) as worker:
        reply = worker.solve(_request("osqp", timing=True))
    assert isinstance(reply, SolveReply)
    assert reply.build_time_s is not None and reply.solve_time_s is not None
    assert reply.build_time_s > 0 and reply.solve_time_s > 0
    # The split is timed inside each timed call (build + solve <= that call's time), so the sum of its
    # medians is at most the slowest call, whatever the load: a split taken from other calls, or
    # from the evaluated call, need not be. The ratio of overhead to solve is measured by
    # scripts/bench_harness_overhead.py, not here.
    assert reply.build_time_s + reply.solve_time_s <= max(reply.times_s)


@pytest.mark.parametrize(("solver", "message"), [
    ("no_such_module:solve", "cannot import module 'no_such_module'"),
    (fake("no_such_function"), "has no function 'no_such_function'"),
    ("nosuch", "unknown solver 'nosuch'"),
])
def test_bad_solver_name_is_refused_without_killing_the_worker(solver: str, message: str) -> None:
    with SolverWorker(timeout_s=2.0) as worker:
        first = worker.solve(_request("quadprog"))
        bad = worker.solve(_request(solver))
        assert isinstance(bad, SolveReply) and bad.found is False and message in (bad.exception or "")
        again = worker.solve(_request("quadprog"))
        assert isinstance(again, SolveReply) and again.worker_pid == first.worker_pid and worker.restarts == 0


def test_replay_refuses_a_bad_test_solver_before_any_cell(tmp_path) -> None:
    from qpbench_husky.bench.plan import CampaignConfig
    from qpbench_husky.bench.replay import replay
    from qpbench_husky.errors import InputError
    from replay_support import write_npz_run

    run = write_npz_run(tmp_path / "box", [box_qp(np.array([0.5, 2.0, -1.0]))[0]])
    with pytest.raises(InputError, match="cannot import module 'no_such_module'"):
        replay([run], CampaignConfig(solvers=("quadprog", "no_such_module:solve"), timing=False),
               tmp_path / "r.parquet")
    assert not (tmp_path / "r.parquet").exists()


@pytest.mark.parametrize(("changes", "message"), [
    ({"modes": ("lukewarm",)}, "unknown mode 'lukewarm'"),
    ({"paths": ("cuda",)}, "unknown path 'cuda'"),
])
def test_replay_refuses_unknown_modes_and_paths(tmp_path, changes: dict, message: str) -> None:
    run = write_npz_run(tmp_path / "box", [box_qp(np.array([0.5, 2.0, -1.0]))[0]])
    with pytest.raises(InputError, match=message):
        replay([run], CampaignConfig(solvers=("quadprog",), timing=False, **changes), tmp_path / "r.parquet")


def test_child_keeps_one_instance_and_gives_each_cell_its_own_copy() -> None:
    """The worker sends an instance's data once; the child answers later cells of it on fresh copies
    (a solver that wrote into its input cannot touch the next one) and refuses a key it never got."""
    import dataclasses

    import numpy as np
    import qpsolvers

    from qpbench_husky.bench.protocol import SolveReply, SolveRequest
    from qpbench_husky.bench.timing import RepeatPolicy
    from qpbench_husky.bench.worker_child import _InstanceCache

    problem = qpsolvers.Problem(np.eye(2), np.ones(2), G=np.ones((1, 2)), h=np.ones(1))
    first = SolveRequest(solver="quadprog", profile="default", path="qpsolvers", problem=problem, initvals=None,
                         kwargs={}, timing=False, policy=RepeatPolicy(), meta={"k": 1}, instance_key="ds|i0")
    cache = _InstanceCache()
    a = cache.resolve(first)
    assert isinstance(a, SolveRequest) and a.problem is not problem and a.meta == {"k": 1}
    a.problem.P[0, 0] = 99.0
    b = cache.resolve(dataclasses.replace(first, problem=None, meta=None))
    assert isinstance(b, SolveRequest) and b.problem.P[0, 0] == 1.0 and b.meta == {"k": 1}
    refused = cache.resolve(dataclasses.replace(first, problem=None, instance_key="ds|i1"))
    assert isinstance(refused, SolveReply) and "was not sent" in (refused.exception or "")
