"""The default walk: momentum balance, speed, lift-off timing, duty factor, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from hexapod import vocabulary as V
from hexapod.planner import gait_phases
from hexapod.sim import simulate
from tests.conftest import scenario

METRIC_KEYS = {
    "simulated_s", "steps", "dt_s", "wall_s", "real_time_factor", "distance_m",
    "mean_forward_speed_m_s", "energy_per_distance_J_m", "mean_abs_power_W",
    "hip_error_rms_x_m", "hip_error_rms_z_m", "foot_error_rms_x_m", "foot_error_rms_z_m",
    "torque_peak_Nm", "torque_rms_Nm", "saturated_fraction", "max_penetration_m",
    "mean_vertical_ground_force_N", "weight_N", "duty_factor_measured", "touchdowns",
    "hip_drift_x_m_s", "hip_drift_x_m_per_cycle", "hip_error_detrended_rms_x_m", "startup_s",
}  # fmt: skip


def _leg_contact(res, leg):
    return (res[f"L{leg}.heel.contact"] > 0) | (res[f"L{leg}.toe.contact"] > 0)


def test_metrics_are_complete(default_walk):
    m = default_walk.metrics
    assert METRIC_KEYS <= set(m)
    assert (
        m["dt_s"] == 2.5e-6
        and m["dt_coarse_s"] == pytest.approx(1e-3)  # the longest step: dt_max_s
        and m["simulated_s"] == pytest.approx(3.0)
    )
    # error control: one-tick steps only at contact events, far fewer steps than 3 s / 2.5e-6 s
    assert 0 < m["fine_steps"] < m["steps"] < 1_200_000 / 20
    # every error-controlled step is evaluated three times (whole, two halves: Richardson),
    # a one-tick step once; rejected attempts count too
    doubled = m["steps"] - m["fine_steps"]
    assert 3 * doubled + m["fine_steps"] <= m["step_evaluations"]
    assert m["step_evaluations"] <= 3 * (m["steps"] + m["rejected_steps"] + m["event_steps"])
    assert m["rejected_steps"] > 0 and m["event_steps"] > 0
    assert m["window_s"] == pytest.approx([1.0, 3.0])  # two whole cycles after the first
    for key in ("torque_peak_Nm", "torque_rms_Nm", "saturated_fraction"):
        assert set(m[key]) == {"hip", "knee", "ankle"}
    assert len(m["duty_factor_measured"]) == len(m["touchdowns"]) == 6
    assert m["contact_fallback_steps"] == 0


def test_mean_vertical_ground_force_equals_weight(default_walk):
    m = default_walk.metrics
    assert m["mean_vertical_ground_force_N"] == pytest.approx(m["weight_N"], rel=0.02)
    # the same from the logged samples over the window
    res = default_walk
    t = res.t
    win = (t >= 1.0) & (t < 3.0)
    fz = sum(res[f"L{i}.heel.fz_N"] + res[f"L{i}.toe.fz_N"] for i in range(1, 7))
    assert fz[win].mean() == pytest.approx(m["weight_N"], rel=0.02)


def test_mean_forward_speed_equals_vf(default_walk):
    assert default_walk.metrics["mean_forward_speed_m_s"] == pytest.approx(1.0, rel=0.05)
    assert default_walk.metrics["distance_m"] == pytest.approx(2.0, rel=0.05)


def test_feet_lift_off_at_the_planned_instants(default_walk):
    """Every swing starts within 12 ms (1.2 % of the cycle) after the planned lift-off."""
    res = default_walk
    t = res.t
    phases = gait_phases("wave", 0.5, 6)
    for leg in range(1, 7):
        c = _leg_contact(res, leg).astype(int)
        edges = np.flatnonzero(np.diff(c) == -1) + 1
        # a lift-off starts a swing: the foot then stays off the ground for > 0.1 s
        # (brief separations at an early landing are bounces, not lift-offs)
        lifts = [t[k] for k in edges if not c[k : k + 100].any() and 0.2 < t[k] < 2.9]
        planned = phases[leg - 1] + 0.5 + np.arange(-1, 4)  # beta T after each touchdown
        assert len(lifts) >= 2
        for tl in lifts:
            # the foot rises from ~50 um deep with zero planned velocity (cycloid), so it
            # clears the soil a few ms after the planned instant, never before it
            lag = tl - planned[np.argmin(np.abs(tl - planned))]
            assert 0.0 <= lag < 0.012, f"leg {leg} lifted off at {tl:.3f} s"


def test_measured_duty_factor_and_its_gap_to_beta(default_walk):
    """Feet land early because the unsupported segment sags below its plan.

    A leg's segment hangs on the spine springs during transfer, so its hip is below plan
    at the end of the swing and the foot reaches the ground before the cycloid ends: the
    support lasts longer than beta T. With the 1 ms force sensor the first, early contact
    may bounce before the foot settles, so the gap equals the time in contact before the
    planned touchdown over T.
    """
    res, m = default_walk, default_walk.metrics
    t = res.t
    phases = gait_phases("wave", 0.5, 6)
    for leg in range(1, 7):
        duty = m["duty_factor_measured"][leg - 1]
        assert 0.5 < duty < 0.65
        c = _leg_contact(res, leg).astype(int)
        lands = t[1:][np.diff(c) == 1]
        lands = lands[(lands > 1.0) & (lands < 3.0)]
        planned_td = np.array([(phases[leg - 1] + k) for k in range(1, 4)])
        early = [min(planned_td[planned_td > x] - x) for x in lands if np.any(planned_td > x)]
        early = [e for e in early if e < 0.2]  # first landing of each stance
        assert early, f"leg {leg}: no landing found"
        assert np.mean(early) > 0.005
        dt = t[1] - t[0]
        before = [c[(t >= td - 0.2) & (t < td)].sum() * dt for td in planned_td if td < 3.0]
        assert duty - 0.5 == pytest.approx(np.mean(before), abs=0.02)
        # the hip is below its plan when the foot first lands in a stance (> 20 ms early)
        first = [
            x
            for x in lands
            if np.any(planned_td > x) and 0.02 < min(planned_td[planned_td > x] - x) < 0.2
        ]
        assert first, f"leg {leg}: no early landing"
        for x in first:
            k = np.searchsorted(t, x)
            assert res[f"L{leg}.hip.z_m"][k] < res[f"L{leg}.hip.z_des_m"][k] - 1e-3


def test_two_runs_give_identical_outputs():
    scn = scenario("simulation.duration_s=0.3", "simulation.dt_s=1e-5")
    a, b = simulate(scn), simulate(scn)
    assert np.array_equal(a.data, b.data)
    drop = V.MACHINE_DEPENDENT
    assert {k: v for k, v in a.metrics.items() if k not in drop} == {
        k: v for k, v in b.metrics.items() if k not in drop
    }


def test_standing_penetration_equals_the_static_value():
    """All six feet on the ground (F_C = 0, tiny steps): mean depth = W / (2 n K_z)."""
    overrides = ["locomotion.foot_clearance_m=0", "locomotion.step_length_m=1e-6",
                 "locomotion.speed_m_s=1e-6", "locomotion.duty_factor=0.99",
                 "simulation.duration_s=10", "output.rate_hz=100"]  # fmt: skip
    expected = scenario().max_penetration_m
    depths = []
    for dt in (1e-4, 5e-5):
        res = simulate(scenario(*overrides, f"simulation.dt_s={dt}"))
        last = res.t > 9.5
        d = np.mean([res[f"L{i}.{p}.depth_m"][last].mean() for i in range(1, 7)
                     for p in ("heel", "toe")])  # fmt: skip
        depths.append(d)
        assert d == pytest.approx(expected, rel=0.01)
    assert depths[0] == pytest.approx(depths[1], rel=0.01)


def test_short_convergence_against_a_fine_reference():
    """First touchdowns of the default walk: the default (adaptive) step against a fixed
    1e-6 s step (docs/bench.md has the 4 s walks against 5e-7 s)."""
    base = ["simulation.duration_s=0.6"]
    ref = simulate(scenario(*base, "simulation.dt_s=1e-6", "simulation.stepping=fixed"))
    ref = ref.metrics
    run = simulate(scenario(*base)).metrics
    assert ref["steps"] == 600_000 and run["dt_s"] == 2.5e-6 and run["steps"] < 20_000
    for key, tol in (("energy_per_distance_J_m", 0.01), ("mean_abs_power_W", 0.01),
                     ("hip_error_rms_z_m", 0.01), ("max_penetration_m", 0.03),
                     ("hip_error_rms_x_m", 0.03)):  # fmt: skip
        assert run[key] == pytest.approx(ref[key], rel=tol), key
    for joint in ("hip", "knee", "ankle"):
        assert run["torque_rms_Nm"][joint] == pytest.approx(ref["torque_rms_Nm"][joint], rel=0.01)


def test_hip_drift_from_moments_of_a_synthetic_trace():
    """e(t) = a + b t + c cos(2 pi t / T) over whole periods: the slope is b and the RMS
    about the line is c / sqrt(2), from the three moments alone."""
    from hexapod.observers.metrics import hip_drift

    h, t0, span, period = 1e-5, 1.0, 3.0, 1.0
    t = t0 + h * np.arange(round(span / h))
    a, b, c = np.array([[0.002], [-0.01]]), np.array([[0.008], [0.003]]), 0.004
    e = a + b * t + c * np.cos(2 * np.pi * t / period)
    slope, resid = hip_drift((e * h).sum(1), (t * e * h).sum(1), (e * e * h).sum(1), t0, span)
    assert slope == pytest.approx(b[:, 0], rel=1e-4)
    assert np.sqrt(resid / span) == pytest.approx(c / np.sqrt(2), rel=1e-3)  # O(h) sums
    flat, zero = hip_drift([0.0], [0.0], [0.0], t0, span)
    assert flat[0] == 0.0 and zero[0] == 0.0


def test_hip_drift_metrics_match_a_line_fitted_to_the_logged_trace(default_walk):
    m, res = default_walk.metrics, default_walk
    t = res.t
    sel = (t >= m["window_s"][0]) & (t < m["window_s"][1])
    slopes, resid = [], []
    for leg in range(1, 7):
        e = res[f"L{leg}.hip.x_m"][sel] - res[f"L{leg}.hip.x_des_m"][sel]
        fit = np.polyfit(t[sel], e, 1)
        slopes.append(fit[0])
        resid.append(e - np.polyval(fit, t[sel]))
    assert m["hip_drift_x_m_s"] == pytest.approx(np.mean(slopes), rel=0.01)
    assert m["hip_drift_x_m_per_cycle"] == pytest.approx(m["hip_drift_x_m_s"] * 1.0)  # T = 1 s
    detrended = np.sqrt(np.mean(np.concatenate(resid) ** 2))
    assert m["hip_error_detrended_rms_x_m"] == pytest.approx(detrended, rel=0.03)
    # the robot runs ahead of its plan: a drift that dominates the paper's plain RMS
    assert m["hip_drift_x_m_s"] > 0
    assert m["hip_error_detrended_rms_x_m"] < 0.5 * m["hip_error_rms_x_m"]
