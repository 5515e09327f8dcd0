"""Optimisation: the search on an analytic objective (known optima, constraints, failures,
resume, determinism, backends), validation, and a short real optimisation."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod.cli import main
from hexapod.scenario import load_scenario
from hexapod.studies import backend as bk
from hexapod.studies import optimize as op

ROOT = Path(__file__).resolve().parents[1]
SHORT = {"simulation.duration_s": 0.5, "output.rerun": False, "output.mcap": False}
# the analytic optimum: beta = 0.62, L_S = 0.8 m; the constraint hip z <= 0.01 holds for
# L_S <= 0.7 m only, so the constrained optimum is beta = 0.62, L_S = 0.7 m (E = 105)
B_OPT, L_OPT, L_MAX = 0.62, 0.8, 0.7


def analytic(job):
    """A stand-in for a simulation: indices from the gait values; beta > 0.75 'diverges'."""
    loc = job["scenario"]["locomotion"]
    b, L = loc["duty_factor"], loc["step_length_m"]
    row = {"index": job["index"], "key": job["key"], "error": "", "wall_s": 0.0}
    if b > 0.75:
        return {**row, "status": "diverged", "metrics": {},
                "error": "simulation diverged at t = 0.1 s: analytic"}  # fmt: skip
    energy = 100.0 + 1000.0 * (b - B_OPT) ** 2 + 500.0 * (L - L_OPT) ** 2
    metrics = {"energy_per_distance_J_m": energy, "hip_error_rms_z_m": 0.01 * L / L_MAX,
               "mean_abs_power_W": energy, "mean_forward_speed_m_s": 1.0}  # fmt: skip
    return {**row, "status": "ok", "metrics": metrics}


class Serial:
    """Runs the jobs in this process, one by one; ``stop_after``: then Ctrl-C."""

    name = "serial"

    def __init__(self, fn=analytic, stop_after=None):
        self.fn, self.stop_after, self.calls = fn, stop_after, 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass

    def run(self, jobs):
        for job in jobs:
            if self.stop_after is not None and self.calls >= self.stop_after:
                raise KeyboardInterrupt
            self.calls += 1
            yield {**self.fn(job), "attempts": 1}


def _spec(tmp_path, constraints=("hip_error_rms_z_m <= 0.01",), popsize=5, maxiter=20,
          seed=3, **extra):  # fmt: skip
    data = {"name": "t", "set": dict(SHORT),
            "variables": {"locomotion.duty_factor": [0.5, 0.8],
                          "locomotion.step_length_m": [0.5, 1.0],
                          # high up the legs (0.5 + 0.5 m) cannot reach the ground
                          "locomotion.body_height_m": [0.85, 1.15]},
            "objective": "energy_per_distance_J_m", "constraints": list(constraints),
            "algorithm": {"seed": seed, "popsize": popsize, "maxiter": maxiter, "tol": 1e-6},
            "confirm": False, **extra}  # fmt: skip
    f = tmp_path / "opt.yaml"
    f.write_text(yaml.safe_dump(data))
    return op.load_optimization(f)


def _evals(res):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in res.evaluations]


def test_analytic_constrained_optimum_failures_recorded(tmp_path):
    spec = _spec(tmp_path)
    backend = Serial()
    res = op.run_optimization(spec, tmp_path / "out", backend, progress=False)
    best = res.best["params"]
    # the unconstrained optimum (L_S = 0.8) violates the constraint: the best sits on it
    assert best["locomotion.step_length_m"] == pytest.approx(L_MAX, abs=0.01)
    assert best["locomotion.step_length_m"] <= L_MAX
    assert best["locomotion.duty_factor"] == pytest.approx(B_OPT, abs=0.02)
    assert res.best["objective"] == pytest.approx(105.0, abs=0.5)
    assert res.best["hip_error_rms_z_m"] <= 0.01
    assert "hip_error_rms_z_m <= 0.01" in op.binding(spec, res.best)
    rows = res.evaluations
    status = {r["status"] for r in rows}
    assert {"ok", "diverged", "unreachable"} <= status  # failures recorded, not fatal
    for r in rows:
        if r["status"] != "ok":
            assert not r["feasible"] and r["objective"] == math.inf
        if r["status"] == "unreachable":  # refused by the plan check, never simulated
            assert r["attempts"] == 0 and r["locomotion.body_height_m"] > 0.9
            assert "reach" in r["error"]
        if r["status"] == "diverged":
            assert r["locomotion.duty_factor"] > 0.75
    # every feasible row meets the constraint, every ok row over it is marked infeasible
    assert all(r["hip_error_rms_z_m"] <= 0.01 for r in rows if r["feasible"])
    assert any(r["status"] == "ok" and not r["feasible"] for r in rows)
    # only the runnable points reached the backend, each once, and the best point's
    # convergence check (its scenario at tolerance / 10: the analytic indices do not move)
    ran = [r for r in rows if r["status"] != "unreachable"]
    assert backend.calls == len(ran) + 1 == res.computed
    assert res.check["status"] == "ok" and res.check["within"] is True
    assert res.check["worst_ratio"] == 0.0
    assert set(res.check["indices"]) == {"energy_per_distance_J_m", "mean_abs_power_W",
                                         "hip_error_rms_z_m"}  # fmt: skip
    assert len({r["key"] for r in rows}) == len(rows)
    # the outputs
    table = pq.read_table(tmp_path / "out" / "evaluations.parquet").to_pylist()
    assert len(table) == len(rows) and table[0]["index"] == 0
    assert [t["locomotion.duty_factor"] for t in table] == [
        r["locomotion.duty_factor"] for r in rows]  # fmt: skip
    best_scn = load_scenario(tmp_path / "out" / "best.yaml")
    assert best_scn.locomotion.step_length_m == best["locomotion.step_length_m"]
    assert best_scn.simulation.duration_s == 0.5  # the fixed changes are in it
    report = (tmp_path / "out" / "report.md").read_text()
    assert "`hip_error_rms_z_m <= 0.01`" in report and "diverged" in report
    for f in ("convergence.png", "variables.png", "optimization.json"):
        assert (tmp_path / "out" / f).stat().st_size > 0


def test_the_summary_counts_add_up_and_name_each_part(tmp_path):
    """Issue 25, 6a: '31 evaluations (18 computed now, 0 from the log), 16 infeasible' left
    out the points refused before simulating and counted the fine-step re-runs among the
    computed. The parts add up to the evaluations (computed + from the log + refused), the
    infeasible ones are split the same way, and the re-runs are counted apart."""
    spec = _spec(tmp_path, confirm={"dt_s": 2.5e-6})
    first = op.run_optimization(spec, tmp_path / "out", Serial(), progress=False)
    c = first.counts
    rows = first.evaluations
    assert c["evaluations"] == len(rows) == c["computed"] + c["from_log"] + c["refused"]
    assert c["refused"] == c["unreachable"] == sum(r["status"] == "unreachable" for r in rows)
    assert c["refused"] > 0 and c["from_log"] == 0 and c["invalid"] == 0
    assert c["infeasible"] == sum(not r["feasible"] for r in rows)
    assert c["infeasible"] == c["refused"] + c["over_constraint"] + c["failed"]
    assert c["failed"] == sum(r["status"] == "diverged" for r in rows) > 0
    assert (c["rechecks"], c["fine_step"], c["convergence_check"]) == (3, 2, 1)
    assert first.computed == c["computed"] + c["rechecks_computed"]  # all that ran now
    text = op.format_counts(first)
    assert text.startswith(f"{len(rows)} evaluations = {c['computed']} computed now + 0 from "
                           f"the log + {c['refused']} refused before simulating "
                           f"({c['unreachable']} unreachable); {c['infeasible']} infeasible "
                           f"({c['refused']} refused, ")  # fmt: skip
    assert text.endswith("besides, 3 re-runs (2 at the fixed fine step, 1 convergence check "
                         "of the best point; 3 computed now, 0 from the log)")  # fmt: skip
    again = op.run_optimization(spec, tmp_path / "out", Serial(), progress=False).counts
    assert (again["computed"], again["from_log"], again["refused"]) == (
        0, c["computed"], c["refused"])  # fmt: skip
    assert again["rechecks_computed"] == 0 and again["rechecks"] == 3
    report = (tmp_path / "out" / "report.md").read_text()
    assert f"{len(rows)} evaluations = 0 computed now + {c['computed']} from the log" in report
    summary = json.loads((tmp_path / "out" / "optimization.json").read_text())
    assert summary["counts"] == again


def test_without_the_constraint_the_unconstrained_optimum(tmp_path):
    spec = _spec(tmp_path, constraints=(), popsize=4, maxiter=15)
    res = op.run_optimization(spec, tmp_path / "out", Serial(), progress=False)
    assert res.best["params"]["locomotion.step_length_m"] == pytest.approx(L_OPT, abs=0.02)
    assert res.best["objective"] == pytest.approx(100.0, abs=0.5)


def test_seeded_rerun_is_identical_and_resume_computes_nothing_twice(tmp_path):
    spec = _spec(tmp_path, popsize=4, maxiter=6)
    first = op.run_optimization(spec, tmp_path / "a", bk.LocalBackend(2, analytic),
                                progress=False)  # fmt: skip
    again = op.run_optimization(spec, tmp_path / "b", Serial(), progress=False)
    assert _evals(again) == _evals(first)  # same seed, other backend: the same search
    assert again.best["params"] == first.best["params"]
    assert again.best["objective"] == first.best["objective"]
    # interrupted after 17 simulations: 17 rows in the log (plus the refused ones)
    out = tmp_path / "c"
    cut = op.run_optimization(spec, out, Serial(stop_after=17), progress=False)
    assert cut.interrupted and cut.computed == 17
    logged = (out / "evaluations.jsonl").read_text().splitlines()
    simulated = [json.loads(line) for line in logged if '"unreachable"' not in line]
    assert len(simulated) == 17
    backend = Serial()
    resumed = op.run_optimization(spec, out, backend, progress=False)
    assert not resumed.interrupted
    assert _evals(resumed) == _evals(first)
    # exactly what the log lacked was simulated: no evaluation twice
    ran_total = sum(r["status"] != "unreachable" for r in first.evaluations)
    assert backend.calls == ran_total - 17 + 1  # and the best point's convergence check
    assert resumed.reused == len(logged)
    keys = [
        json.loads(line)["key"] for line in (out / "evaluations.jsonl").read_text().splitlines()
    ]
    assert len(keys) == len(set(keys)) == len(first.evaluations) + 1
    assert resumed.check == first.check


def test_ray_gives_the_same_evaluations(tmp_path, ray_local):
    spec = _spec(tmp_path, popsize=2, maxiter=2)
    local = op.run_optimization(spec, tmp_path / "local", Serial(), progress=False)
    ray = op.run_optimization(spec, tmp_path / "ray", bk.RayBackend(2, execute_fn=analytic),
                              progress=False)  # fmt: skip
    assert _evals(ray) == _evals(local)
    assert ray.best["params"] == local.best["params"]


def test_bad_optimisations_exit_2_naming_each_field(tmp_path, capsys):
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump({
        "variables": {"locomotion.duty_factor": [0.3, 1.2], "locomotion.nope": [0, 1],
                      "locomotion.foot_clearanse_m": [0.05, 0.1],
                      "locomotion.step_length_m": [1.0, 0.5],
                      "locomotion.gait": {"choice": ["wave", "trot"]}},
        "objective": "energy_J",
        "constraints": ["hip_error_z < 0.01", "speed <= 1", "hip_error_rms_z <= 0.01"],
        "algorithm": {"popsize": "many"}, "typo": 1,
    }))  # fmt: skip
    assert main(["optimize", str(f)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for field in ("variables.locomotion.duty_factor", "variables.locomotion.nope",
                  "variables.locomotion.step_length_m", "variables.locomotion.gait",
                  "objective.energy_J", "constraints[0]", "constraints[1]",
                  "algorithm.seed", "algorithm.popsize", "typo"):  # fmt: skip
        assert field in err, field
    assert "unknown index 'speed'" in err and "'trot'" in err
    assert "did you mean 'locomotion.foot_clearance_m'?" in err  # as a sweep suggests
    assert (
        "constraints[2]: unknown index 'hip_error_rms_z'; did you mean 'hip_error_rms_z_m'" in err
    )
    assert main(["optimize", str(tmp_path / "missing.yaml")]) == 2


def test_short_real_optimisation_from_the_cli(tmp_path, capsys):
    f = tmp_path / "real.yaml"
    f.write_text(yaml.safe_dump({
        "name": "real", "base": str(ROOT / "scenarios" / "paper_motor_ankle.yaml"),
        "set": {**SHORT, "simulation.duration_s": 1.0, "locomotion.step_length_m": 0.5},
        "variables": {"locomotion.duty_factor": [0.5, 0.7],
                      "locomotion.foot_clearance_m": [0.05, 0.15]},
        "objective": "energy_per_distance_J_m",
        "constraints": ["hip_error_rms_z_m <= 0.01", "saturated_fraction.hip <= 0.01"],
        "algorithm": {"seed": 0, "popsize": 2, "maxiter": 2},
        "confirm": {"dt_s": 1e-5},
    }))  # fmt: skip
    out = tmp_path / "out"
    assert main(["optimize", str(f), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "optimization.json").read_text())
    logged = len((out / "evaluations.jsonl").read_text().splitlines())
    n = summary["evaluations"]  # scipy's population: at least 5 points, 3 generations
    # and the fine-step re-runs of best and base, and the best point's convergence check
    assert 10 <= n <= 15 and logged == n + 3
    assert (f"{n} evaluations = {n} computed now + 0 from the log + 0 refused before "
            "simulating; " in printed)  # fmt: skip
    assert ("besides, 3 re-runs (2 at the fixed fine step, 1 convergence check of the best "
            "point; 3 computed now, 0 from the log)" in printed)  # fmt: skip
    best, base = summary["best"], summary["base"]
    assert best["objective"] <= base["objective"]  # the base is in the first generation
    assert best["indices"]["hip_error_rms_z_m"] <= 0.01
    fine = summary["confirm"]["best"]
    assert fine["params"] == best["params"] and fine["key"] != best["key"]
    assert fine["objective"] == pytest.approx(best["objective"], rel=0.02)
    assert load_scenario(out / "best.yaml").locomotion.duty_factor == pytest.approx(
        best["params"]["locomotion.duty_factor"])  # fmt: skip
    # the indices of a real run are the names the file was checked against
    row = json.loads((out / "evaluations.jsonl").read_text().splitlines()[0])
    assert set(row["metrics"]) == set(op.metric_names())
    # a second time without --resume is refused (exit 2), with it nothing is recomputed
    assert main(["optimize", str(f), "--out", str(out), "--quiet"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["optimize", str(f), "--out", str(out), "--quiet", "--resume"]) == 0
    printed = capsys.readouterr().out
    assert f"{n} evaluations = 0 computed now + {n} from the log + 0 refused" in printed
    assert "; 0 computed now, 3 from the log)" in printed


def test_shipped_optimizations_load():
    for name, ankle in (("min_energy_gait", "motor"), ("min_energy_gait_passive", "passive")):
        spec = op.load_optimization(ROOT / "optimizations" / f"{name}.yaml")
        assert spec.base_tree["ankle"]["mode"] == ankle
        assert spec.parameters == [
            "locomotion.duty_factor",
            "locomotion.step_length_m",
            "locomotion.body_height_m",
            "locomotion.foot_clearance_m",
        ]
        assert spec.x0() == [0.5, 1.0, 0.9, 0.1]  # the paper's Table 2 gait is searched from


def test_readme_example_is_the_shipped_file():
    text = (ROOT / "README.md").read_text()
    block = text.split("# optimizations/min_energy_gait.yaml (shipped")[1].split("```")[0]
    snippet = yaml.safe_load(block.split("\n", 1)[1])
    shown = op.optimization_from_dict(snippet, ROOT / "optimizations", "README")
    shipped = op.load_optimization(ROOT / "optimizations" / "min_energy_gait.yaml")
    for attr in ("name", "variables", "objective", "constraints", "seed", "settings",
                 "confirm_dt_s", "base_tree"):  # fmt: skip
        assert getattr(shown, attr) == getattr(shipped, attr), attr


def gait_analytic(job):
    """Indices from a choice (the gait) and a whole number (skip_cycles): the optimum is
    equal_phase_half_cycle with skip_cycles = 2, beta = 0.62."""
    scn = job["scenario"]
    gait = {"wave": 30.0, "equal_phase_half_cycle": 0.0, "equal_phase_full_cycle": 10.0}
    skip = scn["simulation"]["skip_cycles"]
    assert isinstance(skip, int)
    energy = (100.0 + gait[scn["locomotion"]["gait"]] + 5.0 * (skip - 2) ** 2
              + 1000.0 * (scn["locomotion"]["duty_factor"] - B_OPT) ** 2)  # fmt: skip
    return {"index": job["index"], "key": job["key"], "error": "", "wall_s": 0.0,
            "status": "ok", "metrics": {"energy_per_distance_J_m": energy}}  # fmt: skip


def test_choice_and_integer_variables(tmp_path):
    gaits = ["wave", "equal_phase_half_cycle", "equal_phase_full_cycle"]
    spec = op.optimization_from_dict({
        "set": dict(SHORT),
        "variables": {"locomotion.gait": {"choice": gaits},
                      "simulation.skip_cycles": {"bounds": [0, 4], "integer": True},
                      "locomotion.duty_factor": [0.5, 0.75]},
        "objective": {"energy_per_distance_J_m": 2.0},  # a weighted sum
        "algorithm": {"seed": 1, "popsize": 5, "maxiter": 15}, "confirm": False,
    })  # fmt: skip
    assert spec.x0() == [0.0, 1.0, 0.5]  # wave, skip 1, beta 0.5: the defaults
    res = op.run_optimization(spec, tmp_path / "out", Serial(gait_analytic), progress=False)
    best = res.best["params"]
    assert best["locomotion.gait"] == "equal_phase_half_cycle"
    assert best["simulation.skip_cycles"] == 2
    assert best["locomotion.duty_factor"] == pytest.approx(B_OPT, abs=0.02)
    assert res.best["objective"] == pytest.approx(200.0, abs=1.0)  # 2 x 100
    seen = {r["locomotion.gait"] for r in res.evaluations}
    assert seen == set(gaits)
    assert all(isinstance(r["simulation.skip_cycles"], int) for r in res.evaluations)
    assert all(0 <= r["simulation.skip_cycles"] <= 4 for r in res.evaluations)


@settings(max_examples=60, deadline=None)
@given(lo=st.floats(-1e3, 1e3), width=st.floats(1e-3, 1e3), t=st.floats(0, 1),
       limit=st.floats(-10, 10), value=st.floats(-100, 100))  # fmt: skip
def test_variables_map_into_their_range_and_violations_have_the_right_sign(
    lo, width, t, limit, value
):
    hi = lo + width
    x = lo + t * width
    var = op.Variable("a.b", "float", lo, hi)
    assert var.value(x) == x and var.coordinate(var.value(x)) == x
    ints = op.Variable("a.b", "int", math.floor(lo), math.floor(lo) + 3)
    v = ints.value(ints.low - 0.49 + t * 3.98)  # scipy's integral range: [low - 0.5, high + 0.5]
    assert isinstance(v, int) and ints.low <= v <= ints.high and ints.coordinate(v) == v
    for c in (op.Constraint("i", "<=", limit), op.Constraint("i", ">=", limit)):
        ok = value <= limit if c.op == "<=" else value >= limit
        assert (c.violation(value) <= 0) == ok
    assert op.Constraint("i", "<=", limit).violation(math.nan) == op.FAILED_VIOLATION


def test_cli_interrupted_then_resumed_computes_only_the_rest(tmp_path, terminate_after):
    f = tmp_path / "o.yaml"
    f.write_text(yaml.safe_dump({
        "name": "o", "set": {**SHORT, "locomotion.step_length_m": 0.25},
        "variables": {"locomotion.duty_factor": [0.5, 0.7]},
        "objective": "energy_per_distance_J_m",
        "algorithm": {"seed": 0, "popsize": 5, "maxiter": 3}, "confirm": False,
    }))  # fmt: skip
    out = tmp_path / "out"
    args = ["optimize", str(f), "--out", str(out), "--workers", "1", "--quiet"]
    log = out / "evaluations.jsonl"
    assert "--resume" in terminate_after(args, log, 2)
    before = log.read_text().count("\n")
    cmd = [sys.executable, "-m", "hexapod.cli", *args, "--resume"]
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    after = log.read_text().count("\n")
    assert after > before  # the interruption came before the end
    # the search's points now and from the log; the best point's convergence check apart
    assert (f" = {after - before - 1} computed now + {before} from the log + 0 refused "
            in again.stdout)  # fmt: skip
    assert "besides, 1 re-run (0 at the fixed fine step, 1 convergence check" in again.stdout


def test_the_fine_step_rerun_drops_what_only_error_control_reads(tmp_path):
    """The confirm run steps fixed at confirm.dt_s: a base scenario that sets the error
    control's simulation.min_step_s or event_precision_s still gives a valid scenario
    (the fixed step refuses both), with the rest of the base kept."""
    from hexapod.scenario import Scenario

    opt = _spec(tmp_path, confirm={"dt_s": 1e-5},
                set={**dict(SHORT), "simulation.min_step_s": 2.5e-7,
                     "simulation.event_precision_s": 5e-6})  # fmt: skip
    assert opt.base_tree["simulation"]["min_step_s"] == 2.5e-7
    point = {"locomotion.duty_factor": 0.6, "locomotion.step_length_m": 0.8,
             "locomotion.body_height_m": 0.9}  # fmt: skip
    fine = Scenario.model_validate(op._fine_tree(opt, point))
    assert fine.simulation.stepping == "fixed" and fine.simulation.dt_s == 1e-5
    assert fine.simulation.min_step_s is None and fine.simulation.event_precision_s is None
    assert fine.locomotion.duty_factor == 0.6
