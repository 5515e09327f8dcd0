"""The convergence check (hexapod.convergence, simulation.check_convergence): the tightened
scenario, its numbers against an independent run, a verdict that can fail, and where it
shows: metrics.json and the summary of `hexapod run`, `hexapod compare`, sweep tables, the
optimiser's best point; a bad fraction is refused."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from hexapod import convergence as C
from hexapod import vocabulary as V
from hexapod.cli import main
from hexapod.scenario import Scenario, Tolerance, json_schema
from hexapod.sim import simulate
from hexapod.studies import backend as bk
from hexapod.studies import optimize as op
from hexapod.studies import sweep as sw
from tests.conftest import scenario

ROOT = Path(__file__).resolve().parents[1]
SHORT = "simulation.duration_s=0.3"


def _strict(text: str):
    """JSON as the project writes it: no NaN or Infinity."""

    def refuse(name):
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_tightened_tightens_what_each_stepping_steps_by():
    err = scenario(SHORT, "simulation.check_convergence=true")
    t = C.tightened(err)
    assert t.simulation.tolerance.model_dump() == pytest.approx(
        {k: 0.1 * v for k, v in err.simulation.tolerance.model_dump().items()})  # fmt: skip
    # the shortest step (the event precision) too: a tolerance cannot tighten what it limits
    assert t.simulation.dt_s == pytest.approx(err.simulation.dt_s / 10)
    assert t.steps_per_sample == 10 * err.steps_per_sample
    assert t.simulation.dt_max_s == err.simulation.dt_max_s
    assert t.simulation.check_convergence is False  # no check of the check
    assert set(C.changes(err, t)) == {
        *(f"simulation.tolerance.{k}" for k in Tolerance.model_fields),
        "simulation.dt_s",
        "simulation.error_estimate",
    }
    # without the extrapolation (its error floor does not shrink with the tolerance); a
    # run that does not extrapolate keeps its own estimate
    assert C.changes(err, t)["simulation.error_estimate"] == ["richardson", "doubling"]
    for est in ("doubling", "halves"):
        own = scenario(SHORT, f"simulation.error_estimate={est}")
        assert C.tightened(own).simulation.error_estimate == est
        assert "simulation.error_estimate" not in C.changes(own, C.tightened(own))
    # a set event precision is divided likewise, and the step text names it
    ev = scenario(SHORT, "simulation.dt_s=2.5e-7", "simulation.event_precision_s=2.5e-6")
    t = C.tightened(ev)
    assert t.simulation.event_precision_s == pytest.approx(2.5e-7)
    assert t.event_ticks == ev.event_ticks == 100  # ticks of dt_s / 10
    assert C.changes(ev, t)["simulation.event_precision_s"] == [2.5e-6, pytest.approx(2.5e-7)]
    assert "steps of 2.5e-08-0.001 s" in C.step_text(ev)
    assert "contact events within 2.5e-06 s" in C.step_text(ev)
    # the default: the shortest step dt_s / 10, the events within dt_s
    assert "steps of 2.5e-07-0.001 s" in C.step_text(err)
    assert "contact events within 2.5e-06 s" in C.step_text(err)
    # a set shortest step is divided likewise; min_step_s = dt_s: events within it, unsaid
    own = scenario(SHORT, "simulation.min_step_s=2.5e-6")
    t = C.tightened(own)
    assert t.simulation.min_step_s == pytest.approx(2.5e-7) and t.tick_s == pytest.approx(2.5e-7)
    assert C.changes(own, t)["simulation.min_step_s"] == [2.5e-6, pytest.approx(2.5e-7)]
    assert "contact events" not in C.step_text(own)
    # the words follow what a check changed: one from before dt_s was divided reads as it ran
    old = {"stepping": "error", "factor": 0.1, "changed": {"simulation.tolerance.rtol": [1, 2]}}
    assert C.settings_text(old) == "simulation.tolerance x 0.1"
    now = {"stepping": "error", "factor": 0.1, "changed": C.changes(err, C.tightened(err))}
    assert C.settings_text(now) == (
        "simulation.tolerance x 0.1 and dt_s / 10, error_estimate doubling"
    )
    # a run's header says the same before the check runs; a run that does not extrapolate
    # keeps its estimate, and the words say nothing of it
    assert C.plan_text(err) == C.settings_text(now)
    halves = scenario(SHORT, "simulation.error_estimate=halves")
    assert C.plan_text(halves) == "simulation.tolerance x 0.1 and dt_s / 10"
    fixed_header = scenario(SHORT, "simulation.stepping=fixed", "simulation.dt_s=1e-4")
    assert C.plan_text(fixed_header) == "simulation.dt_s / 10"
    # any factor: dt_s / the whole number below 1 / factor
    assert C.tightened(err, 0.3).simulation.dt_s == pytest.approx(err.simulation.dt_s / 3)
    fixed = scenario(SHORT, "simulation.stepping=fixed", "simulation.dt_s=1e-4")
    t = C.tightened(fixed)
    assert t.simulation.dt_s == pytest.approx(1e-5) and t.steps_per_sample == 100
    assert t.simulation.tolerance == fixed.simulation.tolerance
    rules = scenario(SHORT, "simulation.stepping=rules", "simulation.dt_s=1e-5")
    t = C.tightened(rules)
    assert t.simulation.dt_s == pytest.approx(1e-6)
    assert t.simulation.dt_coarse_s == pytest.approx(5e-5)
    assert t.coarse_ticks == rules.coarse_ticks  # the same ratio of coarse to fine step
    assert C.tightened(rules, 0.5).simulation.dt_s == pytest.approx(5e-6)
    with pytest.raises(ValueError, match="1/k for a whole k"):
        C.tightened(rules, 0.3)  # dt_s x 0.3 would not divide the sample interval
    for bad in (0, 1, 1.5, math.nan):
        with pytest.raises(ValueError, match="must lie in"):
            C.tightened(err, bad)
    # at the shortest dt_s a fixed step cannot be tightened: a clear error
    tiny = scenario("simulation.duration_s=0.01", "simulation.stepping=fixed",
                    "simulation.dt_s=1e-8", "output.rate_hz=1000")  # fmt: skip
    with pytest.raises(ValueError, match=r"simulation\.dt_s"):
        C.tightened(tiny)


def test_the_check_is_an_independent_run_at_tolerance_over_10():
    scn = scenario(SHORT)
    metrics = simulate(scn).metrics
    conv = C.check(scn, metrics)
    # the same scenario, its tolerances and its shortest step set by hand to 0.1 x theirs,
    # without the extrapolation
    tol = Tolerance().scaled(0.1)
    ref = simulate(scenario(SHORT, *(f"simulation.tolerance.{k}={v!r}" for k, v in tol.items()),
                            f"simulation.dt_s={scn.simulation.dt_s / 10!r}",
                            "simulation.error_estimate=doubling"))  # fmt: skip
    flat, ref_flat = V.flatten(metrics), V.flatten(ref.metrics)
    assert list(conv["indices"]) == list(V.CONVERGED)
    for key, e in conv["indices"].items():
        assert e["value"] == flat[key]
        assert e["tightened"] == ref_flat[key]  # bit for bit: the same run
        assert e["relative_difference"] == pytest.approx(flat[key] / ref_flat[key] - 1)
        assert e["tolerance"] == V.index(key).tolerance
        assert e["within"] == (abs(e["relative_difference"]) <= e["tolerance"])
    ratios = {k: abs(e["relative_difference"]) / e["tolerance"]
              for k, e in conv["indices"].items()}  # fmt: skip
    assert conv["worst_ratio"] == pytest.approx(max(ratios.values()))
    assert conv["worst_index"] == max(ratios, key=ratios.get)
    assert conv["within"] is True and conv["status"] == "ok"  # the defaults converge
    assert conv["steps"] == ref.metrics["steps"] > metrics["steps"]
    assert conv["factor"] == 0.1 and conv["stepping"] == "error" and conv["cpu_s"] > 0
    _strict(json.dumps(conv))


def test_a_coarse_fixed_step_is_not_within_tolerance():
    """1e-3 s fixed steps against 1e-4 s: the touchdowns are not resolved (the penetration
    is off by about a hundred times its tolerance)."""
    scn = scenario("simulation.duration_s=0.6", "simulation.stepping=fixed",
                   "simulation.dt_s=1e-3")  # fmt: skip
    conv = C.check(scn, simulate(scn).metrics)
    assert conv["changed"] == {"simulation.dt_s": [1e-3, pytest.approx(1e-4)]}
    assert conv["within"] is False and conv["worst_ratio"] > 10
    bad = [k for k, e in conv["indices"].items() if not e["within"]]
    assert conv["worst_index"] in bad and "max_penetration_m" in bad
    text = C.format_check(conv)
    assert "simulation.dt_s / 10 (stepping fixed" in text
    assert text.count("NOT within") == len(bad) + 1  # each index and the verdict line
    assert f"NOT within tolerance: {len(bad)} of {len(V.CONVERGED)} indices" in text
    assert "tighten simulation.dt_s" in text
    flat = {"convergence.within": False, "convergence.worst_ratio": conv["worst_ratio"]}
    assert V.flatten({"convergence": conv}) == flat


def test_difference_of_given_values():
    tol = V.index("energy_per_distance_J_m").tolerance
    run = {"energy_per_distance_J_m": 102.0 * (1 + tol / 2), "torque_rms_Nm": {"hip": 10.0}}
    ref = {"energy_per_distance_J_m": 102.0, "torque_rms_Nm": {"hip": 10.0}}
    d = C.difference(run, ref)
    assert set(d["indices"]) == {"energy_per_distance_J_m", "torque_rms_Nm.hip"}  # the others
    e = d["indices"]["energy_per_distance_J_m"]  # are in neither: left out
    assert e["relative_difference"] == pytest.approx(tol / 2) and e["within"]
    run["energy_per_distance_J_m"] = 102.0 * (1 + 2 * tol)
    d = C.difference(run, ref)
    assert not d["within"] and d["worst_ratio"] == pytest.approx(2.0)
    assert not d["indices"]["energy_per_distance_J_m"]["within"]
    assert d["indices"]["torque_rms_Nm.hip"]["within"]
    assert d["worst_index"] == "energy_per_distance_J_m"
    run["energy_per_distance_J_m"] = math.inf  # not finite: not within, ratio unknown
    d = C.difference(run, ref)
    assert not d["within"] and d["worst_ratio"] is None
    assert d["indices"]["energy_per_distance_J_m"]["value"] is None
    assert C.difference({}, {}) == {"within": False, "worst_ratio": None, "worst_index": None,
                                    "indices": {}}  # fmt: skip
    assert C.relative_difference(0.0, 0.0) == 0.0 and C.relative_difference(1.0, 0.0) is None


def test_run_check_convergence_writes_metrics_and_prints_the_check(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "--quiet", "--no-record", "--check-convergence", "--out", str(out),
                 "--set", SHORT]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    text = (out / "metrics.json").read_text()
    metrics = _strict(text)
    conv = metrics["convergence"]
    assert conv["status"] == "ok" and conv["within"] is True
    assert set(conv["indices"]) == set(V.CONVERGED)
    saved = yaml.safe_load((out / "scenario.yaml").read_text())
    assert saved["simulation"]["check_convergence"] is True
    # the summary: a line per index with its difference, and the verdict
    assert "convergence check: the run again at simulation.tolerance x 0.1" in printed
    for key, e in conv["indices"].items():
        assert f"{100 * e['relative_difference']:+.3f} %" in printed
        assert V.index(key).label in printed.split("convergence check:")[1]
    assert "within tolerance: every index (the worst, " in printed
    # the indices of the run stay those of a run without the check
    from hexapod.runner import flatten

    assert not any(k.startswith("convergence") for k in flatten(metrics))
    assert all(V.known(k) for k in V.flatten(metrics))
    # without the flag: no check
    assert main(["run", "--quiet", "--no-record", "--out", str(tmp_path / "n"),
                 "--set", SHORT]) == 0  # fmt: skip
    assert "convergence" not in json.loads((tmp_path / "n" / "metrics.json").read_text())
    assert "convergence check" not in capsys.readouterr().out


def test_run_says_clearly_when_not_within(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "--quiet", "--no-record", "--out", str(out),
                 "--set", "simulation.duration_s=0.6", "--set", "simulation.stepping=fixed",
                 "--set", "simulation.dt_s=1e-3",
                 "--set", "simulation.check_convergence=true"]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    assert "NOT within tolerance: " in printed and "tighten simulation.dt_s" in printed
    assert json.loads((out / "metrics.json").read_text())["convergence"]["within"] is False


def test_the_field_is_documented_and_a_check_that_cannot_run_is_refused(tmp_path, capsys):
    sim = json_schema()["$defs"]["Simulation"]["properties"]
    assert "tolerance x 0.1" in sim["check_convergence"]["description"]
    assert Scenario().simulation.check_convergence is False
    args = ["run", "--quiet", "--check-convergence", "--out", str(tmp_path / "r"),
            "--set", "simulation.stepping=fixed", "--set", "simulation.dt_s=5e-8",
            "--set", "simulation.duration_s=0.01"]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "simulation.check_convergence: the check re-runs at simulation.dt_s / 10" in err
    assert "Traceback" not in err and not (tmp_path / "r").exists()
    # under error control too: the check divides the shortest step
    args[args.index("simulation.stepping=fixed")] = "simulation.stepping=error"
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "simulation.check_convergence: the check re-runs at simulation.dt_s / 10" in err


#: Configuration 24 of the bench's random sample (6 legs, EPFC, motor ankle, pd, soil x1.56,
#: body mass x1.48), whose feet chatter on the soil: its indices depend on the shortest step.
CHATTER = (
    "locomotion.gait=equal_phase_full_cycle",
    "locomotion.duty_factor=0.6442",
    "locomotion.speed_m_s=1.914",
    "locomotion.step_length_m=1.179",
    "locomotion.body_height_m=0.7123",
    "locomotion.foot_angle_rad=0.1569",
    "ground.stiffness_x_N_m=2031357.0",
    "ground.stiffness_z_N_m=2660110.0",
    "ankle.stiffness_Nm_rad=250.5",
    "control.law=pd",
    "control.force_sensor.time_constant_s=0.002705",
    "robot.body_mass_kg=130.24",
    "simulation.duration_s=1",
)


def test_the_check_sees_what_the_shortest_step_limits():
    """A walk whose error the tolerance cannot reach: with the shortest step 2e-5 s
    (min_step_s = dt_s) the error control takes the steps it wants shorter at it,
    unchecked. Its tolerance x 0.1 alone moves no index beyond its tolerance (the check
    before issue 23's fix said 'within'); the check, which divides the shortest step by 10
    too, finds the run several tolerances off."""
    scn = scenario(*CHATTER, "simulation.dt_s=2e-5", "simulation.min_step_s=2e-5")
    metrics = simulate(scn).metrics
    tol = Tolerance().scaled(0.1)
    tol_only = simulate(
        scenario(
            *CHATTER,
            "simulation.dt_s=2e-5",
            "simulation.min_step_s=2e-5",
            *(f"simulation.tolerance.{k}={v!r}" for k, v in tol.items()),
        )
    )
    assert C.difference(metrics, tol_only.metrics)["within"] is True
    conv = C.check(scn, metrics)
    assert conv["within"] is False and conv["worst_ratio"] > 2
    assert "tighten simulation.tolerance or the shortest step (simulation.dt_s" in C.verdict(conv)
    assert "or simulation.min_step_s when set" in C.verdict(conv)


def test_compare_shows_the_checks_when_the_runs_have_them(tmp_path, capsys):
    a = ROOT / "scenarios" / "paper_motor_ankle.yaml"
    b = ROOT / "scenarios" / "paper_passive_ankle.yaml"
    out = tmp_path / "c"
    assert main(["compare", str(a), str(b), "--set", SHORT, "--out", str(out), "--quiet",
                 "--workers", "2", "--check-convergence"]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    assert "energy per distance" in printed and "ratio 2" in printed  # the index table
    tail = printed.split("convergence check (each run again with tighter numerics):")[1]
    for name in ("paper_motor_ankle", "paper_passive_ankle"):
        conv = json.loads((out / name / "metrics.json").read_text())["convergence"]
        line = next(x.strip() for x in tail.splitlines() if x.strip().startswith(name))
        assert line.endswith("at simulation.tolerance x 0.1 and dt_s / 10, error_estimate "
                             f"doubling: {C.verdict(conv)}")  # fmt: skip
    md = (out / "comparison.md").read_text()
    assert "## Convergence check" in md and "| energy per distance | 1 % | " in md
    rows = (out / "comparison.csv").read_text().splitlines()
    assert len(rows) == 1 + len(V.COMPARED)  # the index table as it was


def test_sweep_checks_a_seeded_fraction_of_its_runs(tmp_path, capsys):
    data = {"name": "c", "set": {"simulation.duration_s": 0.3, "output.rerun": False,
                                 "output.mcap": False},
            "grid": {"control.kp[0]": [7000, 8000, 9000, 10000]},
            "check_convergence": 0.5}  # fmt: skip
    f = tmp_path / "c.yaml"
    f.write_text(yaml.safe_dump(data))
    spec = sw.load_sweep(f)
    checked = [r.index for r in spec.runs if r.checked]
    assert len(checked) == 2  # ceil(0.5 x 4)
    assert [r.index for r in sw.load_sweep(f).runs if r.checked] == checked  # seeded
    plain = sw.load_sweep(f, check_convergence=0)
    assert not any(r.checked for r in plain.runs)
    for r, p in zip(spec.runs, plain.runs, strict=True):  # only the checked runs' keys move
        assert (r.key == p.key) == (not r.checked)
    assert main(["sweep", str(f), "--list"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert [int(x.split()[0]) for x in listed if "(convergence check)" in x] == checked
    assert main(["validate", str(f)]) == 0
    assert "every run's scenario valid, 2 with the convergence check" in capsys.readouterr().out
    res = sw.run_sweep(spec, tmp_path / "out", bk.LocalBackend(2), progress=False)
    assert not res.failed
    table = pq.read_table(tmp_path / "out" / "results.parquet")
    assert str(table.schema.field("convergence.within").type) == "bool"
    assert table.schema.field("convergence.worst_ratio").metadata[b"description"].startswith(
        b"convergence check worst ratio")  # fmt: skip
    rows = table.to_pylist()
    assert [r["index"] for r in rows if r["convergence.within"] is not None] == checked
    for r in rows:
        if r["index"] in checked:
            assert r["convergence.within"] is True and 0 <= r["convergence.worst_ratio"] < 1
        else:
            assert r["convergence.worst_ratio"] is None
    assert [r["index"] for r in res.checked] == checked


def test_checked_positions_are_a_rounded_up_fraction():
    assert sw.checked_positions(10, 0.1, 0) == sw.checked_positions(10, 0.1, 0)
    assert len(sw.checked_positions(10, 0.1, 0)) == 1  # 0.1 x 10 is 1, not 2 (round-off)
    assert len(sw.checked_positions(10, 0.25, 0)) == 3
    assert sw.checked_positions(7, 1.0, 3) == set(range(7))
    assert sw.checked_positions(7, 0.0, 3) == set()
    assert len(sw.checked_positions(7, 1e-6, 3)) == 1
    picks = {frozenset(sw.checked_positions(100, 0.1, s)) for s in range(5)}
    assert len(picks) == 5  # the seed chooses


@pytest.mark.parametrize("value", [1.5, -0.1, "x", True])
def test_a_bad_fraction_is_refused_with_the_field_named(value, tmp_path, capsys):
    sweep = tmp_path / "s.yaml"
    sweep.write_text(yaml.safe_dump({"grid": {"control.kp[0]": [7000, 8000]},
                                     "check_convergence": value}))  # fmt: skip
    opt = tmp_path / "o.yaml"
    opt.write_text(yaml.safe_dump({
        "variables": {"locomotion.duty_factor": [0.5, 0.7]},
        "objective": "energy_per_distance_J_m", "algorithm": {"seed": 0},
        "check_convergence": value}))  # fmt: skip
    for args in (["sweep", str(sweep), "--list"], ["optimize", str(opt), "--out",
                                                   str(tmp_path / "out")]):  # fmt: skip
        assert main(args) == 2
        err = capsys.readouterr().err
        assert "check_convergence: must be the fraction of the " in err, err
        assert f"(got {value!r})" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()
    ok = tmp_path / "ok.yaml"
    ok.write_text(yaml.safe_dump({"grid": {"control.kp[0]": [7000, 8000]}}))
    if isinstance(value, float):  # the command-line flag (argparse refuses "x" itself)
        assert main(["sweep", str(ok), "--list", "--check-convergence", str(value)]) == 2
        assert "--check-convergence: must be the fraction" in capsys.readouterr().err


def test_optimisation_points_in_the_fraction_run_with_the_check(tmp_path):
    data = {"name": "t", "set": {"simulation.duration_s": 0.5},
            "variables": {"locomotion.duty_factor": [0.5, 0.7]},
            "objective": "energy_per_distance_J_m", "algorithm": {"seed": 3},
            "check_convergence": 0.3}  # fmt: skip
    spec = op.optimization_from_dict(data)
    points = [op.make_point(spec, {"locomotion.duty_factor": 0.5 + 0.002 * i})
              for i in range(100)]  # fmt: skip
    flagged = [p.scenario.simulation.check_convergence for p in points]
    assert 15 <= sum(flagged) <= 45  # about 30 of 100, chosen by the hash
    again = op.optimization_from_dict(data)
    assert [op.make_point(again, p.params).key for p in points] == [p.key for p in points]
    other = op.optimization_from_dict({**data, "algorithm": {"seed": 4}})
    assert [op.make_point(other, p.params).scenario.simulation.check_convergence
            for p in points] != flagged  # fmt: skip
    # the fine-step re-runs and the check of the best are never flagged themselves
    assert not op.make_point(spec, points[0].params, spec.tree(points[0].params),
                             search=False).scenario.simulation.check_convergence  # fmt: skip
    none = op.optimization_from_dict({**data, "check_convergence": 0})
    assert not any(op.make_point(none, p.params).scenario.simulation.check_convergence
                   for p in points)  # fmt: skip


def test_the_optimiser_checks_its_best_point(tmp_path, capsys):
    f = tmp_path / "o.yaml"
    f.write_text(yaml.safe_dump({
        "name": "o", "set": {"simulation.duration_s": 0.5, "output.rerun": False,
                             "output.mcap": False, "locomotion.step_length_m": 0.5},
        "variables": {"locomotion.duty_factor": [0.5, 0.7]},
        "objective": "energy_per_distance_J_m",
        "algorithm": {"seed": 0, "popsize": 3, "maxiter": 1}, "confirm": False,
    }))  # fmt: skip
    out = tmp_path / "out"
    args = ["optimize", str(f), "--out", str(out), "--workers", "2", "--quiet",
            "--check-convergence", "0.5"]  # fmt: skip
    assert main(args) == 0
    printed = capsys.readouterr().out
    summary = _strict((out / "optimization.json").read_text())
    check = summary["check"]
    assert check["status"] == "ok" and check["within"] is True
    assert set(check["indices"]) == set(V.CONVERGED)
    # the check's run is the best point's scenario at tolerance / 10, logged as "check"
    logged = [json.loads(line) for line in (out / "evaluations.jsonl").read_text().splitlines()]
    (row,) = [r for r in logged if r["key"] == check["key"]]
    assert row["role"] == "check" and row["params"] == summary["best"]["params"]
    best_row = next(r for r in logged if r["key"] == summary["best"]["key"])
    for k, e in check["indices"].items():
        assert e["value"] == best_row["metrics"][k] and e["tightened"] == row["metrics"][k]
    assert (
        "convergence check of the best point: the run again at simulation.tolerance x 0.1"
    ) in printed
    assert "## Convergence check of the best point" in (out / "report.md").read_text()
    # half of the search's points were checked in their own runs (columns of the table)
    table = pq.read_table(out / "evaluations.parquet").to_pylist()
    assert len(table) == summary["evaluations"]  # the check's run is not a search point
    done = [r for r in table if r.get("convergence.within") is not None]
    assert summary["checked"] == {"evaluations": len(done),
                                  "within": sum(r["convergence.within"] for r in done)}  # fmt: skip
    assert 0 < len(done) < len(table)
    assert f"convergence checks of the search (check_convergence 0.5): {len(done)} " in printed


def test_an_interrupted_check_keeps_the_runs_metrics_whole(tmp_path, monkeypatch, capsys):
    """Ctrl-C in the check (here: at its start): exit 130, metrics.json holds the finished
    run's indices with status ok and 'convergence' saying the check was interrupted."""

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(C, "check", interrupted)
    out = tmp_path / "r"
    assert main(["run", "--quiet", "--no-record", "--check-convergence", "--out", str(out),
                 "--set", SHORT]) == 130  # fmt: skip
    assert "interrupted during the convergence check" in capsys.readouterr().err
    metrics = _strict((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["energy_per_distance_J_m"] > 0
    assert metrics["convergence"]["status"] == "interrupted"
    assert metrics["convergence"]["within"] is None
    assert "convergence.within" not in V.flatten(metrics)
