"""Controller block: PD eq. (12), cascade force loop, saturation eq. (7), passive ankle eq. (8)."""

from __future__ import annotations

import numpy as np
import pytest
from hexapod_controllers import control_params, joint_torques

from tests.conftest import scenario


def _torques(scn, q, qd, qdes, qddes, jtf):
    cmd, tau = np.zeros_like(q), np.zeros_like(q)
    joint_torques(q, qd, qdes, qddes, jtf, control_params(scn), cmd, tau)
    return cmd, tau


def test_cascade_is_gc2_times_pd_minus_ground_torque_then_saturated():
    scn = scenario()
    q = np.array([[0.1, -0.5, 0.3], [0.0, 0.0, 0.0]])
    qd = np.array([[0.2, -0.1, 0.0], [0.0, 0.0, 0.0]])
    qdes = np.array([[0.11, -0.52, 0.31], [0.2, 0.0, 0.0]])
    qddes = np.array([[0.25, -0.1, 0.1], [0.0, 0.0, 0.0]])
    jtf = np.array([[-50.0, 20.0, 1.0], [0.0, 0.0, 0.0]])
    cmd, tau = _torques(scn, q, qd, qdes, qddes, jtf)
    kp, kd = np.array([8000, 500, 100.0]), np.array([60, 40, 2.5])
    pd = kp * (qdes[0] - q[0]) + kd * (qddes[0] - qd[0])
    np.testing.assert_allclose(cmd[0], 0.9 * (pd - jtf[0]))
    np.testing.assert_allclose(tau[0], cmd[0])  # below 400 Nm
    assert cmd[1, 0] == pytest.approx(0.9 * 8000 * 0.2)  # 1440 Nm demanded
    assert tau[1, 0] == 400.0  # eq. (7)


def test_plain_pd_mode_ignores_the_force_loop():
    scn = scenario("control.mode=pd")
    z = np.zeros((1, 3))
    cmd, tau = _torques(scn, z, z, np.array([[0.01, 0.0, 0.0]]), z, np.array([[1e3, 1e3, 1e3]]))
    np.testing.assert_allclose(cmd, [[80.0, 0.0, 0.0]])


def test_saturation_is_symmetric():
    scn = scenario("control.torque_max_Nm=50")
    z = np.zeros((1, 3))
    cmd, tau = _torques(scn, z, z, np.array([[-1.0, 1.0, 0.0]]), z, z)
    assert tau[0, 0] == -50.0 and tau[0, 1] == 50.0


def test_passive_ankle_is_the_spring_dashpot_of_eq8_unsaturated():
    scn = scenario("ankle.mode=passive", "ankle.stiffness_Nm_rad=1000",
                   "ankle.damping_Nms_rad=3", "control.torque_max_Nm=10")  # fmt: skip
    q = np.array([[0.0, 0.0, 0.1]])
    qd = np.array([[0.0, 0.0, -2.0]])
    qdes = np.array([[0.0, 0.0, 0.6]])
    z = np.zeros((1, 3))
    cmd, tau = _torques(scn, q, qd, qdes, z, np.array([[0.0, 0.0, 77.0]]))
    assert tau[0, 2] == pytest.approx(1000 * 0.5 + 3 * 2.0)  # no force loop, no limit


def test_passive_ankle_with_a_fixed_rest_angle_ignores_the_plan():
    scn = scenario("ankle.mode=passive", "ankle.stiffness_Nm_rad=1000",
                   "ankle.damping_Nms_rad=3", "ankle.spring_rest_rad=0.25")  # fmt: skip
    q = np.array([[0.0, 0.0, 0.1]])
    qd = np.array([[0.0, 0.0, -2.0]])
    plan = np.array([[0.0, 0.0, 0.6]])  # planned angle and rate: not what the spring sees
    cmd, tau = _torques(scn, q, qd, plan, plan, np.zeros((1, 3)))
    assert tau[0, 2] == pytest.approx(1000 * (0.25 - 0.1) + 3 * 2.0)
