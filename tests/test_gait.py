"""Trot schedule, Raibert placement and the Bezier swing curve."""

from __future__ import annotations

import numpy as np
import pytest

from qpbench_husky.controller.gait import TrotGait, bezier_control_points, bezier_swing_point, raibert_foot_target


def test_trot_pairs_are_diagonal_and_in_anti_phase():
    gait = TrotGait(period_s=0.3, duty=0.5, start_s=0.3)
    assert gait.in_stance(0.1).all()  # standing before the gait starts
    for t in np.arange(0.3, 1.2, 0.01):
        c = gait.in_stance(t)
        assert c[0] == c[3] and c[1] == c[2] and c[0] != c[1]
    # each leg stands for duty * period
    ts = np.arange(0.3, 0.6, 0.001)
    assert np.mean([gait.in_stance(t)[0] for t in ts]) == pytest.approx(0.5, abs=0.01)


def test_contact_schedule_rows_match_in_stance():
    gait = TrotGait()
    schedule = gait.contact_schedule(0.41, 5, 0.01)
    for k in range(5):
        np.testing.assert_array_equal(schedule[k], gait.in_stance(0.41 + 0.01 * k))


def test_bezier_swing_has_zero_end_velocities_and_the_requested_apex():
    start, end = np.array([0.0, 0.1, 0.02]), np.array([0.08, 0.09, 0.02])
    ctrl = bezier_control_points(start, end, 0.06)
    p0, v0 = bezier_swing_point(ctrl, 0.0)
    p1, v1 = bezier_swing_point(ctrl, 1.0)
    np.testing.assert_allclose(p0, start)
    np.testing.assert_allclose(p1, end)
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    np.testing.assert_allclose(v1, 0.0, atol=1e-12)
    mid, _ = bezier_swing_point(ctrl, 0.5)
    assert mid[2] == pytest.approx(0.02 + 0.06)
    # velocity is the derivative of position (finite difference)
    s, h = 0.3, 1e-6
    fd = (bezier_swing_point(ctrl, s + h)[0] - bezier_swing_point(ctrl, s - h)[0]) / (2 * h)
    np.testing.assert_allclose(bezier_swing_point(ctrl, s)[1], fd, rtol=1e-6)


def test_raibert_target_follows_the_formula():
    hip = np.array([0.2, 0.07, 0.02])
    v, v_des = np.array([0.3, -0.1, 0.0]), np.array([0.25, 0.0, 0.0])
    target = raibert_foot_target(hip, v, v_des, 0.15, 0.1)
    np.testing.assert_allclose(target[:2], hip[:2] + v[:2] * 0.075 + 0.1 * (v - v_des)[:2])
    assert target[2] == hip[2]
