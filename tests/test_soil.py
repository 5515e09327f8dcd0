"""Soil block: eq. (10)-(11) values and the implicit complementarity solve."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod import params
from hexapod.plant.soil import nonlinear_damping, paper_soil, soil_params, solve_leg
from tests.conftest import scenario

CLAY = params.COMPACT_CLAY


def test_eq11_nonlinear_damping_matches_linear_at_max_depth():
    b = nonlinear_damping(CLAY["damping_z_Ns_m"], 4.8e-5, 0.9)
    assert b * 4.8e-5**0.9 == pytest.approx(CLAY["damping_z_Ns_m"])
    assert b == pytest.approx(2706233.0 / 4.8e-5**0.9)


def test_default_max_penetration_is_the_static_standing_depth():
    scn = scenario()
    weight = (88.0 + 6 * 2.1) * 9.81
    assert scn.robot.weight_N == pytest.approx(weight)
    assert scn.max_penetration_m == pytest.approx(weight / (12 * 1705199.0))
    sp = soil_params(scn)
    assert sp[3] == pytest.approx(2706233.0 / scn.max_penetration_m**0.9)
    assert sp[2] == pytest.approx(2364932.0 / scn.max_penetration_m**1.0)


def _paper_soil(x_rel, depth, vx, vz, h, sp):
    out = np.zeros(4)
    paper_soil(0, 0, np.array([x_rel, depth, vx, vz, h]), sp, out)
    return out  # a_x, a_z, c_x, c_z


def test_eq10_force_against_hand_computed_values():
    """The law the kernel runs (F = a - c v+), at h = 0 and v+ = v, is eq. (10) itself."""
    sp = np.array([1.3e6, 1.7e6, 5e10, 2e10, 1.0, 0.9])
    depth, x_rel, vx, vz = 3e-5, 2e-6, 0.01, -0.002
    ax, az, cx, cz = _paper_soil(x_rel, depth, vx, vz, 0.0, sp)
    fx, fz = ax - cx * vx, az - cz * vz
    # by hand: fz = Kz d - B'z d^0.9 vz ; fx = -Kx x_rel - B'x d vx
    assert fz == pytest.approx(1.7e6 * 3e-5 + 2e10 * (3e-5) ** 0.9 * 0.002)
    assert fx == pytest.approx(-1.3e6 * 2e-6 - 5e10 * 3e-5 * 0.01)


def test_eq10_implicit_form_is_backward_euler_on_the_spring():
    """With a step h the spring acts at the step's end: a - c v+ = K (delta - h v+) - B' v+."""
    sp = np.array([1.3e6, 1.7e6, 5e10, 2e10, 1.0, 0.9])
    depth, h, vz_end = 3e-5, 1e-4, -0.01
    ax, az, cx, cz = _paper_soil(0.0, depth, 0.0, -0.02, h, sp)
    assert az - cz * vz_end == pytest.approx(
        1.7e6 * (depth - h * vz_end) - 2e10 * depth**0.9 * vz_end
    )
    # above the ground only the spring of the end-of-step depth: it pushes only if the step
    # carries the point into the soil (the solve keeps f_z >= 0)
    ax, az, cx, cz = _paper_soil(0.0, -1e-6, 0.0, -0.02, h, sp)
    assert (az, cz) == (1.7e6 * -1e-6, 1.7e6 * h)
    assert az - cz * -0.005 == pytest.approx(1.7e6 * (-1e-6 + h * 0.005))  # ends 4e-7 m deep


def _leg_problem(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(5, 5))
    m5 = a @ a.T + 0.5 * np.eye(5)
    jac = rng.normal(size=(4, 5))
    return m5, jac, rng


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 10**6), h=st.sampled_from([1e-6, 1e-5, 1e-4]))
def test_solve_leg_satisfies_the_complementarity_conditions(seed, h):
    m5, jac, rng = _leg_problem(seed)
    f0 = rng.normal(size=5) * 50
    v = rng.normal(size=5) * 0.1
    a = rng.normal(size=4) * 100
    c = np.abs(rng.normal(size=4)) * 10 ** rng.uniform(2, 7)
    x_on = (rng.random(2) < 0.7).astype(np.int64)
    force, work, rows = np.zeros(4), np.zeros((9, 16)), np.zeros(4, dtype=np.int64)
    bmat = jac.T.copy()
    loop = rng.random() < 0.5  # a force loop feeds part of the hinge rows back
    if loop:
        bmat[2:] *= 1.0 - 0.9 * (rng.random((3, 1)) < 0.5)
    set_index, fallback = solve_leg(
        m5, f0, v, jac, bmat, a, c, x_on, h, np.zeros(4), force, work, rows
    )
    if not loop:  # B = J^T: a mixed LCP with a positive definite matrix always has a solution
        assert fallback == 0
    if fallback:  # B != J^T may have no consistent set: the fallback's forces still push
        assert force[1] >= 0 and force[3] >= 0
        return
    v_next = v + h * np.linalg.solve(m5, f0 + bmat @ force)
    law = a - c * (jac @ v_next)  # the implicit force law F = a - C J v+
    pushing = [(0, 1), (0,), (1,), ()][set_index]
    for p in range(2):
        if p in pushing:
            assert force[2 * p + 1] >= 0
            assert force[2 * p + 1] == pytest.approx(law[2 * p + 1], rel=1e-7, abs=1e-7)
        else:
            assert force[2 * p + 1] == 0 and law[2 * p + 1] < 0
        if x_on[p]:
            assert force[2 * p] == pytest.approx(law[2 * p], rel=1e-7, abs=1e-7)
        else:
            assert force[2 * p] == 0


def test_single_point_implicit_force_is_the_backward_euler_value():
    """One point mass on the soil: F = (a - c w) / (1 + h c / m), by hand."""
    m = 2.0
    m5 = np.eye(5) * 1e6
    m5[1, 1] = m  # only the z slide moves
    jac = np.zeros((4, 5))
    jac[1, 1] = 1.0  # heel z
    h, kz, cz = 1e-4, 1e6, 3e5
    depth, vz = 1e-4, -0.5
    f0 = np.array([0, -m * 9.81, 0, 0, 0.0])
    a = np.array([0, kz * depth, 0, 0])
    c = np.array([1, cz + kz * h, 1, 1.0])
    force = np.zeros(4)
    v = np.array([0, vz, 0, 0, 0.0])
    work, rows = np.zeros((9, 16)), np.zeros(4, dtype=np.int64)
    solve_leg(
        m5, f0, v, jac, jac.T.copy(), a, c, np.array([0, 0]), h, np.zeros(4), force, work, rows
    )
    w = vz + h * (-9.81)
    expected = (a[1] - c[1] * w) / (1 + h * c[1] / m)
    assert force[1] == pytest.approx(expected)
    assert force[0] == force[2] == force[3] == 0.0
