"""Controller block: PD eq. (12), cascade force loop, saturation eq. (7), passive ankle eq. (8)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hexapod_controllers import control_params, paper_control, saturate
from hexapod_controllers.cascade import sensor_decay, sensor_ramp_weight
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import scenario


def _torques(scn, q, qd, qdes, qddes, jtf):
    """tau_C = a - g jtf of the law the kernel runs (at h = 0: q_ref = q_des), then eq. (7)
    as the kernel applies it."""
    cp = control_params(scn)
    cmd, tau = np.zeros_like(q), np.zeros_like(q)
    out = np.zeros(6)
    for i in range(q.shape[0]):
        for j in range(3):
            x = np.array([0.0, 0.0, q[i, j], qd[i, j], qdes[i, j], qddes[i, j], 0.0, 1.0])
            paper_control(i, j, x, cp, out)
            a, g, limited = out[0], out[1], out[5] > 0.5
            cmd[i, j] = a - g * jtf[i, j]
            tau[i, j] = saturate(cmd[i, j], limited, cp[7])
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
    scn = scenario("control.law=pd")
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


@given(st.floats(1e-7, 1e-3), st.floats(1e-7, 1e-3), st.floats(1e-5, 1e-1))
def test_sensor_step_is_exact_whatever_the_split(h1, h2, tau):
    """exp(-h1/T) exp(-h2/T) = exp(-(h1+h2)/T): two steps equal one of their sum, so the
    sensor's response to a held force does not depend on the step sizes."""
    assert sensor_decay(h1, tau) * sensor_decay(h2, tau) == pytest.approx(
        sensor_decay(h1 + h2, tau), rel=1e-12
    )
    assert sensor_decay(h1, 0.0) == 0.0  # the ideal sensor


@pytest.mark.parametrize("tau", [0.0, 1e-3])
def test_the_kernel_filters_the_applied_foot_forces(tau):
    """One log row per step (1e-4 s steps logged at 10 kHz): the sensed heel/toe forces of
    each row are the filter's exact response to the applied force ramping linearly from the
    previous row's to this row's: alpha F_s + (1 - alpha - w) F_0 + w F."""
    from hexapod.sim import simulate

    res = simulate(scenario("simulation.duration_s=0.6", "simulation.dt_s=1e-4",
                            "simulation.stepping=fixed", "output.rate_hz=10000",
                            "output.scene_rate_hz=100",
                            f"control.force_sensor.time_constant_s={tau}"))  # fmt: skip
    alpha, w = sensor_decay(1e-4, tau), sensor_ramp_weight(1e-4, tau)
    pushing = 0
    for leg in range(1, 7):
        for part in ("heel.fx", "heel.fz", "toe.fx", "toe.fz"):
            f, fs = res[f"L{leg}.{part}_N"], res[f"L{leg}.{part}_sensed_N"]
            expected = alpha * fs[:-1] + (1 - alpha - w) * f[:-1] + w * f[1:]
            np.testing.assert_allclose(fs[1:], expected, rtol=1e-12, atol=1e-9)
            pushing += int((f > 0).sum())
    assert pushing > 1000  # the feet carried the robot


@given(st.floats(1e-8, 1e-2), st.floats(1e-5, 1e-1))
def test_ramp_weight_is_the_exact_response_to_a_ramp(h, tau):
    """w of a unit ramp 0 -> 1 over h from rest: y(h) = 1 - (tau / h)(1 - exp(-h / tau)),
    computed without cancellation (series for small h / tau); between 0 and 1 - alpha."""
    x = h / tau
    w = sensor_ramp_weight(h, tau)
    exact = (
        1.0 - (1.0 - math.exp(-x)) / x if x > 1e-2 else x / 2 - x**2 / 6 + x**3 / 24 - x**4 / 120
    )
    assert w == pytest.approx(exact, rel=1e-9, abs=1e-300)
    assert 0.0 < w < 1.0 - sensor_decay(h, tau)
    assert sensor_ramp_weight(h, 0.0) == 1.0  # the ideal sensor follows the force at once
