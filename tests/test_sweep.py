"""Sweeps: expansion, value specs, resume, failing runs, killed workers, backends agree."""

from __future__ import annotations

import functools
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod.cli import main
from hexapod.studies import backend as bk
from hexapod.studies import sweep as sw

ROOT = Path(__file__).resolve().parents[1]
SHORT = {"simulation.duration_s": 0.2, "output.rerun": False, "output.mcap": False}


def _sweep(tmp_path, name="t", **sections):
    f = tmp_path / f"{name}.yaml"
    f.write_text(yaml.safe_dump({"name": name, "set": dict(SHORT), **sections}))
    return sw.load_sweep(f)


@settings(max_examples=20, deadline=None)
@given(
    a=st.lists(st.sampled_from([1.0, 2.0, 3.0, 5.0, 10.0]), min_size=1, max_size=3, unique=True),
    b=st.lists(st.sampled_from([0.5, 1.0, 2.5]), min_size=1, max_size=3, unique=True),
    z=st.integers(1, 3),
    samples=st.integers(0, 3),
)
def test_runs_are_grid_times_zip_times_samples(a, b, z, samples):
    data = {"name": "p", "grid": {"ankle.stiffness_Nm_rad": a, "ankle.damping_Nms_rad": b},
            "zip": {"control.kp[0]": [7000 + 100 * i for i in range(z)],
                    "control.kd[0]": [50 + i for i in range(z)]}}  # fmt: skip
    if samples:
        data["random"] = {"samples": samples, "seed": 4,
                          "parameters": {"control.kp[1]": {"uniform": [400, 600]}}}  # fmt: skip
    spec = sw.sweep_from_dict(data)
    assert len(spec.runs) == len(a) * len(b) * z * max(samples, 1)
    combos = {tuple(r.params[p] for p in spec.parameters) for r in spec.runs}
    assert len(combos) == len(spec.runs)  # each combination once
    assert len({r.key for r in spec.runs}) == len(spec.runs)  # distinct scenarios, keys
    for r in spec.runs:  # the values reach the scenario, list elements included
        assert r.scenario.ankle.stiffness_Nm_rad == r.params["ankle.stiffness_Nm_rad"]
        assert r.scenario.control.kp[0] == r.params["control.kp[0]"]
        assert r.scenario.control.kp[2] == 100.0  # the other elements untouched
        if samples:
            assert 400 <= r.scenario.control.kp[1] <= 600
    if samples:  # the same seed draws the same values
        again = sw.sweep_from_dict(data)
        assert [r.key for r in again.runs] == [r.key for r in spec.runs]


def test_value_specs_and_yaml_numbers(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("grid:\n  ankle.stiffness_Nm_rad: {geomspace: [1e-1, 1e+3, 5]}\n"
                 "  ankle.damping_Nms_rad: {linspace: [1, 2, 3]}\n")  # fmt: skip
    spec = sw.load_sweep(f)  # YAML 1.1 reads 1e-1 as a string: still a number here
    assert spec.name == "s" and len(spec.runs) == 15
    assert spec.grid["ankle.stiffness_Nm_rad"] == pytest.approx([0.1, 1, 10, 100, 1000])
    assert spec.grid["ankle.damping_Nms_rad"] == [1.0, 1.5, 2.0]


def test_bad_sweeps_name_every_problem(tmp_path):
    with pytest.raises(sw.SweepError) as err:
        sw.sweep_from_dict({"grid": {"ankle.stiffness_Nm_rad": {"linspace": [0, "x", 3]},
                                     "ankle.nope": [1]},
                            "zip": {"control.kp[0]": [1, 2], "control.kd[0]": [1]},
                            "typo": 1})  # fmt: skip
    paths = [p for p, _, _ in err.value.problems]
    assert "grid.ankle.stiffness_Nm_rad.linspace[1]" in paths
    assert "zip" in paths and "typo" in paths
    with pytest.raises(sw.SweepError, match="no such scenario field"):
        sw.sweep_from_dict({"grid": {"ankle.nope": [1, 2]}})
    with pytest.raises(sw.SweepError, match="greater than or equal to 0"):
        sw.sweep_from_dict({"grid": {"ankle.stiffness_Nm_rad": [-1.0]}})  # scenario checks
    assert main(["sweep", str(tmp_path / "missing.yaml")]) == 2


def _metrics(rows):
    drop = {"wall_s", "attempts"}
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


def test_local_sweep_resumes_and_records_a_failing_run(tmp_path):
    # run 1: a spine spring far too stiff for the 1e-4 s step: it diverges
    spec = _sweep(tmp_path, grid={"robot.body_stiffness_x_N_m": [1e5, 1e12, 2e5]},
                  set={**SHORT, "simulation.dt_s": 1e-4})  # fmt: skip
    out = tmp_path / "out"
    res = sw.run_sweep(spec, out, bk.LocalBackend(2), progress=False)
    assert (res.computed, res.skipped) == (3, 0)
    assert [r["status"] for r in res.rows] == ["ok", "diverged", "ok"]
    assert "diverged at t =" in res.rows[1]["error"]
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["robot.body_stiffness_x_N_m"] for r in table] == [1e5, 1e12, 2e5]
    assert table[0]["energy_per_distance_J_m"] > 0 and table[1]["energy_per_distance_J_m"] is None
    assert (out / "results.csv").read_text().count("\n") == 4
    assert (out / "plot_robot.body_stiffness_x_N_m.png").exists()
    # a pandas user finds the vocabulary's names and units in the parquet file
    pd = pytest.importorskip("pandas")
    df = pd.read_parquet(out / "results.parquet")
    units = df.attrs["units"]
    assert units["robot.body_stiffness_x_N_m"] == "N/m" and units["wall_s"] == "s"
    assert units["energy_per_distance_J_m"] == "J/m" and units["saturated_fraction.hip"] == ""
    assert str(pq.read_schema(out / "results.parquet").field("touchdowns.L1").type) == "int64"
    assert "window_s.start" in df.columns and "window_s.1" not in df.columns
    # the same sweep again: nothing is computed twice
    again = sw.run_sweep(spec, out, bk.LocalBackend(2), progress=False)
    assert (again.computed, again.skipped) == (0, 3)
    assert _metrics(again.rows) == _metrics(res.rows)
    # a lost row (say, a run killed with the machine) is computed again, alone
    lines = (out / "results.jsonl").read_text().splitlines()
    (out / "results.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][:40])  # torn
    third = sw.run_sweep(spec, out, bk.LocalBackend(1), progress=False)
    assert (third.computed, third.skipped) == (1, 2)
    assert _metrics(third.rows) == _metrics(res.rows)  # one worker or two: the same numbers


def killer(markers, job):
    """Dies (SIGKILL) while running: run 1 on its first attempt only, run 2 always."""
    marker = Path(markers) / f"{job['index']}"
    if job["index"] == 2 or (job["index"] == 1 and not marker.exists()):
        marker.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return bk.execute(job)


def test_a_killed_worker_costs_only_its_run(tmp_path):
    spec = _sweep(tmp_path, grid={"ankle.stiffness_Nm_rad": [1.0, 2.0, 3.0, 4.0]})
    backend = bk.LocalBackend(2, functools.partial(killer, str(tmp_path)))
    res = sw.run_sweep(spec, tmp_path / "out", backend, progress=False)
    by_index = {r["index"]: r for r in res.rows}
    assert [by_index[i]["status"] for i in range(4)] == ["ok", "ok", "died", "ok"]
    assert [by_index[i]["attempts"] for i in range(4)] == [1, 2, 2, 1]
    assert "exit code -9" in by_index[2]["error"]


def test_cli_sweep_interrupted_then_resumed(tmp_path, terminate_after):
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump({"name": "s", "set": {**SHORT, "simulation.duration_s": 0.6},
                                 "grid": {"ankle.stiffness_Nm_rad": [1, 2, 3, 4]}}))  # fmt: skip
    out = tmp_path / "out"
    args = ["sweep", str(f), "--out", str(out), "--workers", "1", "--quiet"]
    err = terminate_after(args, out / "results.jsonl", 1)
    assert "run the same command again to resume" in err
    done = len(pq.read_table(out / "results.parquet"))
    assert 1 <= done < 4
    cmd = [sys.executable, "-m", "hexapod.cli", *args]
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"({4 - done} computed now, {done} already done)" in again.stdout
    assert len(pq.read_table(out / "results.parquet")) == 4


def test_shipped_sweeps_expand():
    k3 = sw.load_sweep(ROOT / "sweeps" / "passive_ankle_k3_b3.yaml")
    assert len(k3.runs) == 27 and all(r.scenario.ankle.mode == "passive" for r in k3.runs)
    assert sorted({r.params["ankle.stiffness_Nm_rad"] for r in k3.runs}) == [
        0, 0.1, 0.5, 1, 3, 5, 10, 100, 1000]  # fmt: skip
    gains = sw.load_sweep(ROOT / "sweeps" / "hip_knee_gains.yaml")
    assert len(gains.runs) == 4 * 3 * 3
    assert {r.scenario.control.kp[1] for r in gains.runs} == {250.0, 500.0, 1000.0}


def test_ray_missing_is_a_usage_error(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)
    assert main(["sweep", str(ROOT / "sweeps" / "hip_knee_gains.yaml"), "--backend", "ray"]) == 2
    assert "pip install 'hexapod[ray]'" in capsys.readouterr().err


def test_ray_and_local_give_identical_tables(tmp_path, ray_local):
    spec = _sweep(tmp_path, grid={"ankle.stiffness_Nm_rad": [0.5, 50.0]},
                  zip={"control.kp[0]": [7000, 9000]})  # fmt: skip
    local = sw.run_sweep(spec, tmp_path / "local", bk.LocalBackend(2), progress=False)
    ray = sw.run_sweep(spec, tmp_path / "ray", bk.RayBackend(2), progress=False)
    assert [r["status"] for r in ray.rows] == ["ok"] * 4
    assert _metrics(ray.rows) == _metrics(local.rows)
    assert all(math.isfinite(r["energy_per_distance_J_m"]) for r in ray.rows)


def test_ray_worker_killed_is_retried_then_recorded(tmp_path, ray_local):
    spec = _sweep(tmp_path, grid={"ankle.stiffness_Nm_rad": [1.0, 2.0, 3.0]})
    backend = bk.RayBackend(2, execute_fn=functools.partial(killer, str(tmp_path)))
    res = sw.run_sweep(spec, tmp_path / "out", backend, progress=False)
    status = {r["index"]: r["status"] for r in res.rows}
    assert status == {0: "ok", 1: "ok", 2: "died"}, [r["error"] for r in res.rows]
    assert json.loads((tmp_path / "out" / "sweep.json").read_text())["name"] == "t"
