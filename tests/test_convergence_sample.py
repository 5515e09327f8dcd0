"""Convergence on the bench's random sample (``hexapod bench --only sample``), and the draw.

The convergence test runs the first 3 configurations of the default seed
(:data:`hexapod.studies.bench.SAMPLE_SEED`) for 1 s each, at the default numerics and at a
fixed 1e-6 s step (the reference), and holds every index to its convergence tolerance
(:data:`hexapod.vocabulary.CONVERGED`, stated in :data:`TOLERANCES`). It compares numbers;
nothing in it is timed. The sample was drawn before anything was tuned and nothing is
tuned to it.
"""

from __future__ import annotations

import math
import re

import pytest

from hexapod.planner.gaits import GAITS
from hexapod.scenario import scenario_from_dict
from hexapod.studies import bench

#: The relative tolerance of each index (the vocabulary's CONVERGED ones, stated here).
TOLERANCES = {
    "energy_per_distance_J_m": 0.01,
    "mean_abs_power_W": 0.01,
    "hip_error_rms_x_m": 0.03,
    "hip_error_rms_z_m": 0.01,
    "max_penetration_m": 0.03,
    "torque_rms_Nm.hip": 0.01,
    "torque_rms_Nm.knee": 0.01,
    "torque_rms_Nm.ankle": 0.01,
}
CONFIGURATIONS = 3
DURATION_S = 1.0
REFERENCE_DT_S = 1e-6


def test_the_stated_tolerances_are_the_convergence_tolerances():
    assert {k: tol for k, _, tol in bench.INDICES} == TOLERANCES


@pytest.fixture(scope="module")
def sample_runs():
    return bench.sample_section(bench.SAMPLE_SEED, CONFIGURATIONS, DURATION_S, REFERENCE_DT_S,
                                workers=2, progress=False, recheck="none")  # fmt: skip


#: Configurations of the sample known to be beyond tolerance at the default numerics, with
#: what was measured: strict, so a fix must unmark them. (None since the shortest step
#: became dt_s / 10: configuration 2, 6 legs, backward EPFC, passive ankle, pd, soil x0.19,
#: mass x1.68, was at max penetration +5.4 % and hip z RMS +1.2 % at 1 s before.)
KNOWN_BEYOND: dict[int, str] = {}


@pytest.mark.parametrize(
    "number",
    [pytest.param(k, marks=pytest.mark.xfail(strict=True, reason=KNOWN_BEYOND[k]))
     if k in KNOWN_BEYOND else k for k in range(1, CONFIGURATIONS + 1)],
)  # fmt: skip
def test_first_configurations_of_the_sample_converge(sample_runs, number):
    """Default numerics against a fixed 1e-6 s step: every index within its tolerance."""
    sec = sample_runs
    assert [r["label"] for r in sec["rows"]] == [
        label for label, _ in bench.draw_sample(bench.SAMPLE_SEED, CONFIGURATIONS)
    ]
    row = sec["rows"][number - 1]
    beyond = []
    ref, default = row["reference"], row["default"]
    assert ref["status"] == "ok" and default["status"] == "ok", (row["label"], row["status"])
    # the reference is a fixed 1e-6 s step; the default the error-controlled one
    assert ref["stepping"] == "fixed" and ref["steps"] == round(DURATION_S / REFERENCE_DT_S)
    assert default["stepping"] == "error" and default["step_evaluations"] > default["steps"]
    assert math.isclose(default["simulated_s"], DURATION_S)
    for key, tol in TOLERANCES.items():
        got, want = default["values"][key], ref["values"][key]
        assert math.isfinite(got) and math.isfinite(want) and want != 0, (row["label"], key)
        err = got / want - 1.0
        assert row["relative_error"][key] == pytest.approx(err, rel=1e-12, abs=1e-15)
        if abs(err) > tol:
            beyond.append(f"{row['label']}: {key} {100 * err:+.3f} % (tolerance "
                          f"{100 * tol:g} %; default {got:.6g}, reference "
                          f"{want:.6g})")  # fmt: skip
    assert not beyond, "beyond tolerance:\n" + "\n".join(beyond)


def _values(overrides: list[str]) -> dict[str, str]:
    return dict(o.split("=", 1) for o in overrides)


def test_draw_sample_is_deterministic_for_a_seed_and_differs_for_another():
    a = bench.draw_sample(bench.SAMPLE_SEED, 6)
    assert a == bench.draw_sample(bench.SAMPLE_SEED, 6)
    assert bench.draw_sample(bench.SAMPLE_SEED, 3) == a[:3]  # the first k are the sample of k
    b = bench.draw_sample(bench.SAMPLE_SEED + 1, 6)
    assert all(x[1] != y[1] for x, y in zip(a, b, strict=True))
    assert len({label for label, _ in a}) == 6  # numbered: every label its own


def test_draw_sample_covers_the_ranges_and_every_draw_validates():
    draws = bench.draw_sample(12345, 200)
    assert len(draws) == 200
    rows = [_values(o) for _, o in draws]
    num = lambda key: [float(r[key]) for r in rows]  # noqa: E731
    legs = {int(r["robot.legs"]) for r in rows}
    assert legs == set(bench.SAMPLE_LEGS) and {4, 12} <= legs
    assert {r["locomotion.gait"] for r in rows} == set(GAITS)
    assert {r["ankle.mode"] for r in rows} == {"motor", "passive"}
    assert {r["control.law"] for r in rows} == {"cascade", "pd"}
    assert {r["ground.preset"] for r in rows} == {"compact_clay"}
    for key, (lo, hi) in {
        "locomotion.duty_factor": (0.5, 0.85),
        "locomotion.speed_m_s": (0.3, 2.0),
        "control.force_sensor.time_constant_s": (0.5e-3, 5e-3),
        "locomotion.step_length_m": (0.5, 1.2),
        "locomotion.body_height_m": (0.7, 0.95),
        "locomotion.foot_angle_rad": (-0.3, 0.3),
    }.items():
        values = num(key)
        assert lo <= min(values) and max(values) <= hi, key
        assert max(values) - min(values) > 0.6 * (hi - lo), key  # spread over the range
    k3 = num("ankle.stiffness_Nm_rad")
    assert 0.0 in k3 and all(k == 0.0 or 0.1 <= k <= 1000.0 for k in k3)
    nonzero = [k for k in k3 if k > 0]
    assert min(nonzero) < 1.0 and max(nonzero) > 100.0  # log-uniform: every decade
    # the soil's stiffness: the preset's x 0.1 .. x 10 (log-uniform), x and z alike
    from hexapod.params import COMPACT_CLAY, TABLE1_ROBOT

    sx = [v / COMPACT_CLAY["stiffness_x_N_m"] for v in num("ground.stiffness_x_N_m")]
    sz = [v / COMPACT_CLAY["stiffness_z_N_m"] for v in num("ground.stiffness_z_N_m")]
    assert all(math.isclose(x, z, rel_tol=1e-5) for x, z in zip(sx, sz, strict=True))
    assert 0.1 * (1 - 1e-3) <= min(sx) < 0.3 and 3.0 < max(sx) <= 10.0 * (1 + 1e-3)
    assert sum(x < 1.0 for x in sx) > 60 and sum(x > 1.0 for x in sx) > 60
    mass = [m / TABLE1_ROBOT["body_mass_kg"] for m in num("robot.body_mass_kg")]
    assert 0.5 * (1 - 1e-3) <= min(mass) < 0.7 and 1.8 < max(mass) <= 2.0 * (1 + 1e-3)
    for label, overrides in draws:  # every draw validates, its plan within reach
        assert re.fullmatch(r"\d\d\d? .+", label)
        scn = scenario_from_dict({}, overrides, check_plan=True)
        assert scn.robot.legs == int(_values(overrides)["robot.legs"])
