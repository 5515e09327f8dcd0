"""`hexapod compare` outputs and the `--expect` regression gate."""

from __future__ import annotations

import csv
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from hexapod import vocabulary as V
from hexapod.cli import main
from hexapod.scenario import paper_scenarios
from hexapod.studies.compare import compare

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["simulation.duration_s=0.4", "simulation.dt_s=2e-5"]


@pytest.fixture(scope="module")
def paper_comparison(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp")
    return compare(paper_scenarios(), out, workers=2, overrides=SHORT)


def test_comparison_writes_table_csv_figures_and_runs(paper_comparison):
    cmp = paper_comparison
    out = cmp.out
    assert cmp.ok and cmp.names == ["paper_motor_ankle", "paper_passive_ankle"]
    for name in cmp.names:
        for f in ("scenario.yaml", "metrics.json", "timeseries.parquet"):
            assert (out / name / f).is_file()
    for png in ("torques.png", "hip_errors.png", "power.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) < 300_000
    md = (out / "comparison.md").read_text()
    assert "![torques](torques.png)" in md and "| energy per distance | J/m |" in md
    rows = list(csv.reader((out / "comparison.csv").open()))
    assert rows[0] == ["key", "index", "unit", *cmp.names, "ratio_paper_passive_ankle"]
    assert len(rows) == 1 + len(V.COMPARED)
    e_row = next(r for r in rows if r[0] == "energy_per_distance_J_m")
    assert e_row[1:3] == ["energy per distance", "J/m"]
    hip_row = next(r for r in rows if r[0] == "hip_error_rms_x_m")
    assert hip_row[2] == "m"  # SI in the CSV (mm only in the reports)


def test_figures_are_150_dpi_png_and_svg_with_limits_and_window_in_the_key(paper_comparison):
    from PIL import Image

    out = paper_comparison.out
    for name in ("torques", "hip_errors", "power"):
        with Image.open(out / f"{name}.png") as im:  # the pHYs chunk
            assert im.info["dpi"] == pytest.approx((150, 150), abs=0.1)
        svg = (out / f"{name}.svg").read_text()
        assert svg.startswith("<?xml") and "metrics window" in svg
        assert all(n in svg for n in paper_comparison.names)
    svg = (out / "torques.svg").read_text()
    assert r"$\pm\tau_{max}$ = 400 N m" in svg and "(interval mean) [N m]" in svg
    md = (out / "comparison.md").read_text()
    assert "[torques.svg](torques.svg)" in md and "interval means" in md


def test_figure_artists_show_the_window_limits_and_interval_means(paper_comparison, monkeypatch):
    """The shading spans each run's metrics.json window, the limit lines sit at +-tau_max in
    the limit colour, the torque lines are the interval-mean columns, and no legend
    overlaps an axes."""
    from hexapod.observers import figures
    from hexapod.observers.outputs import read_timeseries
    from hexapod.studies import compare as cmp_mod

    figs = {}

    def keep(fig, path):
        figs[path.stem] = fig
        return path

    monkeypatch.setattr(figures, "save_figure", keep)
    # the 0.4 s runs' window is the whole run: give both another one, as metrics.json says
    window = [0.1, 0.3]
    outcomes = [dataclasses.replace(o, metrics={**o.metrics, "window_s": window})
                for o in paper_comparison.outcomes]  # fmt: skip
    cmp = dataclasses.replace(paper_comparison, outcomes=outcomes)
    cmp_mod._figures(cmp, paper_scenarios())
    cols, data = read_timeseries(cmp.outcomes[0].out / "timeseries.parquet")
    fig = figs["torques"]
    for k, ax in enumerate(fig.axes):
        (span,) = ax.patches  # the one window shared by both runs
        assert (span.get_x(), span.get_x() + span.get_width()) == pytest.approx(window)
        limits = [ln for ln in ax.lines if ln.get_color() == figures.LIMIT_COLOR]
        assert sorted(ln.get_ydata()[0] for ln in limits) == [-400.0, 400.0]
        runs = [ln for ln in ax.lines if ln.get_color() != figures.LIMIT_COLOR]
        col = cmp_mod.TORQUE_COLUMNS[k]
        assert col.endswith("tau_mean_Nm")
        assert runs[0].get_ydata() == pytest.approx(data[:, cols.index(col)])
    for name, f in figs.items():
        f.canvas.draw()
        r = f.canvas.get_renderer()
        for leg in f.legends:
            box = leg.get_window_extent(r)
            for ax in f.axes:
                assert not box.overlaps(ax.get_window_extent(r)), name
    labels = [t.get_text() for t in figs["torques"].legends[0].get_texts()]
    assert labels[:2] == cmp.names and "metrics window" in labels


def test_table_values_and_ratios_are_the_runs_metrics(paper_comparison):
    cmp = paper_comparison
    metrics = [json.loads((cmp.out / n / "metrics.json").read_text()) for n in cmp.names]
    row = next(r for r in cmp.table if r["key"] == "energy_per_distance_J_m")
    e = [m["energy_per_distance_J_m"] for m in metrics]
    assert row["values"] == pytest.approx(e)
    assert row["ratios"][1] == pytest.approx(e[1] / e[0])
    hip = next(r for r in cmp.table if r["key"] == "hip_error_rms_x_m")
    assert hip["values"][0] == pytest.approx(metrics[0]["hip_error_rms_x_m"])
    assert hip["unit"] == "mm" and hip["si_unit"] == "m"


def test_cli_compare_prints_the_table(tmp_path):
    a = ROOT / "scenarios" / "paper_motor_ankle.yaml"
    b = ROOT / "scenarios" / "plain_pd.yaml"
    out = subprocess.run([sys.executable, "-m", "hexapod.cli", "compare", str(a), str(b),
                          *[x for s in SHORT for x in ("--set", s)], "--out", str(tmp_path)],
                         capture_output=True, text=True)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "energy per distance" in out.stdout and "ratio 2" in out.stdout
    assert (tmp_path / "comparison.md").is_file()


def test_compare_needs_two_scenarios(tmp_path):
    assert main(["compare", str(ROOT / "scenarios" / "plain_pd.yaml")]) == 2


@pytest.mark.parametrize("case", ["paper_motor_ankle", "paper_passive_ankle"])
def test_paper_scenarios_match_their_committed_baselines(case, tmp_path):
    """The project's own regression gate (baselines: scripts/make_baselines.py)."""
    baseline = json.loads((ROOT / "tests" / "baselines" / f"{case}_short.json").read_text())
    args = [
        "run",
        str(ROOT / "scenarios" / f"{case}.yaml"),
        "--quiet",
        "--out",
        str(tmp_path),
        "--expect",
        str(ROOT / "tests" / "baselines" / f"{case}_short.json"),
        "--rtol",
        "1e-3",
    ]
    for item in baseline["about"].split("--set ")[1:]:
        args += ["--set", item.strip()]
    assert main(args) == 0


def test_expect_fails_on_a_changed_model_and_honours_per_index_tolerances(tmp_path, capsys):
    base = json.loads((ROOT / "tests" / "baselines" / "paper_motor_ankle_short.json").read_text())
    run = [
        "run",
        str(ROOT / "scenarios" / "paper_motor_ankle.yaml"),
        "--quiet",
        "--set",
        "simulation.duration_s=1.2",
        "--set",
        "control.kp=[7000, 500, 100]",
    ]
    f = tmp_path / "base.json"
    f.write_text(json.dumps(base))
    assert main([*run, "--out", str(tmp_path / "a"), "--expect", str(f)]) == 1
    assert "FAIL" in capsys.readouterr().out
    # loosen every index that moved: the same run then passes
    moved = json.loads((tmp_path / "a" / "metrics.json").read_text())
    from hexapod.runner import check_against, flatten

    failed = [c.name for c in check_against(moved, flatten(base), {}, rtol=0.01) if not c.ok]
    assert failed
    base["tolerances"] = {name: 1.0 for name in failed}
    del base["hip_drift_x_m_s"]  # an index the baseline lacks is named, not silently skipped
    f.write_text(json.dumps(base))
    capsys.readouterr()
    assert main([*run, "--out", str(tmp_path / "b"), "--expect", str(f)]) == 0
    assert "not in the baseline, not checked (1): hip_drift_x_m_s" in capsys.readouterr().out


def test_expect_with_a_bad_baseline_is_a_usage_error(tmp_path):
    f = tmp_path / "bad.json"
    f.write_text("[1, 2]")
    assert main(["run", "--expect", str(f), "--set", "simulation.duration_s=0.01"]) == 2


def test_ray_backend_gives_the_local_table(paper_comparison, ray_local, tmp_path):
    """compare runs on the studies' shared backend: on Ray the same runs give the same
    table, value for value."""
    ray_cmp = compare(paper_scenarios(), tmp_path / "ray", workers=2, overrides=SHORT,
                      backend="ray")  # fmt: skip
    assert ray_cmp.ok
    want = {r["key"]: r["values"] for r in paper_comparison.table}
    assert {r["key"]: r["values"] for r in ray_cmp.table} == want


def test_sigterm_ends_the_runs_in_flight_cleanly(tmp_path, terminate_after):
    """SIGTERM to `hexapod compare` while both runs go: each run in hand ends as an
    interrupted run with its metrics.json and whole recordings (the backend passes the
    signal on and waits), not killed mid-write."""
    from mcap.reader import make_reader

    out = tmp_path / "c"
    a, b = ROOT / "scenarios" / "paper_motor_ankle.yaml", ROOT / "scenarios" / "plain_pd.yaml"
    args = ["compare", str(a), str(b), "--set", "simulation.duration_s=60", "--out", str(out),
            "--set", "output.timeseries=csv", "--workers", "2", "--quiet"]  # fmt: skip
    # both runs in flight (the second worker may start later than the first)
    terminate_after(args, [out / n / "timeseries.csv" for n in ("paper_motor_ankle", "plain_pd")],
                    600)  # fmt: skip
    for name in ("paper_motor_ankle", "plain_pd"):
        run = out / name
        assert json.loads((run / "metrics.json").read_text())["status"] == "interrupted"
        with (run / "run.mcap").open("rb") as fh:
            assert make_reader(fh).get_summary() is not None  # closed whole (footer, index)


def test_baselines_hold_every_index_a_run_writes():
    """`scripts/make_baselines.py --check`: the committed baselines are what a fresh run
    gives (the same indices, each to 1e-9): an index added to the metrics is gated too."""
    import runpy

    script = runpy.run_path(str(ROOT / "scripts" / "make_baselines.py"))
    assert script["main"](["--check"]) == 0
    stale = json.loads((ROOT / "tests" / "baselines" / "paper_motor_ankle_short.json").read_text())
    del stale["hip_error_detrended_rms_x_m"]
    fresh = dict(stale, hip_error_detrended_rms_x_m=0.002)
    assert "added ['hip_error_detrended_rms_x_m']" in script["_differs"](stale, fresh)
    assert "moved: ['energy_per_distance_J_m']" in script["_differs"](
        fresh, dict(fresh, energy_per_distance_J_m=fresh["energy_per_distance_J_m"] * (1 + 1e-6))
    )


def test_a_script_without_its_main_guard_gets_a_clear_error(tmp_path):
    """The workers are spawned and import the calling script: without the `__main__`
    guard they die starting; the call raises BackendError saying why (it used to return
    a comparison of runs 'died' on each attempt), and no run is recorded."""
    import subprocess
    import sys

    script = tmp_path / "study.py"
    script.write_text(
        "import hexapod\n"
        f"hexapod.compare([{str(ROOT / 'scenarios' / 'paper_motor_ankle.yaml')!r}, "
        f"{str(ROOT / 'scenarios' / 'paper_passive_ankle.yaml')!r}], out={str(tmp_path / 'o')!r}, "
        "overrides=['simulation.duration_s=0.01'], workers=2)\n"
    )
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         cwd=tmp_path, timeout=300)  # fmt: skip
    assert res.returncode == 1
    assert "BackendError" in res.stderr and 'if __name__ == "__main__":' in res.stderr
    assert "exited while starting" in res.stderr
    assert not (tmp_path / "o").exists()  # nothing ran: no folder left to block a re-run
    # with the guard, the same call works
    body = "".join("    " + line + "\n" for line in script.read_text().splitlines())
    script.write_text("def main():\n" + body + 'if __name__ == "__main__":\n    main()\n')
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         cwd=tmp_path, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "o" / "comparison.csv").exists()


def _synthetic_comparison(names=("paper_motor_ankle", "b")):
    """A Comparison of the committed baseline's indices (no run), penetration 43.7 mm in the
    first scenario and 30 um in the second."""
    from hexapod.runner import RunOutcome
    from hexapod.studies.compare import Comparison

    base = json.loads((ROOT / "tests" / "baselines" / "paper_motor_ankle_short.json").read_text())
    flat = V.flatten(base)
    values = {k: [flat.get(k), flat.get(k)] for k in V.COMPARED}
    values["max_penetration_m"] = [0.0437, 3e-5]
    table = [{"index": V.index(k).label, "key": k, "unit": V.index(k).row(v)[0],
              "si_unit": V.index(k).unit, "values": v,
              "ratios": [1.0, None if not v[0] else v[1] / v[0]]}
             for k, v in values.items()]  # fmt: skip
    outcomes = [RunOutcome(Path(n), "ok", base) for n in names]
    return Comparison(Path("."), list(names), outcomes, table)


def test_format_table_columns_line_up_for_every_row():
    """Issue 25, 12: the 'mm/cycle' row was 4 characters right of the others (the unit
    column was 4 wide). Every row's unit starts under 'unit' and every value and ratio ends
    under its heading's end."""
    cmp = _synthetic_comparison()
    lines = cmp.format_table().splitlines()
    head, rule, rows = lines[0], lines[1], lines[2:]
    assert len(rows) == len(V.COMPARED) and set(rule.strip()) == {"-"}
    unit_at = head.index("  unit") + 2
    ends = [head.index(n) + len(n) for n in cmp.names] + [head.index("ratio 2") + 7]
    assert len(rule) == len(head)
    for line, r in zip(rows, cmp.table, strict=True):
        assert len(line) == len(head), line
        assert line[unit_at:].startswith(r["unit"]) and line[unit_at - 1] == " ", line
        for end in ends:  # right-aligned: a character at the end, a space after it
            assert line[end - 1] != " " and (end == len(line) or line[end] == " "), line
    drift = next(line for line in rows if line.lstrip().startswith("hip x drift per cycle"))
    assert "mm/cycle" in drift


def test_lengths_are_shown_in_the_unit_their_magnitude_needs(tmp_path):
    """Issue 25, 6d: a 43.7 mm penetration printed as '4.37e+04 um'. Every report of indices
    picks the unit by the row's magnitude (Index.row): the compare table, comparison.md,
    the run summary."""
    from hexapod.cli import format_summary
    from hexapod.studies.compare import _write_markdown

    ix = V.index("max_penetration_m")
    assert ix.row([0.0437, 3e-5]) == ("mm", ["43.7", "0.03"])
    assert ix.row([3e-5]) == ("um", ["30"])
    assert V.index("hip_error_rms_x_m").row([0.9996]) == ("m", ["1"])  # 999.6 mm rounds up
    assert V.index("energy_per_distance_J_m").row([564.49]) == ("J/m", ["564.5"])
    cmp = _synthetic_comparison()
    table = cmp.format_table()
    pen = next(line for line in table.splitlines() if "max penetration" in line)
    assert pen.split()[2:5] == ["mm", "43.7", "0.03"] and "e+0" not in table
    cmp.out = tmp_path
    _write_markdown(cmp, paper_scenarios())
    md = (tmp_path / "comparison.md").read_text()
    assert "| max penetration | mm | 43.7 | 0.03 |" in md and "e+0" not in md
    metrics = dict(cmp.outcomes[0].metrics, max_penetration_m=0.0437)
    line = next(x for x in format_summary(metrics).splitlines() if "max penetration" in x)
    assert line.split()[-3:] == ["43.7", "mm", "max_penetration_m"]
    metrics["max_penetration_m"] = 3.2e-5
    line = next(x for x in format_summary(metrics).splitlines() if "max penetration" in x)
    assert line.split()[-3:] == ["32", "um", "max_penetration_m"]


def test_comparison_md_names_the_step_scheme_not_a_fixed_dt(paper_comparison):
    """Issue 25, 6b: 'dt 2.5e-06 s' read as a fixed step. The error-controlled scheme is
    named with its tolerance, its step range and the mean step the run took."""
    md = (paper_comparison.out / "comparison.md").read_text()
    assert "dt 2.5e-06 s" not in md and ", dt " not in md
    m = paper_comparison.outcomes[0].metrics
    mean = m["simulated_s"] / m["steps"]
    # SHORT: dt_s 2e-5, the shortest step dt_s / 10, the events within dt_s
    assert "error-controlled steps of 2e-06-" in md and " s (rtol " in md
    assert "contact events within 2e-05 s" in md
    assert f"mean step {mean:.3g} s over {m['steps']} steps" in md


def test_the_readme_python_example_runs_twice(tmp_path, monkeypatch, capsys):
    """Issue 25, 2: the README's Python example ended its second run in a traceback,
    FolderTaken '... choose another --out' (the CLI's word in the Python API). Its calls,
    with a small budget, twice into the same folders: compare with overwrite=True replaces
    its comparison, the sweep and the optimisation resume (nothing computed twice) or start
    afresh with overwrite=True; without overwrite the API's error speaks the API (out=)."""
    import hexapod
    from hexapod.studies.backend import execute
    from hexapod.studies.sweep import sweep_from_dict
    from tests.test_optimize import Serial, _spec

    monkeypatch.chdir(tmp_path)
    pair = [str(ROOT / "scenarios" / f) for f in ("paper_motor_ankle.yaml",
                                                  "paper_passive_ankle.yaml")]  # fmt: skip
    short = ["simulation.duration_s=0.3"]
    sweep = sweep_from_dict({  # the shipped K_3 sweep, 2 runs of 0.3 s (in this process)
        "name": "k3", "base": str(ROOT / "scenarios" / "paper_passive_ankle.yaml"),
        "set": {"simulation.duration_s": 0.3, "output.rerun": False, "output.mcap": False},
        "grid": {"ankle.stiffness_Nm_rad": [0.1, 1000]},
    })  # fmt: skip
    opt = _spec(tmp_path, popsize=5, maxiter=2, confirm={"dt_s": 2.5e-6})
    tables, rows, best = [], [], []
    for _ in range(2):
        study = hexapod.compare(pair, out="runs/ankle-study", overrides=short, workers=1,
                                overwrite=True)  # fmt: skip
        assert study.ok and study.out == Path("runs/ankle-study")
        tables.append([r["values"] for r in study.table])
        done = hexapod.run_sweep(sweep, "runs/k3", Serial(execute), progress=False)
        rows.append((done.computed, done.skipped, done.rows))
        found = hexapod.run_optimization(opt, "runs/min-energy", Serial(), progress=False)
        assert found.confirm["best"]["metrics"]  # as the example prints it
        best.append((found.best["params"], found.computed, found.reused))
    assert tables[0] == tables[1]  # the second call replaced the comparison: the same runs
    assert [r[:2] for r in rows] == [(2, 0), (0, 2)] and rows[0][2] == rows[1][2]
    assert best[0][0] == best[1][0] and best[0][1] > 0 and best[1][1] == 0
    again = hexapod.run_sweep(sweep, "runs/k3", Serial(execute), progress=False, overwrite=True)
    assert (again.computed, again.skipped) == (2, 0)
    found = hexapod.run_optimization(opt, "runs/min-energy", Serial(), progress=False,
                                     overwrite=True)  # fmt: skip
    assert found.computed == best[0][1] and found.reused == 0
    with pytest.raises(hexapod.FolderTaken) as err:
        hexapod.compare(pair, out="runs/ankle-study", overrides=short, workers=1)
    text = str(err.value)
    assert text.startswith("out='runs/ankle-study': that folder already holds a comparison")
    assert "overwrite=True" in text and "claim='fresh'" in text and "--out" not in text
    capsys.readouterr()
    assert main(["compare", *pair, "--set", short[0], "--out", "runs/ankle-study",
                 "--quiet"]) == 2  # fmt: skip
    assert (
        "--out runs/ankle-study/ already holds a comparison (comparison.md): choose "
        "another --out" in capsys.readouterr().err
    )  # the CLI's words for the CLI
