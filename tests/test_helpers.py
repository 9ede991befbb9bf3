"""One of each helper: attitude from a quaternion, text tables, environment capture."""

from __future__ import annotations

import json

import numpy as np
import pybullet
import pytest

from qpbench_husky.envinfo import environment_metadata
from qpbench_husky.sim.attitude import roll_pitch_yaw_rad
from qpbench_husky.sim.world import RobotState
from qpbench_husky.tables import text_table
from qpbench_husky.threads import THREAD_ENV_VARS


def test_roll_pitch_yaw_matches_pybullet_and_robot_state_uses_it() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        expected = pybullet.getEulerFromQuaternion(quat)
        np.testing.assert_allclose(roll_pitch_yaw_rad(quat), expected, atol=1e-9)
        state = RobotState(0.0, np.zeros(3), quat, np.zeros(3), np.zeros(3), np.zeros(12), np.zeros(12),
                           np.zeros(4, bool))
        np.testing.assert_allclose(state.rpy_rad, expected, atol=1e-9)


def test_text_table_aligns_plain_and_markdown() -> None:
    rows = [{"solver": "quadprog", "us": "1.5"}, {"solver": "osqp", "us": "12.25"}]
    assert text_table(rows, align_right=["us"]).splitlines() == [
        "solver       us", "quadprog    1.5", "osqp      12.25"]
    markdown = text_table(rows, style="markdown").splitlines()
    assert markdown[0].split("|")[1:3] == [" solver   ", "    us "] and len(markdown) == 4
    assert text_table([]) == ""


def test_environment_records_every_thread_variable_and_the_pools(monkeypatch: pytest.MonkeyPatch) -> None:
    for var in THREAD_ENV_VARS:
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
    meta = json.loads(json.dumps(environment_metadata()))  # JSON-serialisable
    assert meta["threads"] == {var: ("1" if var == "OPENBLAS_NUM_THREADS" else None) for var in THREAD_ENV_VARS}
    assert meta["threadpools"], "numpy's BLAS is loaded, so threadpoolctl must list it"
    assert all({"internal_api", "num_threads"} <= set(pool) for pool in meta["threadpools"])
