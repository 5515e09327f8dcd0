"""Planner block: gait tables, timing, cycloid, inverse kinematics, Jacobian, reach."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod.planner import PLAN_FIELDS, MotionPlan, PlanError, gait_phases, support_intervals
from hexapod.planner.gaits import GAITS
from hexapod.planner.kinematics import forward, inverse, jacobian, joint_rates
from hexapod.plant.model import hip_layout
from tests.conftest import scenario

L1, L2, L3 = 0.5, 0.5, 0.1
F = PLAN_FIELDS.index


def test_hexapod_phase_tables_match_model_notes():
    table = {
        "equal_phase_half_cycle": (0, 5 / 6, 4 / 6),
        "backward_equal_phase_half_cycle": (0, 1 / 6, 2 / 6),
        "equal_phase_full_cycle": (0, 2 / 3, 1 / 3),
        "backward_equal_phase_full_cycle": (0, 1 / 3, 2 / 3),
        "wave": (0, 0.75, 0.5),  # beta = 0.75: F(beta), F(2 beta)
        "backward_wave": (0, 0.25, 0.5),
    }
    for gait, left in table.items():
        phi = gait_phases(gait, 0.75, 6)
        np.testing.assert_allclose(phi[0::2], left, atol=1e-12, err_msg=gait)
        np.testing.assert_allclose(phi[1::2], np.mod(np.array(left) + 0.5, 1.0), atol=1e-12)


def test_equal_phase_gaits_space_all_placements_one_sixth_apart():
    for gait in ("equal_phase_half_cycle", "equal_phase_full_cycle",
                 "backward_equal_phase_half_cycle", "backward_equal_phase_full_cycle"):  # fmt: skip
        phi = np.sort(gait_phases(gait, 0.5, 6))
        np.testing.assert_allclose(np.diff(np.r_[phi, phi[0] + 1]), 1 / 6, atol=1e-12)


def test_wave_at_half_duty_is_the_tripod():
    phi = gait_phases("wave", 0.5, 6)
    assert phi[[0, 3, 4]].tolist() == [0.0, 0.0, 0.0]
    assert phi[[1, 2, 5]].tolist() == [0.5, 0.5, 0.5]


@settings(max_examples=200, deadline=None)
@given(
    gait=st.sampled_from(GAITS),
    beta=st.floats(0.05, 0.95),
    pairs=st.integers(2, 8),
)
def test_gait_phase_properties(gait, beta, pairs):
    phi = gait_phases(gait, beta, 2 * pairs)
    assert phi.shape == (2 * pairs,)
    assert np.all((phi >= 0) & (phi < 1)) and phi[0] == 0.0
    gap = np.mod(phi[1::2] - phi[0::2], 1.0)  # right legs half a cycle from the left
    np.testing.assert_allclose(gap, 0.5, atol=1e-9)


def test_unknown_gait_is_refused():
    with pytest.raises(ValueError, match="unknown gait"):
        gait_phases("gallop", 0.5, 6)


def test_support_intervals_follow_the_duty_factor():
    iv = support_intervals(0.25, 2.0, 0.6, 6.0)
    starts = [a for a, _ in iv]
    assert starts == pytest.approx([0.5, 2.5, 4.5])
    assert all(b - a == pytest.approx(1.2) for a, b in iv)
    # a support that began before t = 0 but is still on at t = 0 is included
    assert support_intervals(0.9, 1.0, 0.5, 1.0)[0] == pytest.approx((-0.1, 0.4))


@settings(max_examples=300, deadline=None)
@given(q1=st.floats(-1.2, 1.2), q2=st.floats(-2.8, -0.05), q3=st.floats(-1.5, 1.5))
def test_inverse_kinematics_round_trip(q1, q2, q3):
    x, z, _, _ = forward(q1, q2, q3, L1, L2, L3)
    r1, r2, r3, excess = inverse(x, z, q1 + q2 + q3, L1, L2, L3)
    assert excess <= 1e-12
    np.testing.assert_allclose([r1, r2, r3], [q1, q2, q3], atol=1e-7)
    assert r2 < 0  # forward knee


@settings(max_examples=100, deadline=None)
@given(
    q=st.tuples(st.floats(-1, 1), st.floats(-2.5, -0.2), st.floats(-1, 1)),
    pdot=st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2)),
)
def test_jacobian_and_joint_rates(q, pdot):
    j = jacobian(*q, L1, L2, L3)
    eps = 1e-6
    for k in range(3):
        dq = np.zeros(3)
        dq[k] = eps
        plus = forward(*(np.array(q) + dq), L1, L2, L3)
        minus = forward(*(np.array(q) - dq), L1, L2, L3)
        np.testing.assert_allclose(j[0, k], (plus[0] - minus[0]) / (2 * eps), atol=1e-6)
        np.testing.assert_allclose(j[1, k], (plus[1] - minus[1]) / (2 * eps), atol=1e-6)
    qd = joint_rates(*q, *pdot, L1, L2, L3)  # eq. (4c)
    np.testing.assert_allclose(j @ np.array(qd), pdot, atol=1e-8)


def _plan(*overrides):
    scn = scenario(*overrides)
    return MotionPlan.from_scenario(scn, hip_layout(6, 1.0, 0.3)[:, 0]), scn


def test_cycloid_transfer_lands_step_length_ahead_with_zero_end_velocity():
    plan, scn = _plan()
    beta, cycle = 0.5, 1.0
    leg = 1  # phase 0.5: support [0.5, 1.0], transfer [1.0, 1.5]
    lift, land = 1.0, 1.5
    eps = 1e-9
    at = lambda t: plan.at(t)[leg]  # noqa: E731
    for t in (lift + eps, land - eps):
        assert abs(at(t)[F("toe_vx")]) < 1e-6 and abs(at(t)[F("toe_vz")]) < 1e-6
    assert at(land - eps)[F("toe_x")] - at(lift + eps)[F("toe_x")] == pytest.approx(1.0, abs=1e-6)
    mid = at(lift + 0.5 * (1 - beta) * cycle)
    assert mid[F("toe_z")] == pytest.approx(scn.locomotion.foot_clearance_m)
    assert mid[F("toe_vx")] == pytest.approx(2 * 1.0 / 0.5)  # peak 2 L_S / t_T
    # support: foot fixed, centred under the hip at mid-stance
    s0, s1 = at(0.5 + 1e-6), at(0.99)
    assert s0[F("toe_x")] == s1[F("toe_x")] and s0[F("support")] == 1.0
    hip_mid = at(0.75)[F("hip_x")]
    assert s0[F("toe_x")] == pytest.approx(hip_mid)


def test_joint_plan_reproduces_the_cartesian_plan():
    plan, _ = _plan()
    times = np.linspace(0, 1, 97)
    p = plan.over(times)
    for leg in range(6):
        fk = np.array([forward(*p[k, leg, 8:11], L1, L2, L3)[:2] for k in range(times.size)])
        np.testing.assert_allclose(fk[:, 0], p[:, leg, F("toe_x")] - p[:, leg, F("hip_x")],
                                   atol=1e-9)  # fmt: skip
        np.testing.assert_allclose(fk[:, 1], p[:, leg, F("toe_z")] - p[:, leg, F("hip_z")],
                                   atol=1e-9)  # fmt: skip
    # hip path eq. (1)
    np.testing.assert_allclose(p[:, 0, F("hip_z")], 0.9)
    np.testing.assert_allclose(p[:, 0, F("hip_x")] - p[0, 0, F("hip_x")], times)


def test_foot_angle_sets_hip_height_and_joint_sum():
    plan, _ = _plan("locomotion.foot_angle_rad=-0.3")
    row = plan.at(0.2)[0]
    assert row[F("hip_z")] == pytest.approx(0.9 + 0.1 * math.sin(-0.3))  # eq. (1)
    assert row[F("q1")] + row[F("q2")] + row[F("q3")] == pytest.approx(-0.3)


def test_out_of_reach_is_an_error_naming_leg_time_and_distance():
    plan, _ = _plan("locomotion.body_height_m=0.98")
    with pytest.raises(PlanError, match=r"leg \d at t = [\d.]+ s .* [\d.]+ m"):
        plan.check_reach()
    _plan()[0].check_reach()  # the paper's plan is reachable
