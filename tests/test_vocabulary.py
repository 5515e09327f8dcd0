"""The vocabulary (hexapod.vocabulary): one name, unit and label for every channel and index,
and every output reads it."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from hexapod import vocabulary as V
from hexapod.observers.metrics import compute_metrics
from hexapod.plant import kernel
from hexapod.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]


def _metrics(legs=6):
    scn = Scenario.model_validate({"robot": {"legs": legs}})
    acc = np.ones((legs, kernel.NACC))
    return compute_metrics(scn, acc, steps=10, fine_steps=3, ticks=10, wall_s=1.0,
                           window=(0.0, 1.0), window_ticks=10, body_x=(0.0, 1.0))  # fmt: skip


def test_every_metric_has_an_index_and_counts_stay_integers():
    m = _metrics()
    # what hexapod.sim adds under ground.max_penetration_m: self_consistent
    m["max_penetration_iteration"] = {"value_m": 6.9e-5, "converged": True, "rtol": 0.01,
                                      "iterations": 5, "iterates": [[4.8e-5, 6.0e-5]]}  # fmt: skip
    # what the runner adds under simulation.check_convergence (hexapod.convergence.check):
    # its verdict and worst ratio flatten, its per-index detail does not
    m["convergence"] = {"factor": 0.1, "stepping": "error", "status": "ok", "within": True,
                        "worst_ratio": 0.2, "worst_index": "mean_abs_power_W", "steps": 9,
                        "changed": {"simulation.tolerance.rtol": [1e-3, 1e-4]},
                        "indices": {"mean_abs_power_W": {"value": 1.0, "tightened": 1.0,
                                                         "relative_difference": 0.0,
                                                         "tolerance": 0.01, "within": True}},
                        "cpu_s": 0.5}  # fmt: skip
    # what Simulation.run adds once the observers have closed: the process's timings
    m["before_run_s"], m["closing_s"] = 0.4, 0.05
    flat = V.flatten(m)
    assert {"before_run_s", "closing_s"} <= V.MACHINE_DEPENDENT
    assert flat["convergence.within"] is True and flat["convergence.worst_ratio"] == 0.2
    assert [k for k in flat if k.startswith("convergence")] == list(V.CONVERGENCE_COLUMNS)
    assert flat["max_penetration_iteration.iterations"] == 5
    assert isinstance(flat["max_penetration_iteration.iterations"], int)
    unknown = [k for k in flat if not V.known(k)]
    assert unknown == []
    # per-leg lists are named by leg, the window by its ends, counts are ints
    assert [k for k in flat if k.startswith("touchdowns.")] == [
        f"touchdowns.L{i}" for i in range(1, 7)
    ]
    assert isinstance(flat["touchdowns.L3"], int) and isinstance(flat["steps"], int)
    assert isinstance(flat["energy_per_distance_J_m"], float)
    # ten ticks of the default shortest step, dt_s / 10
    assert flat["window_s.start"] == 0.0 and flat["window_s.end"] == pytest.approx(10 * 2.5e-7)
    # every registered scalar index is produced by the metrics (no stale entry; status and
    # stepping are text)
    stale = [k for k in V.INDICES if k not in flat and k not in ("status", "stepping")]
    assert stale == []
    # a check without a verdict (interrupted) flattens to nothing
    assert V.flatten({"convergence": {"status": "interrupted", "within": None}}) == {}


def test_columns_follow_the_naming_scheme_and_carry_their_unit():
    cols = V.timeseries_columns(6)
    assert len(cols) == len(set(cols)) == 1 + 6 * len(V.LEG_COLUMNS) + 1
    assert cols[0] == "t_s" and cols[-1] == "power_W"
    pattern = re.compile(r"L\d+\.(hip|knee|ankle|heel|toe|motors)\.[a-z_]+[A-Za-z]*")
    for c in cols[1:-1]:
        assert pattern.fullmatch(c), c
        ch = V.channel(c)
        assert c.endswith(ch.name)
    units = {c: V.channel(c).unit for c in cols}
    assert units["L1.hip.q_rad"] == "rad" and units["L2.knee.tau_mean_Nm"] == "N m"
    assert units["L3.toe.fz_N"] == "N" and units["L4.heel.depth_m"] == "m"
    assert units["L1.heel.contact"] == "" and units["t_s"] == "s"
    assert units["L6.motors.power_mean_W"] == "W"
    # the kernel's layout is the vocabulary's
    assert kernel.LEG_COLUMNS == V.LEG_COLUMNS
    assert kernel.LEG_COLUMNS[kernel.LC_Q : kernel.LC_Q + 3] == (
        "hip.q_rad",
        "knee.q_rad",
        "ankle.q_rad",
    )


def test_display_units_and_formats():
    ix = V.index("hip_error_rms_x_m")
    assert (ix.unit, ix.shown_unit, ix.heading) == ("m", "mm", "hip error RMS x [mm]")
    assert ix.text(0.0228) == "22.8"
    sat = V.index("saturated_fraction.hip")
    assert (sat.unit, sat.shown_unit, sat.text(0.00058)) == ("", "%", "0.058")
    assert V.index("touchdowns.L3").label == "touchdowns L3"
    assert V.index("us_per_step").unit == "us"
    within = V.index("convergence.within")
    assert (within.text(True), within.text(False), within.text(None)) == ("yes", "no", "-")
    with pytest.raises(KeyError, match="unknown index"):
        V.index("no_such_index")


def test_scenario_field_labels_name_symbol_and_unit():
    from hexapod.scenario import field_label

    assert field_label("control.kp[0]") == "control.kp[0] (Kp_j hip) [N m/rad]"
    assert field_label("ground.stiffness_z_N_m") == "ground.stiffness_z_N_m (K_yF) [N/m]"
    assert field_label("simulation.dt_s").endswith("[s]")
    assert field_label("no.such.field") == "no.such.field"


def test_parquet_and_csv_columns_carry_units(tmp_path):
    import pyarrow.parquet as pq

    from hexapod.studies.sweep import arrow_table

    flat = V.flatten(_metrics())
    row = {"index": 0, "key": "k", "status": "ok", "error": "", "attempts": 1, "wall_s": 0.5,
           "control.kp[0]": 7000.0, **flat}  # fmt: skip
    pq.write_table(arrow_table([row], ["index", "key"]), tmp_path / "r.parquet")
    schema = pq.read_schema(tmp_path / "r.parquet")
    unit = lambda c: schema.field(c).metadata[b"unit"].decode()  # noqa: E731
    assert unit("energy_per_distance_J_m") == "J/m"
    assert unit("control.kp[0]") == "N m/rad"  # as K_3 (ankle.stiffness_Nm_rad) is written
    assert unit("wall_s") == "s"
    assert str(schema.field("touchdowns.L2").type) == "int64"
    units = json.loads(schema.metadata[b"hexapod.units"])
    assert units["max_penetration_m"] == "m"


def test_index_labels_are_typed_once():
    """A grep for a report label finds its one definition, in hexapod/vocabulary.py."""
    sources = [p for d in ("hexapod", "controllers") for p in (ROOT / d).rglob("*.py")
               if p.name != "vocabulary.py"]  # fmt: skip
    text = {p: p.read_text() for p in sources}
    labels = {V.index(k).label for k in (*V.SUMMARY, *V.COMPARED, *V.PLOTTED)}
    found = {lbl: [p.name for p, t in text.items() if re.search(rf"[\"']{re.escape(lbl)}\b", t)]
             for lbl in labels if " " in lbl}  # fmt: skip
    assert {k: v for k, v in found.items() if v} == {}


def test_docs_names_md_is_the_vocabulary(capsys):
    """docs/names.md is what `hexapod names` prints (regenerate: hexapod names > docs/names.md)."""
    from hexapod.cli import main

    assert main(["names"]) == 0
    printed = capsys.readouterr().out
    assert printed == (ROOT / "docs" / "names.md").read_text()
    assert "| `L<i>.hip.q_rad` | rad |" in printed and "| `energy_per_distance_J_m` |" in printed
