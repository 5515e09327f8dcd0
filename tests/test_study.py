"""The paper study: behaviour classifiers on synthetic contact traces, and the findings the
model reproduces, asserted on short runs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hexapod.sim import simulate
from hexapod.studies import paper as study
from tests.conftest import scenario

T = np.arange(0.0, 2.0, 1e-3)


def _trace(intervals):
    on = np.zeros_like(T)
    for a, b in intervals:
        on[(T >= a) & (T < b)] = 1.0
    return on


def test_a_heel_strike_with_one_bounce_then_the_sole():
    heel = _trace([(0.950, 0.960), (0.970, 1.500)])  # lands, leaves, lands again
    toe = _trace([(1.010, 1.500)])  # the sole follows 60 ms after the first heel contact
    heel_z = np.where(heel > 0, -2e-5, 1e-3)
    toe_z = np.where(toe > 0, -2e-5, 1e-3) + 1e-4 * np.sin(2 * np.pi * 20 * T) * (T > 1.2)
    r = study.stance_behaviour(T, heel, toe, heel_z, toe_z, (0.75, 1.625), 1.5)
    assert (r["touchdowns"], r["bounces"], r["first"]) == (2, 1, "heel")
    assert r["delay_s"] == pytest.approx(0.060, abs=1.5e-3)
    assert r["heel_touches"]
    # heel: from 1e-3 in the gap down to -2e-5; toe: the 20 Hz ripple and the landing
    assert r["heel_oscillation_m"] == pytest.approx(1e-3 + 2e-5)
    assert r["toe_oscillation_m"] == pytest.approx(1e-3 + 2e-5 + 1e-4, rel=0.02)


def test_toe_tip_walking_never_touches_the_heel():
    toe = _trace([(0.98, 1.5)])
    r = study.stance_behaviour(T, np.zeros_like(T), toe, np.full_like(T, 0.02),
                               np.where(toe > 0, -1e-5, 0.01), (0.75, 1.625), 1.5)  # fmt: skip
    assert (r["first"], r["bounces"], r["heel_touches"]) == ("toe", 0, False)
    assert math.isnan(r["delay_s"]) and r["heel_oscillation_m"] == 0.0


def test_summary_fractions_and_means():
    rows = [
        {"touchdowns": 3, "bounces": 2, "first": "heel", "delay_s": 0.01, "heel_touches": True,
         "heel_oscillation_m": 1e-4, "toe_oscillation_m": 2e-4},
        {"touchdowns": 1, "bounces": 0, "first": "toe", "delay_s": math.nan,
         "heel_touches": False, "heel_oscillation_m": 3e-4, "toe_oscillation_m": 4e-4},
        {"touchdowns": 0, "bounces": 0, "first": None, "delay_s": math.nan,
         "heel_touches": False, "heel_oscillation_m": math.nan, "toe_oscillation_m": math.nan},
    ]  # fmt: skip
    s = study.summarize(rows)
    assert s["stances"] == 3 and s["bounces_per_touchdown"] == pytest.approx(2 / 3)
    assert s["heel_first_fraction"] == s["toe_first_fraction"] == 0.5
    assert s["second_point_delay_s"] == 0.01 and s["heel_touch_fraction"] == pytest.approx(1 / 3)
    assert s["toe_oscillation_m"] == pytest.approx(3e-4)


@pytest.fixture(scope="module")
def paper_pair():
    short = ("simulation.duration_s=2.0",)
    motor = simulate(scenario(*short)).metrics
    passive = simulate(scenario(*short, "ankle.mode=passive")).metrics
    return motor, passive


def test_motor_ankle_is_better_than_passive_as_the_paper_reports(paper_pair):
    motor, passive = paper_pair
    assert motor["energy_per_distance_J_m"] < passive["energy_per_distance_J_m"]
    assert motor["mean_abs_power_W"] < passive["mean_abs_power_W"]
    assert motor["hip_error_rms_x_m"] < passive["hip_error_rms_x_m"]
    assert motor["torque_rms_Nm"]["knee"] < passive["torque_rms_Nm"]["knee"]


def test_passive_ankle_lands_on_the_heel_then_the_sole_as_the_paper_reports():
    """K_3 ~ 0.1 and ~ 3: the heel lands first and the rest of the foot after it; the
    stiffer spring brings the front down sooner."""
    found = {}
    for k3 in (0.1, 3.0):
        res = simulate(scenario("ankle.mode=passive", f"ankle.stiffness_Nm_rad={k3}",
                                "simulation.duration_s=3.0"))  # fmt: skip
        found[k3] = study.foot_behaviour(res)
        assert found[k3]["stances"] == 9  # 6 legs, whole stances after the first cycle
        assert found[k3]["heel_first_fraction"] == 1.0
        assert found[k3]["heel_touch_fraction"] == 1.0
    assert found[3.0]["second_point_delay_s"] < found[0.1]["second_point_delay_s"]


def test_quick_study_writes_the_report_and_renders_it_again(tmp_path):
    report = study.run_study(tmp_path, workers=2, quick=True, progress=False)
    text = (tmp_path / "README.md").read_text()
    assert "## Findings" in text and "![Fig. 6](fig6_torques.png)" in text
    for name in ("fig6_torques.png", "k3_behaviour.png", "ankle_comparison.csv",
                 "k3_sweep.csv", "gaits.csv", "runs.json"):  # fmt: skip
        assert (tmp_path / name).stat().st_size > 0, name
    kinds = {"reproduced", "partly", "tie", "not reproduced"}
    for f in report["findings"]:
        assert {v["verdict"] for v in f["per_reading"].values()} <= kinds | {"n/a"}
    power = report["findings"][0]["per_reading"]  # motor below passive on power
    assert power[study.DEFAULT_READING]["verdict"] == "reproduced"
    assert set(power) == set(study.QUICK_READINGS)
    sc = [d for d in report["delta_max"] if d["reading"] == "lag, self-consistent"]
    assert len(sc) == 2 and all(d["converged"] for d in sc)
    for d in sc:  # the fixed point is what it says: Delta_max within 1 % of its run's depth
        assert d["max_penetration_m"] == pytest.approx(d["delta_max_m"], rel=0.01)
    assert "| lag, all points | lag, self-consistent |" in text
    assert len((tmp_path / "k3_sweep.csv").read_text().splitlines()) == 1 + 8  # 2 K3 x 4
    before = (tmp_path / "study.json").read_text()
    assert study.render_study(tmp_path) == report  # the report is a function of the runs
    assert (tmp_path / "study.json").read_text() == before


# -- verdicts with a margin, on synthetic numbers ------------------------------------------


def test_a_difference_inside_the_tolerance_is_a_tie():
    c = study.compare(100.0, 100.9, 0.0, 0.0, 0.01)  # 0.9 < 1 % of 100.9
    assert c["outcome"] == "tie" and c["margin"] == pytest.approx(1.009)
    assert study.compare(100.0, 101.2, 0.0, 0.0, 0.01)["outcome"] == "lower"
    assert study.compare(101.2, 100.0, 0.0, 0.0, 0.01)["outcome"] == "higher"


def test_the_perturbation_spread_widens_the_margin():
    c = study.compare(100.0, 103.0, 1.0, 2.5, 0.01)  # 3 > 1 % but < the spreads' 3.5
    assert (c["outcome"], c["margin"], c["spread_margin"]) == ("tie", 3.5, 3.5)
    assert study.compare(100.0, 103.6, 1.0, 2.5, 0.01)["outcome"] == "lower"


def test_verdicts_combine_over_indices_and_split_over_readings():
    assert study.combine(["lower", "lower"]) == "reproduced"
    assert study.combine(["lower", "tie"]) == study.combine(["lower", "higher"]) == "partly"
    assert study.combine(["tie", "tie"]) == "tie"
    assert study.combine(["tie", "higher"]) == "not reproduced"
    split = {"a": "reproduced", "b": "tie", "c": "reproduced", "d": "not reproduced",
             "e": "n/a"}  # fmt: skip
    assert study.across(split) == (
        "reproduced in 2 of 4 readings (a; c), tie in b, not reproduced in d"
    )
    assert study.across({"a": "tie", "b": "tie", "c": "partly"}) == (
        "reproduced in 0 of 3 readings, tie in a; b, partly in c"
    )
    assert study.across({"a": "tie", "b": "tie"}) == "tie in all 2 readings"


def test_the_support_reading_of_the_tripod_is_the_mean_support():
    n_s, mean = study.support_legs(scenario())
    assert (n_s, mean) == (3, pytest.approx(3.0))  # tripod, beta = 0.5: W/(n K_z)
    assert study.support_legs(scenario("locomotion.duty_factor=0.75",
                                       "locomotion.body_height_m=0.85"))[1] == 4.5  # fmt: skip


def test_the_instantaneous_sensor_takes_its_measured_error_as_tolerance():
    """Where the default numerics are not converged (bench's ideal-sensor case), the margin
    uses the measured error against the reference step when it exceeds the tolerance."""
    import json

    from hexapod.studies.bench import INDICES

    tol = {lbl: t for lbl, _, t in INDICES}
    assert study.tolerances("lag, self-consistent") == tol
    bench = json.loads((study.ROOT / "docs" / "bench.json").read_text())["convergence"]
    rows = bench[study.INSTANT_BENCH_CASE]["rows"]
    errs = next(r for r in rows if r["scheme"] == "default")["relative_error"]
    inst = study.tolerances("instant, support")
    assert inst == {lbl: max(t, abs(errs[lbl])) for lbl, t in tol.items()}
    assert (
        inst["hip_error_rms_x_m"] > tol["hip_error_rms_x_m"]
    )  # the ideal sensor's touchdown is not converged


@pytest.mark.parametrize(
    ("argv", "want"),
    [
        (["study", "paper", "--quick"], Path("runs") / "study-paper-quick"),
        (["study", "paper"], Path("runs") / "study-paper"),
        (["study", "paper", "--out", "docs/study"], Path("docs") / "study"),
    ],
)
def test_study_writes_into_runs_unless_told_docs(argv, want, tmp_path, monkeypatch, capsys):
    """Issue 25, 1: `hexapod study paper --quick` wrote into the tracked docs/study/ by
    default. Every default is a runs/ folder; only an explicit --out writes docs/."""
    from hexapod.cli import main

    seen = []

    def run_study(out, **kw):
        seen.append(out)
        return {"findings": [{"verdict": "tie", "finding": "f", "numbers": "1 vs 1"}]}

    monkeypatch.setattr(study, "run_study", run_study)
    monkeypatch.chdir(tmp_path)
    assert main([*argv, "--quiet"]) == 0
    assert seen == [want]
    assert f"wrote {want / 'README.md'}" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "want"),
    [
        (["bench"], Path("runs") / "bench"),
        (["bench", "--quick"], Path("runs") / "bench-quick"),
        (["bench", "--out", "docs"], Path("docs")),
    ],
)
def test_bench_writes_into_runs_unless_told_docs(argv, want, tmp_path, monkeypatch, capsys):
    """Issue 25, 1: a full `hexapod bench` overwrote the tracked docs/bench.md by default;
    its command line in the report names the folder, so the report says how to redo it."""
    from hexapod.cli import main
    from hexapod.studies import bench

    seen = []

    def run(out, command, **kw):
        seen.append((out, command))
        return {"per_step": {k: 1.0 for k in ("dt_s", "floor_us_per_step", "full_us_per_step",
                "ratio_full_floor", "outputs_us_per_step", "recorded_us_per_step",
                "ratio_recorded_outputs")}, "realtime": {}}  # fmt: skip

    monkeypatch.setattr(bench, "run", run)
    monkeypatch.chdir(tmp_path)
    assert main([*argv, "--quiet"]) == 0
    assert seen[0][0] == want and f"--out {want}" in seen[0][1]
    assert f"wrote {want / 'bench.md'}" in capsys.readouterr().out
