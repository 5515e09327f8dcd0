"""Command line: outputs of `hexapod run`, `hexapod model`, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from hexapod.cli import main
from hexapod.observers.outputs import read_timeseries
from hexapod.plant.model import build_mjcf
from hexapod.scenario import ScenarioError, load_scenario, scenario_from_dict
from hexapod.sim import timeseries_columns
from tests.conftest import scenario

SHORT = ["--set", "simulation.duration_s=0.05", "--set", "simulation.dt_s=1e-5"]


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "hexapod.cli", *args], capture_output=True,
                          text=True, cwd=cwd)  # fmt: skip


def test_help_lists_the_commands():
    out = _cli("--help")
    assert out.returncode == 0
    for command in ("run", "compare", "validate", "schema", "model", "view", "sweep", "bench"):
        assert command in out.stdout


def test_run_writes_scenario_metrics_and_timeseries(tmp_path):
    out = tmp_path / "run"
    assert main(["run", *SHORT, "--quiet", "--out", str(out)]) == 0
    resolved = load_scenario(out / "scenario.yaml")
    assert resolved.simulation.duration_s == 0.05 and resolved.simulation.dt_s == 1e-5
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["simulated_s"] == pytest.approx(0.05)
    assert metrics["fine_steps"] < metrics["steps"] < 5000  # adaptive: 1e-4 s away from contact
    assert not (out / "timeseries.csv").exists()  # the default: Parquet
    columns, data = read_timeseries(out / "timeseries.parquet")
    assert columns == timeseries_columns(6)
    assert columns[:4] == ("t_s", "L1.hip.x_m", "L1.hip.z_m", "L1.hip.x_des_m")
    assert data.shape == (50, len(columns))  # duration x rate samples
    np.testing.assert_allclose(data[:, 0], np.arange(50) * 1e-3, atol=1e-12)


def test_timeseries_parquet_and_csv_hold_the_same_samples(tmp_path):
    """output.timeseries: csv writes the same samples to 10 significant digits; the Parquet
    file carries the resolved scenario; pandas reads both with the same names."""
    import pyarrow.parquet as pq

    a, b = tmp_path / "parquet", tmp_path / "csv"
    assert main(["run", *SHORT, "--quiet", "--no-record", "--out", str(a)]) == 0
    assert main(["run", *SHORT, "--quiet", "--no-record", "--out", str(b),
                 "--set", "output.timeseries=csv"]) == 0  # fmt: skip
    assert not (b / "timeseries.parquet").exists()
    ca, da = read_timeseries(a / "timeseries.parquet")
    cb, db = read_timeseries(b / "timeseries.csv")
    assert ca == cb and da.shape == db.shape == (50, len(ca))
    np.testing.assert_allclose(db, da, rtol=1e-9, atol=1e-300)
    assert not np.array_equal(db, da)  # the CSV's 10 digits are not the full doubles
    meta = pq.read_metadata(a / "timeseries.parquet").metadata
    embedded = yaml.safe_load(meta[b"hexapod.scenario"].decode())
    assert embedded == yaml.safe_load((a / "scenario.yaml").read_text())
    schema = pq.read_schema(a / "timeseries.parquet")
    assert schema.field("L3.toe.fz_N").metadata[b"unit"] == b"N"
    assert schema.field("L1.hip.q_rad").metadata[b"unit"] == b"rad"
    pd = pytest.importorskip("pandas")
    df = pd.read_parquet(a / "timeseries.parquet")
    assert tuple(df.columns) == ca and np.array_equal(df.to_numpy(), da, equal_nan=True)
    assert df.attrs["units"]["L2.heel.depth_m"] == "m" and df.attrs["units"]["t_s"] == "s"


def test_timeseries_columns_hold_what_their_names_say(tmp_path):
    """Forward kinematics of the logged joint angles from the logged hip gives the logged
    heel and toe; planned angles give the planned toe; contact flags match the forces."""
    from hexapod.planner.kinematics import forward

    out = tmp_path / "run"
    assert main(["run", *SHORT, "--quiet", "--no-record", "--out", str(out)]) == 0
    columns, data = read_timeseries(out / "timeseries.parquet")
    pd = pytest.importorskip("pandas")  # as a pandas user reads it: the same names
    df = pd.read_parquet(out / "timeseries.parquet")
    assert tuple(df.columns) == columns and np.array_equal(df.to_numpy(), data, equal_nan=True)
    col = lambda name: data[:, columns.index(name)]  # noqa: E731
    for leg in (1, 4):
        p = f"L{leg}."
        for k in (0, 17, 49):
            at = lambda name: col(p + name)[k]  # noqa: B023, E731
            xt, zt, xa, za = forward(
                at("hip.q_rad"), at("knee.q_rad"), at("ankle.q_rad"), 0.5, 0.5, 0.1
            )
            hx, hz = at("hip.x_m"), at("hip.z_m")
            np.testing.assert_allclose(
                [hx + xt, hz + zt], [at("toe.x_m"), at("toe.z_m")], atol=1e-8
            )
            np.testing.assert_allclose(
                [hx + xa, hz + za], [at("heel.x_m"), at("heel.z_m")], atol=1e-8
            )
            xt, zt, _, _ = forward(
                at("hip.q_des_rad"), at("knee.q_des_rad"), at("ankle.q_des_rad"), 0.5, 0.5, 0.1
            )
            hx, hz = at("hip.x_des_m"), at("hip.z_des_m")
            np.testing.assert_allclose(
                [hx + xt, hz + zt], [at("toe.x_des_m"), at("toe.z_des_m")], atol=1e-8
            )
        for pt in ("heel", "toe"):
            pushing = col(p + f"{pt}.contact") > 0
            assert np.all(col(p + f"{pt}.fz_N")[pushing] > 0)
            assert np.all(col(p + f"{pt}.fz_N")[~pushing] == 0)
            assert np.all(col(p + f"{pt}.depth_m")[pushing] > -1e-4)


def test_model_command_writes_the_builders_mjcf(tmp_path):
    f = tmp_path / "m.xml"
    assert main(["model", "--set", "robot.legs=4", "--out", str(f)]) == 0
    assert f.read_text() == build_mjcf(scenario("robot.legs=4"))


def test_bad_values_are_all_reported_with_exit_2_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"locomotion": {"duty_factor": 1.5, "gait": "gallop"},
                                   "robot": {"thigh_length_m": -1}, "simulation":
                                   {"dt_s": 0}, "typo": 1}))  # fmt: skip
    out = _cli("run", str(bad))
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    for path in ("locomotion.duty_factor", "locomotion.gait", "robot.thigh_length_m",
                 "simulation.dt_s", "typo"):  # fmt: skip
        assert path in out.stderr
    assert "1.5" in out.stderr and "unknown key" in out.stderr


def test_out_of_reach_plan_is_refused_before_the_run(tmp_path):
    out = _cli("run", "--set", "locomotion.body_height_m=0.99", "--out", str(tmp_path / "r"))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "out of reach: leg" in out.stderr and "t = " in out.stderr
    assert not (tmp_path / "r").exists()


def test_divergence_is_named_and_keeps_the_outputs(tmp_path):
    # a spine spring far too stiff for the step (MuJoCo integrates it explicitly; the joint
    # laws and the soil are implicit and would not blow up): the state diverges at once
    out = _cli("run", "--set", "robot.body_stiffness_x_N_m=1e12",
               "--set", "simulation.dt_s=1e-4", "--set", "simulation.duration_s=0.5",
               "--quiet", "--out", str(tmp_path / "r"))  # fmt: skip
    assert out.returncode == 3, out.stderr
    assert "diverged at t =" in out.stderr and "Traceback" not in out.stderr
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["status"] == "diverged"
    columns, data = read_timeseries(tmp_path / "r" / "timeseries.parquet")
    assert data.shape[0] >= 1 and data[:, 0].max() <= metrics["simulated_s"]


def test_yaml_numbers_written_as_strings_are_read_as_numbers(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("simulation:\n  dt_s: 1e-5\n  duration_s: 2e-1\n")  # YAML 1.1: strings
    scn = load_scenario(f)
    assert scn.simulation.dt_s == 1e-5 and scn.simulation.duration_s == pytest.approx(0.2)


def test_run_summary_says_when_the_window_holds_the_start_transient(tmp_path, capsys):
    """A run shorter than skip_cycles + 1 gait cycles takes its metrics from t = 0: the
    summary says so (it used to be silent); a long enough run has no such note. The wall
    time and real-time factor exclude loading the compiled loop (startup_s)."""
    import json

    from hexapod.cli import main

    note = "the metrics include the start transient; simulate at least 2 s"
    for duration, noted in ((1.0, True), (2.0, False)):
        out = tmp_path / f"d{duration:g}"
        args = ["run", "--no-record", "--quiet", "--out", str(out)]
        assert main([*args, "--set", f"simulation.duration_s={duration}"]) == 0
        said = capsys.readouterr().out
        assert (note in said) is noted, said
        m = json.loads((out / "metrics.json").read_text())
        assert m["window_s"][0] == (0.0 if noted else 1.0)
        assert 0.0 <= m["startup_s"] and m["real_time_factor"] == duration / m["wall_s"]


def test_quiet_run_says_nothing_on_stderr_and_view_points_to_recover(tmp_path, capsys):
    from hexapod.cli import main

    out = tmp_path / "r"
    assert main(["run", "--quiet", "--no-record", "--out", str(out),
                 "--set", "simulation.duration_s=0.05"]) == 0  # fmt: skip
    assert capsys.readouterr().err == ""  # --quiet: no header line, no progress
    assert main(["view", str(out)]) == 2  # no run.rrd: the CSV can rebuild it
    err = capsys.readouterr().err
    assert "no recording at" in err and f"hexapod recover {out}" in err


def test_validate_checks_sweep_and_optimisation_files_as_their_commands_do(tmp_path):
    from pathlib import Path

    from hexapod.studies.optimize import load_optimization
    from hexapod.studies.sweep import load_sweep

    root = Path(__file__).resolve().parents[1]
    sweep, opt = (
        root / "sweeps" / "passive_ankle_k3_b3.yaml",
        root / "optimizations" / "min_energy_gait.yaml",
    )
    out = _cli("validate", str(sweep), str(opt))
    assert out.returncode == 0 and out.stderr == "", out.stderr
    runs = len(load_sweep(sweep).runs)
    spec = load_optimization(opt)
    assert (
        f"{sweep}: ok (sweep passive_ankle_k3_b3: {runs} runs of ankle.stiffness_Nm_rad, "
        in out.stdout
    )
    assert f"`hexapod sweep {sweep} --list` lists its runs" in out.stdout
    assert (
        f"{opt}: ok (optimisation min_energy_gait: minimise {spec.objective_text} over "
        in out.stdout
    )
    assert f"{len(spec.constraints)} constraints; `hexapod optimize {opt}` runs it)" in out.stdout
    # a sweep with a run out of reach is valid: that run is a result ("unreachable")
    bad = tmp_path / "far.yaml"
    bad.write_text("grid:\n  locomotion.body_height_m: [0.5, 0.99]\n")
    out = _cli("validate", str(bad))
    assert out.returncode == 0 and "1 of them out of reach" in out.stdout, out.stderr
    assert "run 1: locomotion: planned pose out of reach" in out.stdout
    # an invalid one: refused with the run, and the command to use
    bad.write_text("grid:\n  locomotion.duty_factor: [0.5, 1.7]\n")
    out = _cli("validate", str(bad))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert f"{bad}: invalid sweep {bad}:\n  run 1 " in out.stderr
    assert f"({bad} is a sweep file, checked as one; `hexapod sweep {bad} --list`" in out.stderr
    assert "unknown key 'grid'" not in out.stderr
    bad.write_text("grid:\n  ankle.stiffness_Nm_rad: [0, 1]\n  ankle.stiffness_Nm_rad: [2]\n")
    out = _cli("validate", str(bad))  # a duplicate key: still known as a sweep file
    assert out.returncode == 2 and f"{bad}: invalid sweep {bad}:" in out.stderr, out.stderr
    bad.write_text("variables: {locomotion.duty_factor: [0.5, 1.7]}\nobjective: nothing\n")
    out = _cli("validate", str(bad))
    assert out.returncode == 2 and f"{bad}: invalid optimisation {bad}:\n" in out.stderr
    assert "variables.locomotion.duty_factor" in out.stderr and "objective.nothing" in out.stderr
    assert f"({bad} is an optimisation file, checked as one; `hexapod optimize {bad}`" in out.stderr
    # a scenario section makes it a scenario: grid: is then a typo of ground:
    bad.write_text("robot: {legs: 6}\ngrid: {mu: 1}\n")
    out = _cli("validate", str(bad))
    assert out.returncode == 2 and "unknown key 'grid'" in out.stderr
    assert "did you mean 'ground'?" in out.stderr


def test_a_parquet_time_series_of_several_row_groups_holds_every_sample(tmp_path, monkeypatch):
    """More samples than a row group holds (PARQUET_ROW_GROUP, made smaller here): full
    groups and a partial one, in order, equal to the CSV's samples to its 10 digits."""
    import pyarrow.parquet as pq

    from hexapod.observers import outputs

    monkeypatch.setattr(outputs, "PARQUET_ROW_GROUP", 4096)
    common = ["--set", "simulation.duration_s=0.9", "--set", "output.rate_hz=10000",
              "--set", "output.scene_rate_hz=100", "--quiet", "--no-record"]  # fmt: skip
    assert main(["run", *common, "--out", str(tmp_path / "p")]) == 0
    assert main(["run", *common, "--out", str(tmp_path / "c"),
                 "--set", "output.timeseries=csv"]) == 0  # fmt: skip
    meta = pq.read_metadata(tmp_path / "p" / "timeseries.parquet")
    assert meta.num_rows == 9000
    assert [meta.row_group(k).num_rows for k in range(meta.num_row_groups)] == [4096, 4096, 808]
    _, p = read_timeseries(tmp_path / "p" / "timeseries.parquet")
    _, c = read_timeseries(tmp_path / "c" / "timeseries.csv")
    np.testing.assert_allclose(p[:, 0], np.arange(9000) * 1e-4, atol=1e-12)
    np.testing.assert_allclose(c, p, rtol=1e-9, atol=1e-300)


def test_an_unknown_option_of_a_command_prints_its_usage_and_the_nearest(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--sett", "simulation.duration_s=1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: hexapod run [-h] [--set SECTION.KEY=VALUE]")
    assert err.rstrip().endswith(
        "hexapod run: error: unrecognized arguments: --sett; did you mean --set?"
    )


def test_a_unicode_name_runs_end_to_end(tmp_path, monkeypatch):
    """Letters are letters (issue 25, 13): the run folder, scenario.yaml, the Parquet file's
    scenario and the recording carry the name as written; its decomposed spelling (macOS
    file names) is read in composed form."""
    import pyarrow.parquet as pq

    monkeypatch.chdir(tmp_path)
    assert main(["run", *SHORT, "--quiet", "--set", "name=marcha_ra\u0301pida"]) == 0
    (out,) = (tmp_path / "runs").iterdir()
    assert out.name.startswith("marcha_rápida-") and len(out.name) == len("marcha_rápida-") + 15
    assert load_scenario(out / "scenario.yaml").name == "marcha_rápida"
    meta = pq.read_metadata(out / "timeseries.parquet").metadata
    assert yaml.safe_load(meta[b"hexapod.scenario"].decode())["name"] == "marcha_rápida"
    from rerun.chunk import RrdReader

    names = [row[0] for ch in RrdReader(out / "run.rrd").stream()
             if str(ch.entity_path) == "/__properties"
             and "RecordingInfo:name" in (rb := ch.to_record_batch()).schema.names
             for row in rb.column("RecordingInfo:name").to_pylist()]  # fmt: skip
    assert len(names) == 1 and names[0].startswith("marcha_rápida 2")  # the recording's name
    assert main(["model", "--set", "name=Ωμέγα", "--out", str(tmp_path / "m.xml")]) == 0


@pytest.mark.parametrize(("name", "why"), [
    ("a/b", "'/' is none of these"),
    ("a b", "U+0020 (SPACE) is none of these"),
    ("x\u202etxt", "U+202E (RIGHT-TO-LEFT OVERRIDE) is none of these"),
    ("a\tb", "U+0009 is none of these"),
    ("_x", "it starts with '_'"),
    ("日" * 65, "at most 64 characters"),
])  # fmt: skip
def test_a_name_that_a_folder_cannot_hold_is_refused(name, why):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({"name": name})
    ((path, _, msg),) = err.value.problems
    assert path == "name" and msg.startswith("must be a slug: letters, digits (of any script)")
    assert why in msg


def _a_run(folder):
    folder.mkdir(parents=True)
    (folder / "scenario.yaml").write_text("{}\n")
    (folder / "run.rrd").write_bytes(b"")  # view checks that it is there, the viewer reads it
    return folder


def test_view_of_a_missing_run_folder_names_the_nearest_runs(tmp_path, monkeypatch, capsys):
    runs = tmp_path / "runs"
    _a_run(runs / "paper_motor_ankle-20261222-101010")
    _a_run(runs / "plain_pd-20261222-111111")
    (runs / "notes").mkdir()  # not a run: never suggested
    assert main(["view", str(runs / "paper_motor_ankle-2026122")]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"hexapod: error: no run folder {runs / 'paper_motor_ankle-2026122'}; nearest "
        f"run folders: {runs / 'paper_motor_ankle-20261222-101010'}\n"
    )
    monkeypatch.chdir(tmp_path)  # a name without its folder is looked for in runs/ too
    assert main(["view", "plain_pd-20261222-11111"]) == 2
    assert capsys.readouterr().err.endswith(
        f"nearest run folders: {Path('runs') / 'plain_pd-20261222-111111'}\n"
    )
    assert main(["view", str(runs / "zzz")]) == 2  # nothing near: the latest runs
    assert "no run folder" in (err := capsys.readouterr().err) and "the latest runs in" in err
    assert "plain_pd-20261222-111111" in err and "notes" not in err
    assert main(["view", str(tmp_path / "none" / "x")]) == 2
    assert capsys.readouterr().err == (
        f"hexapod: error: no run folder {tmp_path / 'none' / 'x'}; {tmp_path / 'none'}/ does "
        "not exist either (`hexapod run` writes each run to runs/<name>-<time>/)\n"
    )


def test_view_without_a_display_advises_the_web_viewer_and_spawns_nothing(
    tmp_path, monkeypatch, capsys
):
    import subprocess

    run = _a_run(tmp_path / "r")
    called = []
    monkeypatch.setattr(subprocess, "call", lambda cmd: called.append(cmd) or 0)
    monkeypatch.setattr(sys, "platform", "linux")
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    assert main(["view", str(run)]) == 2 and called == []
    err = capsys.readouterr().err
    assert "no display to open the viewer's window on (neither DISPLAY nor WAYLAND_DISPLAY" in err
    assert f"`hexapod view --web {run}` serves the recording to a web browser" in err
    monkeypatch.setenv("DISPLAY", ":0")  # a display: the native viewer is spawned
    assert main(["view", str(run)]) == 0 and called[0][1:] == [str(run / "run.rrd")]


def test_view_web_serves_the_recordings_and_prints_the_address(tmp_path, monkeypatch, capsys):
    import socket
    import subprocess
    from urllib.parse import unquote

    a, b = _a_run(tmp_path / "a"), _a_run(tmp_path / "b")
    called = []
    monkeypatch.setattr(subprocess, "call", lambda cmd: called.append(cmd) or 0)
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    with socket.socket() as taken:  # a taken --web-port is refused, by number
        taken.bind(("", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["view", "--web", "--web-port", str(port), str(a)]) == 2
        assert f"--web-port {port} is taken" in capsys.readouterr().err and called == []
    assert main(["view", "--web", str(a), str(b / "run.rrd")]) == 0
    (cmd,) = called
    assert cmd[1:4] == [str(a / "run.rrd"), str(b / "run.rrd"), "--web-viewer"]
    web, grpc = int(cmd[cmd.index("--web-viewer-port") + 1]), int(cmd[cmd.index("--port") + 1])
    err = capsys.readouterr().err
    url = err.split("open\n  ", 1)[1].split("\n", 1)[0]
    assert url.startswith(f"http://localhost:{web}/?url=")
    assert unquote(url.split("?url=", 1)[1]) == f"rerun+http://localhost:{grpc}/proxy"
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1"  # this machine only, unless asked
    assert main(["view", "--web", "--web-bind", "0.0.0.0", str(a)]) == 0
    assert called[1][called[1].index("--bind") + 1] == "0.0.0.0"
