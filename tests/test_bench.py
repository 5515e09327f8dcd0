"""The benchmark in quick mode: every section runs and its counts add up (no timing asserted)."""

from __future__ import annotations

import json
import math

from hexapod.sim import timeseries_columns
from hexapod.studies import bench


def test_quick_benchmark_writes_every_section(tmp_path):
    report = bench.run(tmp_path, quick=True, workers=1)
    on_disk = json.loads((tmp_path / "bench.json").read_text())
    assert on_disk["per_step"]["steps"] == report["per_step"]["steps"]
    assert (tmp_path / "accuracy_speed.png").stat().st_size > 1000
    md = (tmp_path / "bench.md").read_text()
    assert "| (1) floor" in md and "Quick mode" in md

    ps = report["per_step"]
    assert ps["steps"] == round(ps["duration_s"] / ps["dt_s"])
    for key in ("floor_us_per_step", "full_us_per_step", "recorded_us_per_step"):
        assert math.isfinite(ps[key]) and ps[key] > 0
    assert ps["ratio_full_floor"] == ps["full_us_per_step"] / ps["floor_us_per_step"]

    for case in ("motor ankle", "passive ankle"):
        rt = report["realtime"][case]
        assert rt["dt_coarse_s"] == 5e-4 and 0 < rt["fine_steps"] <= rt["steps"]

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

    # --only reruns one section and keeps the others of the report on disk
    again = bench.run(tmp_path, quick=True, workers=1, command="again", only=("legs",))
    assert again["convergence"] == on_disk["convergence"]
    assert again["per_step"] == on_disk["per_step"] and "then again" in again["command"]
    assert [r["legs"] for r in again["legs"].values()] == list(bench.LEGS)
    assert ps["user_laws_us_per_step"] > 0  # row (4): the built-in laws as user laws
