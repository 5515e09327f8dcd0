"""The benchmark in quick mode: every section runs and its counts add up (no timing asserted)."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

import pytest

from hexapod.sim import timeseries_columns
from hexapod.studies import bench


def test_quick_benchmark_writes_every_section(tmp_path, capsys, monkeypatch):
    import tempfile

    from hexapod.cli import main

    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where the bench's runs go
    monkeypatch.chdir(tmp_path)  # --quick writes to runs/bench-quick/, never over docs/
    assert main(["bench", "--quick", "--workers", "1", "--quiet"]) == 0
    assert not (tmp_path / "docs").exists()
    tmp_path = tmp_path / "runs" / "bench-quick"
    report = on_disk = json.loads((tmp_path / "bench.json").read_text())
    said = capsys.readouterr().out  # the summary reads the report's own numbers
    ps, rec = report["per_step"], report["recordings"]
    assert (
        f"with them {ps['recorded_us_per_step']:.2f} us ({ps['ratio_recorded_outputs']:.3f}x)"
        in said
    )
    assert f"{rec['per_sample_us_cpu']:.1f} us per sample" in said
    assert "quick mode: tiny sizes, the numbers mean nothing" in said
    assert (tmp_path / "accuracy_speed.png").stat().st_size > 1000
    md = (tmp_path / "bench.md").read_text()
    assert "| (1) floor" in md and "Quick mode" in md

    assert ps["steps"] == round(ps["duration_s"] / ps["dt_s"])
    keys = ("floor_us_per_step", "full_us_per_step", "outputs_us_per_step", "recorded_us_per_step")
    for key in keys:
        assert math.isfinite(ps[key]) and ps[key] > 0
    assert ps["ratio_full_floor"] == ps["full_us_per_step"] / ps["floor_us_per_step"]
    # (4), the run with recordings, is measured against (3), the run without (CSV written)
    assert ps["ratio_recorded_outputs"] == ps["recorded_us_per_step"] / ps["outputs_us_per_step"]
    assert ps["samples"] == round(ps["duration_s"] * 1000)
    assert f"**{ps['ratio_recorded_outputs']:.3f} x (3)**" in md

    rec = report["recordings"]
    (short, long) = rec["rows"].values()
    for row in (short, long):  # interleaved repeats, the medians of their samples
        assert row["samples"] == round(row["duration_s"] * 1000)
        for q in ("cpu", "wall"):
            for k in ("off", "on"):
                assert len(row[f"{q}_s_samples"][k]) == row["repeats"]
                assert row[f"{q}_{k}_s"] == statistics.median(row[f"{q}_s_samples"][k])
        assert row["ratio_cpu"] == row["cpu_on_s"] / row["cpu_off_s"]
    extra = [r["cpu_on_s"] - r["cpu_off_s"] for r in (short, long)]
    slope = (extra[1] - extra[0]) / (long["samples"] - short["samples"])
    assert math.isclose(rec["per_sample_us_cpu"], 1e6 * slope)
    assert math.isclose(rec["per_run_ms_cpu"], 1e3 * (extra[0] - slope * short["samples"]))
    assert "## Recordings, default settings" in md

    for case in ("motor ankle", "passive ankle"):
        rt = report["realtime"][case]  # the default: the error-controlled step, up to 1 ms
        assert rt["stepping"] == "error" and rt["dt_coarse_s"] == pytest.approx(1e-3)
        assert 0 <= rt["fine_steps"] <= rt["steps"] < rt["step_evaluations"]
        assert rt["rejected_steps"] >= 0 and rt["event_steps"] >= 0
    assert "dt shortest / longest [s]" in md

    assert [r["legs"] for r in report["legs"].values()] == list(bench.LEGS)

    cols = len(timeseries_columns(6))
    for row in report["memory"].values():  # logged samples: duration x 1 kHz x columns
        assert row["samples"] == round(row["duration_s"] * 1000)
        assert row["samples_bytes"] == row["samples"] * cols * 8
        assert row["peak_rss_bytes"] > row["samples_bytes"]

    assert set(report["convergence"]) == {"motor ankle", "passive ankle"}
    for case, sec in report["convergence"].items():
        ref = [r for r in sec["rows"] if r["reference"]]
        assert len(ref) == 1 and all(e == 0.0 for e in ref[0]["relative_error"].values()), case
        fixed = next(r for r in sec["rows"] if r["scheme"] == "fixed 2e-5")
        # fixed steps are fixed: every step 5e-7 s (reference) or 2e-5 s
        assert ref[0]["steps"] == ref[0]["fine_steps"] == round(sec["duration_s"] / 5e-7)
        assert fixed["steps"] == fixed["fine_steps"] == round(sec["duration_s"] / 2e-5)
        assert {r["scheme"] for r in sec["rows"] if not r["reference"]} == {"default", "fixed 2e-5"}
        # the spreads: the reference and the default, each over 3 perturbations, all finite
        assert set(sec["spread"]) == {ref[0]["scheme"], "default"}
        for spread in sec["spread"].values():
            assert all(math.isfinite(v) and v >= 0 for v in spread.values())
    assert "### motor ankle" in md and "spread at default" in md

    # the random sample, at quick size: 2 configurations of the default seed, 0.05 s walks
    sample = report["sample"]
    count, duration, ref_dt = bench.QUICK_SAMPLE
    assert (sample["seed"], sample["count"], sample["duration_s"]) == (
        bench.SAMPLE_SEED, count, duration)  # fmt: skip
    assert [(r["label"], r["overrides"]) for r in sample["rows"]] == bench.draw_sample(
        bench.SAMPLE_SEED, count
    )
    for row in sample["rows"]:
        assert row["status"] == "ok", row
        assert row["reference"]["steps"] == round(duration / ref_dt)  # a fixed step
        assert row["reference"]["stepping"] == "fixed" and row["default"]["stepping"] == "error"
        d = row["default"]
        assert d["step_evaluations"] > d["steps"] > 0 and d["cpu_s"] > 0
        assert d["real_time_factor_cpu"] == d["simulated_s"] / d["cpu_s"]
        ratios = {k: abs(row["relative_error"][k]) / tol for k, _, tol in bench.INDICES}
        assert row["worst_ratio"] == max(ratios.values()) == ratios[row["worst_index"]]
        assert row["within_tolerance"] == (row["worst_ratio"] <= 1.0)
        # quick: every reference walked again at half its step, its drift from that run
        fine = row["finer_reference"]
        assert fine["key"] == f"{row['label']} | finer reference"  # this row's own run
        assert fine["stepping"] == "fixed" and fine["steps"] == round(duration / (ref_dt / 2))
        for k, _, _ in bench.INDICES:
            want = row["reference"]["values"][k] / fine["values"][k] - 1.0
            assert row["reference_drift"][k] == pytest.approx(want, rel=1e-12, abs=1e-15)
        assert row["reference_settled"] == all(
            abs(row["reference_drift"][k]) <= tol for k, _, tol in bench.INDICES)  # fmt: skip
    s = sample["summary"]
    assert s["configurations"] == s["compared"] == count and not s["not_compared"]
    assert s["worst_ratio"] == max(r["worst_ratio"] for r in sample["rows"])
    assert s["within_tolerance"] == sum(r["within_tolerance"] for r in sample["rows"])
    assert s["median_real_time_factor_cpu"] == statistics.median(
        r["default"]["real_time_factor_cpu"] for r in sample["rows"]
    )
    assert "## Convergence on a random sample" in md and "`hexapod run --set robot.legs=" in md
    assert f"numpy.random.default_rng({bench.SAMPLE_SEED})" in md
    beyond = [r for r in sample["rows"] if not r["within_tolerance"]]
    assert s["beyond_rechecked"] == len(beyond)  # quick: every row rechecked
    assert s["beyond_unsettled"] == sum(not r["reference_settled"] for r in beyond)
    assert (
        f"Is the reference settled? These configurations walked again at a fixed {ref_dt / 2:g} s"
        in md
    )
    assert f"random sample (seed {bench.SAMPLE_SEED}): {s['within_tolerance']} of 2" in said

    # --only reruns one section and keeps the others of the report on disk
    again = bench.run(tmp_path, quick=True, workers=1, command="again", only=("legs",))
    assert again["convergence"] == on_disk["convergence"]
    assert again["per_step"] == on_disk["per_step"] and "then again" in again["command"]
    assert [r["legs"] for r in again["legs"].values()] == list(bench.LEGS)
    # --only sample, another seed and size: the sample section alone is replaced
    other = bench.run(tmp_path, quick=True, workers=1, only=("sample",), sample_seed=7,
                      sample_count=1)  # fmt: skip
    assert other["sample"]["seed"] == 7 and len(other["sample"]["rows"]) == 1
    assert other["convergence"] == on_disk["convergence"] and other["legs"] == again["legs"]
    assert "--sample-seed 7 --sample-count 1" in (tmp_path / "bench.md").read_text()
    assert ps["user_laws_us_per_step"] > 0  # row (5): the built-in laws as user laws
    # a report of an older format: --only refuses it before running anything, and leaves
    # it as it was (it used to run, then fail rendering after rewriting bench.json)
    old = dict(on_disk)
    del old["format"], old["recordings"]
    (tmp_path / "bench.json").write_text(json.dumps(old))
    with pytest.raises(ValueError, match="older format"):
        bench.run(tmp_path, quick=True, workers=1, only=("legs",))
    assert json.loads((tmp_path / "bench.json").read_text()) == old
    import tempfile

    assert not list(Path(tempfile.gettempdir()).glob("hexapod-bench-*/rec-0"))  # cleaned up


def test_bench_refuses_a_bad_sample_size(capsys):
    from hexapod.cli import main

    assert main(["bench", "--quick", "--sample-count", "0"]) == 2
    assert "--sample-count must be in 1..10000" in capsys.readouterr().err
    assert main(["bench", "--quick", "--sample-seed", "-1"]) == 2


def test_markdown_renders_a_report_without_the_sample_section():
    """An earlier report of this format (no sample section: docs/bench.json before it was
    added) renders as before: the section is optional."""
    from pathlib import Path

    report = json.loads((Path(__file__).parents[1] / "docs" / "bench.json").read_text())
    report.pop("sample", None)
    assert "random sample" not in bench.markdown(report)


def test_shipped_bench_report_is_of_this_format():
    """docs/bench.json can be extended with --only, and bench.md is its rendering."""
    from pathlib import Path

    docs = Path(__file__).parents[1] / "docs"
    report = json.loads((docs / "bench.json").read_text())
    assert report["format"] == bench.FORMAT
    assert bench.markdown(report) == (docs / "bench.md").read_text()


def test_accuracy_figure_keys_every_colour_and_marker_outside_the_axes(tmp_path, monkeypatch):
    """From the shipped docs/bench.json: one key entry per case (colour) and per scheme
    (marker) plus the tolerance line, no key over the axes, 150 dpi PNG and an SVG."""
    from pathlib import Path

    from PIL import Image

    from hexapod.observers import figures

    acc = json.loads((Path(__file__).parents[1] / "docs" / "bench.json").read_text())
    acc = acc["convergence"]
    figs = []
    save = figures.save_figure
    monkeypatch.setattr(figures, "save_figure", lambda fig, p: figs.append(fig) or save(fig, p))
    bench.plot_accuracy(acc, tmp_path / "accuracy_speed.png")
    (fig,) = figs
    keys = [[t.get_text() for t in leg.get_texts()] for leg in fig.legends]
    assert keys[0] == list(acc)
    schemes = {r["scheme"] for sec in acc.values() for r in sec["rows"] if not r["reference"]}
    assert len(keys[1]) == len(schemes) + 1 and "tolerance (ratio 1)" in keys[1]
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)  # the saved figure is closed: draw it again
    canvas.draw()
    r = canvas.get_renderer()
    for leg in fig.legends:
        assert not leg.get_window_extent(r).overlaps(fig.axes[0].get_window_extent(r))
    with Image.open(tmp_path / "accuracy_speed.png") as im:
        assert im.info["dpi"] == pytest.approx((150, 150), abs=0.1)
    assert "tolerance (ratio 1)" in (tmp_path / "accuracy_speed.svg").read_text()


def test_figures_keep_the_callers_matplotlib_settings(tmp_path):
    """A figure is made in the project's style (the same SVG bytes whatever the caller set)
    and the caller's settings (a notebook's) are as they were after."""
    from pathlib import Path

    import matplotlib

    acc = json.loads((Path(__file__).parents[1] / "docs" / "bench.json").read_text())
    bench.plot_accuracy(acc["convergence"], tmp_path / "a.png")
    mine = {"font.size": 17.0, "axes.grid": False, "savefig.dpi": 72.0}
    with matplotlib.rc_context(mine):
        bench.plot_accuracy(acc["convergence"], tmp_path / "b.png")
        assert {k: matplotlib.rcParams[k] for k in mine} == mine
    assert (tmp_path / "a.svg").read_bytes() == (tmp_path / "b.svg").read_bytes()
    assert "font-size: 9px" in (tmp_path / "b.svg").read_text()  # the style's font.size


def _fake_metrics(scale: float) -> dict:
    values = {k: scale * (1.0 + i) for i, (k, _, _) in enumerate(bench.INDICES)}
    m = {"steps": 10, "step_evaluations": 10, "rejected_steps": 0, "event_steps": 0,
         "stepping": "fixed", "simulated_s": 1.0, "torque_rms_Nm": {}}  # fmt: skip
    for k, v in values.items():
        head, _, joint = k.partition(".")
        if joint:
            m[head][joint] = v
        else:
            m[k] = v
    return m


def test_recheck_sample_rechecks_the_rows_beyond_and_says_what_it_found(monkeypatch):
    """recheck_sample with a stand-in backend: only the row beyond tolerance walks again
    (with the section's reference settings, its step halved); its drift is the reference
    against that run; a finer run that diverges leaves no verdict (not a stale one)."""
    from hexapod.studies import backend

    ref = bench._sample_run({"status": "ok", "cpu_s": 1.0, "metrics": _fake_metrics(1.0)})
    rows = [
        {"label": "01 a", "overrides": ["robot.legs=4"], "status": "ok", "reference": ref,
         "within_tolerance": True},
        {"label": "02 b", "overrides": ["robot.legs=6"], "status": "ok", "reference": ref,
         "within_tolerance": False},
        {"label": "03 c", "overrides": ["robot.legs=8"], "status": "default diverged",
         "reference": ref, "within_tolerance": False},
    ]  # fmt: skip
    sec = {"rows": rows, "duration_s": 3.0, "reference_dt_s": 1e-6, "summary": {},
           "reference": ["simulation.stepping=fixed", "simulation.dt_s=1e-06"]}  # fmt: skip
    seen, outcome = [], {"status": "ok", "cpu_s": 1.0, "metrics": _fake_metrics(1.5)}

    class Stand:
        def __init__(self, workers, fn):
            pass

        def run(self, tasks):
            for t in tasks:
                seen.append(t)
                yield {"index": t["index"], "key": t["key"], **outcome}

    monkeypatch.setattr(backend, "LocalBackend", Stand)
    bench.recheck_sample(sec, "beyond", workers=1, progress=False)
    assert [t["key"] for t in seen] == ["02 b | finer reference"]
    want = ["robot.legs=6", "simulation.duration_s=3.0", "simulation.stepping=fixed",
            "simulation.dt_s=5e-07"]  # fmt: skip
    assert seen[0]["overrides"] == want
    b = rows[1]
    assert all(d == pytest.approx(1 / 1.5 - 1) for d in b["reference_drift"].values())
    assert b["reference_settled"] is False and "finer_reference" not in rows[0]
    assert sec["summary"] == {"beyond_rechecked": 1, "beyond_unsettled": 1}
    md = "\n".join(bench._recheck_markdown(sec))
    assert "- 02: " in md and "**not settled**" in md and "- 01" not in md
    # the same section again, the finer run diverging: no verdict left from the first
    outcome = {"status": "diverged", "error": "x", "cpu_s": 1.0}
    bench.recheck_sample(sec, "beyond", workers=1, progress=False)
    assert "reference_settled" not in b and "reference_drift" not in b
    assert sec["summary"] == {"beyond_rechecked": 0, "beyond_unsettled": 0}
    assert "- 02: the finer run diverged" in "\n".join(bench._recheck_markdown(sec))


def test_every_convergence_job_is_a_valid_scenario_and_keeps_its_own_stepping():
    """Each case x scheme (and the reference) the convergence section runs validates: a
    case's simulation.min_step_s (the ideal sensor keeps the earlier floor, dt_s) is
    dropped where the scheme steps fixed or by the rules, which refuse it, and kept under
    error control."""
    for case, (extra, _duration) in bench.CONVERGENCE_CASES.items():
        for label, settings in (bench.REFERENCE, *bench.SCHEMES):
            scn = bench._scenario(bench._composed(extra, settings))
            own = [s for s in extra if s.startswith("simulation.min_step_s=")]
            if scn.simulation.stepping == "error" and own:
                assert scn.simulation.min_step_s == float(own[0].split("=")[1]), (case, label)
                assert scn.tick_s == scn.simulation.dt_s
            elif scn.simulation.stepping != "error":
                assert scn.simulation.min_step_s is None and scn.tick_s == scn.simulation.dt_s
            else:
                assert scn.tick_s == pytest.approx(scn.simulation.dt_s / 10), (case, label)
    ideal = next(c for c in bench.CONVERGENCE_CASES if c.startswith("ideal sensor"))
    assert "simulation.min_step_s=2.5e-6" in bench.CONVERGENCE_CASES[ideal][0]
