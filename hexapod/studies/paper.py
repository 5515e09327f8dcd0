"""Reproduce the paper's study (``hexapod study paper``, ``scripts/reproduce_paper.py``).

Runs, in parallel worker processes, and writes a report folder (README.md, PNG figures and the
CSV behind each table; ``hexapod study paper`` writes ``runs/study-paper/`` unless told
``--out docs/study``, the shipped report):

1. passive vs motor-driven ankle with Table 2's gains (the paper's Fig. 6 and indices);
2. the passive ankle's stiffness K_3 x damping B_3, for a flat foot and toe-tip walking and for
   two readings of eq. (8)'s spring rest angle (the planned theta_i3d(t), or a fixed angle),
   with the foot behaviour measured from the contact data (:func:`foot_behaviour`);
3. the six gaits at the same speed, and the cascade against plain PD;
4. model checks: convergence (from ``docs/bench.json``), momentum balance, dynamics.

Every finding is evaluated under the readings of the model's two open points
(:data:`READINGS`: the force sensor, 1 ms lag or instantaneous, times Delta_max of eq. (11),
static on all points, static on the support legs' points, or self-consistent) and gets a
verdict per reading computed from the numbers: reproduced, partly, tie or not reproduced.
A difference between the ankles counts only when it exceeds its margin (:func:`compare`):
the larger of the index's convergence tolerance and the spread of the tiny perturbations,
both from :mod:`hexapod.studies.bench` (``INDICES``, ``PERTURBATIONS``). The K_3 x B_3 section runs
with the 1 ms sensor under the three Delta_max readings (:data:`K3_READINGS`).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from hexapod import params
from hexapod import vocabulary as V
from hexapod.observers.figures import styled as _styled
from hexapod.scenario import field_label

ROOT = Path(__file__).resolve().parents[2]
K3_VALUES = (0.0, 0.1, 0.5, 1.0, 3.0, 5.0, 10.0, 100.0, 1000.0)
B3_VALUES = (0.5, 2.5, 10.0)
GAITS = (
    "wave",
    "equal_phase_half_cycle",
    "equal_phase_full_cycle",
    "backward_wave",
    "backward_equal_phase_half_cycle",
    "backward_equal_phase_full_cycle",
)
BEHAVIOUR_KEYS = (
    "stances",
    "bounces_per_touchdown",
    "heel_first_fraction",
    "toe_first_fraction",
    "second_point_delay_s",
    "heel_touch_fraction",
    "heel_oscillation_m",
    "toe_oscillation_m",
)


# -- foot behaviour from contact data -----------------------------------------------------


def stance_behaviour(t, heel_on, toe_on, heel_z, toe_z, t_window, t_liftoff):
    """One planned stance of one leg, from samples (t [s], contact flags 0/1, heights [m]).

    ``t_window`` = (start, end) of the samples that belong to this stance (from mid-transfer
    before the planned touchdown to just after the planned lift-off ``t_liftoff``). Returns
    a dict: touchdowns (contact of heel or toe starting), bounces (touchdowns - 1: contact
    lost and regained), first ('heel', 'toe', 'both' or None), delay [s] from the first
    point's contact to the other's (nan if it never touches), heel_touches, and the
    peak-to-peak height of heel and toe [m] from the first contact to the lift-off.
    """
    sel = (t >= t_window[0]) & (t < t_window[1])
    tt, h, e, hz, ez = t[sel], heel_on[sel] > 0.5, toe_on[sel] > 0.5, heel_z[sel], toe_z[sel]
    on = h | e
    starts = np.flatnonzero(on & ~np.concatenate(([False], on[:-1])))
    out = {
        "touchdowns": len(starts),
        "bounces": max(len(starts) - 1, 0),
        "first": None,
        "delay_s": math.nan,
        "heel_touches": bool(h.any()),
        "heel_oscillation_m": math.nan,
        "toe_oscillation_m": math.nan,
    }
    if not len(starts):
        return out
    k0 = starts[0]
    out["first"] = "both" if (h[k0] and e[k0]) else ("heel" if h[k0] else "toe")
    if out["first"] != "both":
        other = e if out["first"] == "heel" else h
        later = np.flatnonzero(other)
        if len(later):
            out["delay_s"] = float(tt[later[0]] - tt[k0])
    stance = (tt >= tt[k0]) & (tt <= t_liftoff)
    if stance.any():
        out["heel_oscillation_m"] = float(np.ptp(hz[stance]))
        out["toe_oscillation_m"] = float(np.ptp(ez[stance]))
    return out


def foot_behaviour(result) -> dict[str, Any]:
    """Mean foot behaviour over every leg's whole stances in the analysis window."""
    from hexapod.planner import support_intervals
    from hexapod.sim import analysis_window

    scn = result.scenario
    loc = scn.locomotion
    cycle, beta = loc.cycle_time_s, loc.duty_factor
    t = result.t
    t0, t1 = analysis_window(scn)
    from hexapod.planner import gait_phases

    phases = (
        np.asarray(loc.phases)
        if loc.phases is not None
        else gait_phases(loc.gait, beta, scn.robot.legs)
    )
    rows = []
    for i, phase in enumerate(phases):
        p = f"L{i + 1}."
        for td, lo in support_intervals(float(phase), cycle, beta, float(t[-1])):
            w = (td - 0.5 * (1 - beta) * cycle, lo + 0.25 * (1 - beta) * cycle)
            if td < t0 - 1e-9 or w[1] > t[-1] + 1e-9:  # whole stances after the skip
                continue
            rows.append(
                stance_behaviour(
                    t,
                    result[p + "heel.contact"],
                    result[p + "toe.contact"],
                    result[p + "heel.z_m"],
                    result[p + "toe.z_m"],
                    w,
                    lo,
                )
            )
    return summarize(rows)


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    if not n:
        return {k: math.nan for k in BEHAVIOUR_KEYS} | {"stances": 0}
    touched = [r for r in rows if r["first"] is not None]

    def frac(pred):
        return sum(pred(r) for r in touched) / max(len(touched), 1)

    def mean(k):
        vals = [r[k] for r in rows if not math.isnan(r[k])]
        return float(np.mean(vals)) if vals else math.nan

    return {
        "stances": n,
        "bounces_per_touchdown": float(np.mean([r["bounces"] for r in rows])),
        "heel_first_fraction": frac(lambda r: r["first"] == "heel"),
        "toe_first_fraction": frac(lambda r: r["first"] == "toe"),
        "second_point_delay_s": mean("delay_s"),
        "heel_touch_fraction": sum(r["heel_touches"] for r in rows) / n,
        "heel_oscillation_m": mean("heel_oscillation_m"),
        "toe_oscillation_m": mean("toe_oscillation_m"),
    }


# -- readings of the model's open points ---------------------------------------------------

#: The readings of the model's two open points every finding is evaluated under: the force
#: sensor (the default first-order lag of 1 ms, or an ideal instantaneous one) and Delta_max
#: of eq. (11) (the static penetration on all 2n points W / (2 n K_z), the default; static on
#: the points of the legs in support, W / (2 n_s K_z), which for every run of the study equals
#: W / (2 n beta K_z): beta = 0.5 and three legs always in support; the run's own maximum
#: penetration, :func:`hexapod.sim.self_consistent_scenario`). name -> (sensor, Delta_max).
READINGS = {
    "lag, all points": ("lag", "all"),
    "lag, support": ("lag", "support"),
    "lag, self-consistent": ("lag", "self"),
    "instant, all points": ("instant", "all"),
    "instant, support": ("instant", "support"),
    "instant, self-consistent": ("instant", "self"),
}
DEFAULT_READING = "lag, all points"
SENSOR_OVERRIDES = {
    "lag": ["control.force_sensor.time_constant_s=0.001"],
    # the ideal sensor's steps are pinned at the shortest (docs/model.md): it keeps the
    # earlier shortest step, dt_s (2.5e-6 s, the default dt_s), as its bench case does (at
    # dt_s / 10 ten times the cost)
    "instant": ["control.force_sensor.time_constant_s=0", "simulation.min_step_s=2.5e-6"],
}
#: The K_3 x B_3 section is run with the default sensor only (the instantaneous sensor's
#: touchdown is not converged, docs/bench.md, and touchdown is what its descriptions are
#: about), under the three Delta_max readings.
K3_READINGS = ("lag, all points", "lag, support", "lag, self-consistent")
QUICK_READINGS = ("lag, all points", "lag, self-consistent")
QUICK_K3_READINGS = ("lag, all points",)


def support_legs(scenario) -> tuple[int, float]:
    """(the fewest legs in support at any time of the cycle, the mean number = n beta), from
    the planned support intervals of :func:`hexapod.planner.support_intervals`."""
    from hexapod.planner import gait_phases, support_intervals

    loc = scenario.locomotion
    cycle, beta = loc.cycle_time_s, loc.duty_factor
    phases = (
        np.asarray(loc.phases)
        if loc.phases is not None
        else gait_phases(loc.gait, beta, scenario.robot.legs)
    )
    t = (10.0 + (np.arange(2000) + 0.5) / 2000) * cycle  # one cycle, away from the start
    count = np.zeros_like(t)
    for phase in phases:
        for td, lo in support_intervals(float(phase), cycle, beta, float(t[-1]) + cycle):
            count += (t >= td) & (t < lo)
    return int(count.min()), float(count.mean())


def reading_overrides(reading: str, scenario) -> list[str]:
    """The overrides that put ``scenario`` in ``reading`` (after its own overrides)."""
    sensor, delta = READINGS[reading]
    out = list(SENSOR_OVERRIDES[sensor])
    if delta == "support":
        n_s, _ = support_legs(scenario)
        kz = scenario.ground.value("stiffness_z_N_m")
        out.append(f"ground.max_penetration_m={scenario.robot.weight_N / (2 * n_s * kz)!r}")
    elif delta == "self":
        out.append("ground.max_penetration_m=self_consistent")
    else:
        out.append("ground.max_penetration_m=null")
    return out


# -- verdicts with a margin ------------------------------------------------------------------


def compare(a: float, b: float, spread_a: float, spread_b: float, tol: float) -> dict[str, Any]:
    """Is ``a`` lower than ``b`` by more than the margin?

    The margin is the larger of the index's convergence tolerance ``tol`` (relative, taken at
    the larger of |a|, |b|) and the perturbation spread of the difference (``spread_a`` +
    ``spread_b``: each the largest minus the smallest value of the index over the run and its
    tiny perturbations). ``outcome``: 'lower' (b - a > margin), 'higher' (a - b > margin) or
    'tie'."""
    diff = b - a
    tol_margin = tol * max(abs(a), abs(b))
    margin = max(tol_margin, spread_a + spread_b)
    outcome = "lower" if diff > margin else ("higher" if -diff > margin else "tie")
    return {"a": a, "b": b, "difference": diff, "tolerance_margin": tol_margin,
            "spread_margin": spread_a + spread_b, "margin": margin, "outcome": outcome}  # fmt: skip


def combine(outcomes: list[str]) -> str:
    """One reading's verdict on a finding 'a is lower than b in every index' from the
    indices' outcomes: reproduced (all lower), partly (some lower), tie (all ties), not
    reproduced (none lower, some higher: the reverse)."""
    lower = sum(o == "lower" for o in outcomes)
    if outcomes and lower == len(outcomes):
        return "reproduced"
    if lower:
        return "partly"
    return "tie" if all(o == "tie" for o in outcomes) else "not reproduced"


def across(verdicts: dict[str, str]) -> str:
    """The verdict over readings (reading -> verdict; 'n/a' readings left out):
    'reproduced in 2 of 6 readings (a; b), tie in c; d, ...'."""
    done = {r: v for r, v in verdicts.items() if v != "n/a"}
    kinds = list(dict.fromkeys(done.values()))
    if len(done) == 1:
        return f"{kinds[0]} (one reading run: {next(iter(done))})"
    if len(kinds) == 1:
        return f"{kinds[0]} in all {len(done)} readings"
    rep = [r for r, v in done.items() if v == "reproduced"]
    head = f"reproduced in {len(rep)} of {len(done)} readings"
    if rep:
        head += " (" + "; ".join(rep) + ")"
    rest = [
        f"{k} in " + "; ".join(r for r, v in done.items() if v == k)
        for k in kinds
        if k != "reproduced"
    ]
    return head + ", " + ", ".join(rest)


# -- runs (in workers) ----------------------------------------------------------------------


def execute(job: dict[str, Any]) -> dict[str, Any]:
    """A study run: metrics, foot behaviour, and leg 1's torques for the Fig. 6 cases.
    ``ground.max_penetration_m: self_consistent`` runs the fixed-point iteration and keeps
    the run of its fixed point."""
    from hexapod.runner import flatten
    from hexapod.scenario import Scenario
    from hexapod.sim import SimulationDiverged, self_consistent_scenario, simulate

    row = {k: job[k] for k in ("index", "key", "label", "info")}
    scn = Scenario.model_validate(job["scenario"])
    try:
        if scn.ground.max_penetration_m == "self_consistent":
            scn, row["iteration"], res = self_consistent_scenario(scn)
        else:
            res = simulate(scn)
    except SimulationDiverged as err:
        return row | {"status": "diverged", "error": str(err)}
    row |= {"status": "ok", "metrics": flatten(res.metrics), "tree": res.metrics,
            "delta_m": scn.max_penetration_m}  # fmt: skip
    if job.get("behaviour"):
        row["behaviour"] = foot_behaviour(res)
    if job.get("traces"):
        row["traces"] = {k: res[k].tolist() for k in TRACES}
        row["torque_max_Nm"] = scn.control.torque_max_Nm
    return row


#: The leg-1 columns kept for the Fig. 6 plot (the interval means hold the touchdown
#: impulses that the sampled torques miss; the sampled ones are kept as well).
TRACES = ("t_s", *(f"L1.{j}.tau{s}_Nm" for s in ("", "_mean") for j in ("hip", "knee", "ankle")))


def run_label(case: str, reading: str, perturbation: str | None = None) -> str:
    return f"{case} | {reading}" + (f" | {perturbation}" if perturbation else "")


def _jobs(quick: bool) -> list[dict[str, Any]]:
    from hexapod.scenario import load_scenario
    from hexapod.sim import Simulation
    from hexapod.studies.bench import PERTURBATIONS, perturbed

    dur = ["simulation.duration_s=2.0"] if quick else []
    off = ["output.rerun=false", "output.mcap=false"]
    sc = ROOT / "scenarios"
    readings = QUICK_READINGS if quick else tuple(READINGS)
    jobs: list[dict[str, Any]] = []

    def add(case, reading, path, overrides=(), perturb=(None,), **flags):
        base = load_scenario(path, [*dur, *overrides, *off])
        own = [*dur, *overrides, *reading_overrides(reading, base), *off]
        scn = load_scenario(path, own)
        for which in perturb:
            if which is not None:
                scn_p = load_scenario(path, perturbed(own, which, scn))
            else:
                scn_p = scn
            jobs.append({
                "index": len(jobs), "key": run_label(case, reading, which),
                "label": run_label(case, reading, which), "scenario": scn_p.to_dict(),
                "info": {"case": case, "reading": reading, "perturbation": which},
                "cost": 5 if READINGS[reading][1] == "self" else 1, **flags,
            })  # fmt: skip

    for reading in readings:
        for case, path in (("motor ankle", "paper_motor_ankle.yaml"),
                           ("passive ankle", "paper_passive_ankle.yaml")):  # fmt: skip
            add(case, reading, sc / path, perturb=(None, *PERTURBATIONS),
                traces=reading == DEFAULT_READING)  # fmt: skip
    k3s = (0.0, 3.0) if quick else K3_VALUES
    b3s = (2.5,) if quick else B3_VALUES
    for foot, angle in (("flat", 0.0), ("toe-tip", -0.3)):
        base = load_scenario(
            sc / "paper_passive_ankle.yaml", [f"locomotion.foot_angle_rad={angle}"]
        )
        sim = Simulation(base)  # the planned ankle angle at leg 1's first planned touchdown
        td = (float(sim.plan.phases[0]) % 1.0) * base.locomotion.cycle_time_s
        rest = float(sim.plan.at(td)[0, 10])
        for rest_kind, extra in (("planned", []), ("fixed", [f"ankle.spring_rest_rad={rest!r}"])):
            for k3 in k3s:
                for b3 in b3s if (foot, rest_kind) == ("flat", "planned") else (2.5,):
                    for reading in QUICK_K3_READINGS if quick else K3_READINGS:
                        add(f"K3 {foot} {rest_kind} {k3:g} {b3:g}", reading,
                            sc / "paper_passive_ankle.yaml",
                            [f"locomotion.foot_angle_rad={angle}",
                             f"ankle.stiffness_Nm_rad={k3}", f"ankle.damping_Nms_rad={b3}",
                             *extra], behaviour=True)  # fmt: skip
    if not quick:
        for reading in readings:
            for g in GAITS:
                add(f"gait {g}", reading, sc / f"gait_{g}.yaml")
            add("plain PD", reading, sc / "plain_pd.yaml")
    jobs.sort(key=lambda j: -j["cost"])  # the iterations first: the pool ends evenly
    for i, job in enumerate(jobs):
        job["index"] = i
    return jobs


# -- the report --------------------------------------------------------------------------


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, cols)
        w.writeheader()
        w.writerows(rows)


def run_study(out: Path, workers: int = 2, quick: bool = False, progress=True) -> dict[str, Any]:
    """Run every experiment and write the report into ``out``."""
    from hexapod.studies.backend import LocalBackend

    out.mkdir(parents=True, exist_ok=True)
    jobs = _jobs(quick)
    from hexapod.progress import Bar

    rows: dict[str, dict[str, Any]] = {}
    failed = 0
    with Bar(len(jobs), "run", "study paper", progress) as bar:
        for row in LocalBackend(workers, execute).run(jobs):
            row.setdefault("label", row["key"])
            rows[row["label"]] = row
            failed += row["status"] != "ok"
            if row["status"] != "ok":
                bar.write(f"  {row['label']}: {row['status']}: {row.get('error', '')}")
            bar.update(failed=failed)
    (out / "runs.json").write_text(json.dumps({"quick": quick, "rows": rows}, default=float))
    return render_study(out)


def render_study(out: Path) -> dict[str, Any]:
    """Write the report from the runs saved by :func:`run_study` (``runs.json``)."""
    saved = json.loads((out / "runs.json").read_text())
    report = _report(saved["rows"], out, saved["quick"])
    (out / "study.json").write_text(json.dumps(report, indent=2, default=float) + "\n")
    return report


#: The passive-vs-motor indices (flattened metrics keys; label, unit and display from
#: :mod:`hexapod.vocabulary`), compared with a margin: the index's convergence tolerance
#: (:data:`hexapod.studies.bench.INDICES`) or, for the two hip-drift indices that have no
#: convergence check of their own, the plain hip x error's (TOLERANCE_OF).
ANKLE_INDICES = (
    "mean_abs_power_W", "energy_per_distance_J_m", "hip_error_rms_x_m", "hip_error_rms_z_m",
    "hip_drift_x_m_per_cycle", "hip_error_detrended_rms_x_m", "torque_rms_Nm.hip",
    "torque_rms_Nm.knee", "torque_rms_Nm.ankle", "max_penetration_m",
)  # fmt: skip
TOLERANCE_OF = {"hip_drift_x_m_per_cycle": "hip_error_rms_x_m",
                "hip_error_detrended_rms_x_m": "hip_error_rms_x_m"}  # fmt: skip
#: Reported without a margin (no convergence tolerance: the peaks saturate at tau_max).
ANKLE_PLAIN = (
    "torque_peak_Nm.hip", "torque_peak_Nm.knee", "saturated_fraction.hip",
    "saturated_fraction.knee", "mean_forward_speed_m_s",
)  # fmt: skip


#: The case of ``docs/bench.json`` that measures the instantaneous sensor's convergence.
INSTANT_BENCH_CASE = "ideal sensor, motor ankle (shortest step dt_s)"


def tolerances(reading: str) -> dict[str, float]:
    """The relative tolerance of each index of :data:`hexapod.studies.bench.INDICES` in ``reading``:
    its convergence tolerance, or, where the default numerics are not converged (the
    instantaneous sensor: ``docs/bench.json`` case :data:`INSTANT_BENCH_CASE`), the measured
    error of the default numerics against the reference step when that is larger."""
    from hexapod.studies.bench import INDICES

    tol = {lbl: t for lbl, _, t in INDICES}
    bench = ROOT / "docs" / "bench.json"
    if READINGS[reading][0] != "instant" or not bench.exists():
        return tol
    sec = json.loads(bench.read_text()).get("convergence", {}).get(INSTANT_BENCH_CASE)
    if not sec:
        return tol
    errs = next(r for r in sec["rows"] if r["scheme"] == "default")["relative_error"]
    missing = [k for k in tol if k not in errs]
    if missing:
        raise ValueError(f"{bench} has no relative error of {missing}: re-run hexapod bench")
    return {k: max(t, abs(errs[k])) for k, t in tol.items()}


def _ankle_comparisons(rows, readings) -> dict[str, dict[str, dict[str, Any]]]:
    """reading -> index label -> :func:`compare` of motor (a) against passive (b)."""
    from hexapod.studies.bench import PERTURBATIONS

    out: dict[str, dict[str, dict[str, Any]]] = {}
    for reading in readings:
        runs = {}
        for case in ("motor ankle", "passive ankle"):
            runs[case] = [rows.get(run_label(case, reading, w)) for w in (None, *PERTURBATIONS)]
        if any(r is None or r["status"] != "ok" for rs in runs.values() for r in rs):
            continue
        out[reading] = {}
        tol = tolerances(reading)
        for key in ANKLE_INDICES:
            vals = {c: [r["metrics"][key] for r in rs] for c, rs in runs.items()}
            spread = {c: max(v) - min(v) for c, v in vals.items()}
            out[reading][key] = compare(vals["motor ankle"][0], vals["passive ankle"][0],
                                        spread["motor ankle"], spread["passive ankle"],
                                        tol[TOLERANCE_OF.get(key, key)])  # fmt: skip
    return out


def _fmt_cmp(c: dict[str, Any], key: str) -> str:
    ix = V.index(key)
    scale, unit = ix.scale, ix.shown_unit
    digits = 2 if scale * max(abs(c["a"]), abs(c["b"])) < 100 else 1
    f = lambda v: f"{scale * v:.{digits}f}"  # noqa: E731
    return (f"{f(c['a'])} vs {f(c['b'])} {unit} (diff {f(c['difference'])} "
            f"± {f(c['margin'])})")  # fmt: skip


#: The K_3 sweep's feet and rest angles.
K3_CONFIGS = (("flat", "planned"), ("flat", "fixed"), ("toe-tip", "planned"), ("toe-tip", "fixed"))


def _plot_fig6(plt, m0, p0, out: Path) -> None:
    """fig6_torques.png (+ .svg): leg 1 hip and knee torques, motor vs passive ankle, the
    interval means where the runs saved them (the sampled torque misses the touchdown
    impulses), +-tau_max and the metrics window."""
    from hexapod.observers import figures as fg

    runs = (
        ("motor ankle", m0, "-", fg.RUN_COLORS[0]),
        ("passive ankle", p0, "--", fg.RUN_COLORS[1]),
    )
    windows = fg.windows_by_run([r[0] for r in runs], [r[1]["tree"] for r in runs])
    # the runs' own tau_max (runs saved before it was kept: the paper's, Table 2)
    tmax = [r[1].get("torque_max_Nm", params.TORQUE_MAX_NM) for r in runs]
    mean = all("L1.hip.tau_mean_Nm" in r[1]["traces"] for r in runs)
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.4), sharex=True, layout="constrained")
    for k, (ax, joint) in enumerate(zip(axes, ("hip", "knee"), strict=True)):
        col = f"L1.{joint}.tau{'_mean' if mean else ''}_Nm"
        for name, row, style, color in runs:
            tr = row["traces"]
            ax.plot(tr["t_s"], tr[col], style, color=color, lw=0.9,
                    label=name if k == 0 else None)  # fmt: skip
        fg.torque_limits(ax, tmax, label=k == 0)
        fg.shade_windows(ax, windows, label=k == 0)
        ax.margins(y=0.08)
        ax.set_ylabel(fg.channel_heading(col)[0])
    axes[1].set_xlabel(fg.time_label())
    fig.suptitle(f"Fig. 6: leg 1 hip and knee torques, motor vs passive ankle ({DEFAULT_READING}"
                 f"{'; interval means' if mean else '; sampled'})")  # fmt: skip
    fg.legend_outside(fig, ncols=4)
    fg.save_figure(fig, out / "fig6_torques.png")


def _plot_k3(plt, k3_rows, out: Path) -> None:
    """k3_behaviour.png (+ .svg): the foot behaviour against K_3, one line per foot and rest
    angle (the legend below the panels, for all four)."""
    from hexapod.observers.figures import RUN_COLORS, legend_outside, save_figure

    fig, axes = plt.subplots(2, 2, figsize=(10, 6.4), layout="constrained")
    plots = (
        ("bounces_per_touchdown", "bounces per touchdown", 1.0),
        ("heel_touch_fraction", "fraction of stances with heel contact", 1.0),
        ("second_point_delay_s", "second point lands after [ms]", 1e3),
        ("toe_oscillation_m", "toe height peak-to-peak in stance [mm]", 1e3),
    )
    styles = ("-o", "--s", "-^", ":D")
    for k, (ax, (key, label, scale)) in enumerate(zip(axes.flat, plots, strict=True)):
        for c, (foot, rest_kind) in enumerate(K3_CONFIGS):
            sel = sorted(
                (r for r in k3_rows
                 if (r["reading"], r["foot"], r["rest_angle"], r["B3_Nms_rad"], r["status"])
                 == (DEFAULT_READING, foot, rest_kind, 2.5, "ok")),
                key=lambda r: r["K3_Nm_rad"],
            )  # fmt: skip
            xs = [max(r["K3_Nm_rad"], 0.01) for r in sel]
            ax.plot(xs, [scale * r[key] for r in sel], styles[c], ms=3.5, lw=1.2,
                    color=RUN_COLORS[c], label=f"{foot} foot, {rest_kind} rest angle"
                    if k == 0 else None)  # fmt: skip
        ax.set_xscale("log")
        if key == "heel_touch_fraction":
            ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(field_label("ankle.stiffness_Nm_rad") + "; 0 drawn at 0.01")
        ax.set_ylabel(label)
    b3_unit = V.unit_of("damping_Nms_rad")
    fig.suptitle(f"Passive ankle: foot behaviour against K_3 (B_3 = 2.5 {b3_unit}, "
                 f"{DEFAULT_READING})")  # fmt: skip
    legend_outside(fig, ncols=4)
    save_figure(fig, out / "k3_behaviour.png")


@_styled
def _report(rows, out: Path, quick: bool) -> dict[str, Any]:
    from hexapod.observers.figures import pyplot

    plt = pyplot()
    from hexapod.studies.bench import INDICES, PERTURBATIONS, REFERENCE_DT

    readings = [r for r in READINGS if any(v.get("info", {}).get("reading") == r
                                           for v in rows.values())]  # fmt: skip
    k3_readings = [r for r in K3_READINGS if r in readings and any(
        v.get("info", {}).get("reading") == r and v["label"].startswith("K3 ")
        for v in rows.values())]  # fmt: skip
    short = {r: r for r in readings}
    # finding -> reading -> (verdict, numbers)
    findings: list[dict[str, Any]] = []

    def finding(name, per_reading, threshold=""):
        verdicts = {r: per_reading.get(r, ("n/a", ""))[0] for r in readings}
        findings.append({
            "finding": name, "threshold": threshold, "verdict": across(verdicts),
            "per_reading": {r: {"verdict": v, "numbers": per_reading.get(r, ("n/a", ""))[1]}
                            for r, v in verdicts.items()},
            "numbers": per_reading.get(DEFAULT_READING, ("", "not run"))[1],
        })  # fmt: skip

    md: list[str] = []
    # 1. passive vs motor ------------------------------------------------------------------
    cmp = _ankle_comparisons(rows, readings)

    def cells(reading, keys):
        return "; ".join(f"{V.index(k).label}: " + _fmt_cmp(cmp[reading][k], k)
                         for k in keys)  # fmt: skip

    def per(labels, extra=None):
        res = {}
        for reading, c in cmp.items():
            v = combine([c[lbl]["outcome"] for lbl in labels])
            if extra:
                v = extra(reading, v)
            res[reading] = (v, cells(reading, labels))
        return res

    margin_rule = ("lower by more than the margin: the larger of the index's convergence "
                   "tolerance and the perturbation spread of the difference")  # fmt: skip
    finding("The motor-driven ankle needs less mean power than the passive one",
            per(["mean_abs_power_W", "energy_per_distance_J_m"]), margin_rule)  # fmt: skip
    finding("... and tracks the hip trajectory better (the paper's RMS x and z)",
            per(["hip_error_rms_x_m", "hip_error_rms_z_m"]), margin_rule)  # fmt: skip
    finding("... (the hip x error split: drift per cycle, RMS about the drift)",
            per(["hip_drift_x_m_per_cycle", "hip_error_detrended_rms_x_m"]),
            margin_rule)  # fmt: skip

    def peaks(reading, v):
        m = rows[run_label("motor ankle", reading)]["metrics"]
        p = rows[run_label("passive ankle", reading)]["metrics"]
        equal = all(m[f"torque_peak_Nm.{j}"] == p[f"torque_peak_Nm.{j}"] for j in ("hip", "knee"))
        return "partly" if (v == "reproduced" and equal) else v

    finding("... with lower joint torques",
            per(["torque_rms_Nm.hip", "torque_rms_Nm.knee"], peaks),
            margin_rule + "; 'partly' at best when both peaks saturate at tau_max = 400 Nm "
            "(the peaks cannot differ)")  # fmt: skip
    ankle_csv = []
    for reading, c in cmp.items():
        m = rows[run_label("motor ankle", reading)]
        p = rows[run_label("passive ankle", reading)]
        for key in ANKLE_INDICES:  # SI values; key, label and unit from the vocabulary
            ankle_csv.append({"reading": reading, "key": key, "index": V.index(key).label,
                              "unit": V.index(key).unit,
                              "motor_ankle": c[key]["a"], "passive_ankle": c[key]["b"],
                              "passive_minus_motor": c[key]["difference"],
                              "tolerance_margin": c[key]["tolerance_margin"],
                              "spread_margin": c[key]["spread_margin"],
                              "margin": c[key]["margin"],
                              "outcome": c[key]["outcome"]})  # fmt: skip
        for key in ANKLE_PLAIN:
            ankle_csv.append({"reading": reading, "key": key, "index": V.index(key).label,
                              "unit": V.index(key).unit,
                              "motor_ankle": m["metrics"][key],
                              "passive_ankle": p["metrics"][key]})  # fmt: skip
    _write_csv(out / "ankle_comparison.csv", ankle_csv)
    m0, p0 = (
        rows.get(run_label("motor ankle", DEFAULT_READING)),
        rows.get(run_label("passive ankle", DEFAULT_READING)),
    )
    if m0 and p0 and m0.get("traces") and p0.get("traces"):
        _plot_fig6(plt, m0, p0, out)
    # Delta_max per reading
    delta_rows = []
    for reading in readings:
        for case in ("motor ankle", "passive ankle"):
            r = rows.get(run_label(case, reading))
            if not r or r["status"] != "ok":
                continue
            it = r.get("iteration")
            delta_rows.append({"reading": reading, "case": case, "delta_max_m": r["delta_m"],
                               "max_penetration_m": r["metrics"]["max_penetration_m"],
                               "iterations": it["iterations"] if it else None,
                               "converged": it["converged"] if it else None,
                               "iterates_m": it["iterates"] if it else None})  # fmt: skip
    # 2. K3 sweep ---------------------------------------------------------------------------
    k3_rows = []
    for label, row in rows.items():
        if not label.startswith("K3 "):
            continue
        _, foot, rest_kind, k3, b3 = row["info"]["case"].split(" ")
        base = {"reading": row["info"]["reading"], "foot": foot, "rest_angle": rest_kind,
                "K3_Nm_rad": float(k3), "B3_Nms_rad": float(b3),
                "status": row["status"]}  # fmt: skip
        if row["status"] == "ok":
            base |= row["behaviour"] | {
                "delta_max_m": row["delta_m"],
                "E_av_J_m": row["metrics"]["energy_per_distance_J_m"],
                "hip_error_rms_x_m": row["metrics"]["hip_error_rms_x_m"],
            }
        k3_rows.append(base)
    k3_rows.sort(key=lambda r: (r["reading"], r["foot"], r["rest_angle"], r["K3_Nm_rad"],
                                r["B3_Nms_rad"]))  # fmt: skip
    _write_csv(out / "k3_sweep.csv", k3_rows)
    _plot_k3(plt, k3_rows, out)
    configs = K3_CONFIGS

    def at(reading, foot, rest_kind, k3, b3=2.5):
        for r in k3_rows:
            if (r["reading"], r["foot"], r["rest_angle"], r["K3_Nm_rad"], r["B3_Nms_rad"],
                    r["status"]) == (reading, foot, rest_kind, k3, b3, "ok"):  # fmt: skip
                return r
        return None

    k3_thresholds = {
        "K3 ~ 0: the foot jumps at touchdown":
            "bounces per touchdown at K3 = 0 above 0.5 and above those at K3 = 3",
        "K3 ~ 0.1: no oscillation, the sole lands after the heel":
            "heel first in at least half the touchdowns, fewer than 0.5 bounces per touchdown",
        "K3 ~ 3: little oscillation, the front lands after the heel":
            "heel first in at least half the touchdowns",
        "K3 ~ 1000: toe-tip walking, the heel never touches, strong oscillation":
            "the heel touches in no stance, toe peak-to-peak height above that at K3 = 3",
    }  # fmt: skip

    def k3_checks(reading, foot, rest_kind):
        checks = {}
        r0, r01, r3, r1000 = (at(reading, foot, rest_kind, k) for k in (0.0, 0.1, 3.0, 1000.0))
        names = list(k3_thresholds)
        if r0 and r3:
            checks[names[0]] = (
                r0["bounces_per_touchdown"] > max(r3["bounces_per_touchdown"], 0.5),
                f"{r0['bounces_per_touchdown']:.2f} bounces per touchdown at K3 = 0, "
                f"{r3['bounces_per_touchdown']:.2f} at K3 = 3",
            )
        if r01:
            checks[names[1]] = (
                r01["heel_first_fraction"] >= 0.5 and r01["bounces_per_touchdown"] < 0.5,
                f"heel first in {100 * r01['heel_first_fraction']:.0f} % of touchdowns, "
                f"{r01['bounces_per_touchdown']:.2f} bounces",
            )
        if r3:
            checks[names[2]] = (
                r3["heel_first_fraction"] >= 0.5,
                f"heel first in {100 * r3['heel_first_fraction']:.0f} %, toe after "
                f"{1e3 * r3['second_point_delay_s']:.1f} ms, toe p-p "
                f"{1e3 * r3['toe_oscillation_m']:.3f} mm",
            )
        if r1000 and r3:
            checks[names[3]] = (
                r1000["heel_touch_fraction"] == 0.0
                and r1000["toe_oscillation_m"] > r3["toe_oscillation_m"],
                f"heel touches in {100 * r1000['heel_touch_fraction']:.0f} % of stances; "
                f"toe p-p {1e3 * r1000['toe_oscillation_m']:.3f} mm vs "
                f"{1e3 * r3['toe_oscillation_m']:.3f} mm at K3 = 3",
            )
        return checks  # fmt: skip

    k3_found = {(rd, c): k3_checks(rd, *c) for rd in k3_readings for c in configs}
    # The paper's own case decides: flat foot (theta_i3hd = 0, Table 1), eq. (8) as written.
    # A description that holds only under another foot or rest angle is 'partly'.
    default_cfg = ("flat", "planned")
    for name, threshold in k3_thresholds.items():
        per_reading = {}
        for rd in k3_readings:
            got = k3_found[rd, default_cfg].get(name)
            if got is None:
                continue
            others = [f"{c[0]} foot, {c[1]} rest" for c in configs
                      if c != default_cfg and k3_found[rd, c].get(name, (False,))[0]]  # fmt: skip
            v = "reproduced" if got[0] else ("partly" if others else "not reproduced")
            per_reading[rd] = (v, got[1] + (f"; holds with {', '.join(others)}" if others else ""))
        if per_reading:
            finding(name, per_reading, threshold + " (flat foot, eq. 8 as written decides; "
                    "'partly' if it holds only with another foot or rest angle)")  # fmt: skip
    per_reading = {}
    for rd in k3_readings:
        spread = []
        for k3 in K3_VALUES:
            vals = [at(rd, "flat", "planned", k3, b) for b in B3_VALUES]
            vals = [v["bounces_per_touchdown"] for v in vals if v]
            if len(vals) > 1:
                spread.append(max(vals) - min(vals))
        if spread:
            worst = max(spread)
            v = "reproduced" if worst <= 0.5 else ("partly" if worst <= 1.0 else "not reproduced")
            b3s = ", ".join(f"{b:g}" for b in B3_VALUES)
            per_reading[rd] = (v, f"largest change of bounces per touchdown over B3 = "
                               f"{b3s}: {worst:.2f}")  # fmt: skip
    if per_reading:
        finding("The behaviours depend little on B_3", per_reading,
                "bounces per touchdown change by at most 0.5 over B_3 (partly: 1.0)")  # fmt: skip
    # 3. gaits --------------------------------------------------------------------------------
    gait_rows = []
    for row in rows.values():
        case = row.get("info", {}).get("case", "")
        if row.get("info", {}).get("perturbation") is None and (
            case.startswith("gait ") or case in ("plain PD", "motor ankle")
        ):
            mt = row.get("metrics", {})
            gait_rows.append({
                "reading": row["info"]["reading"], "run": case, "status": row["status"],
                "E_av_J_m": mt.get("energy_per_distance_J_m"),
                "power_W": mt.get("mean_abs_power_W"),
                "hip_error_rms_x_m": mt.get("hip_error_rms_x_m"),
                "hip_drift_x_m_per_cycle": mt.get("hip_drift_x_m_per_cycle"),
                "hip_error_detrended_rms_x_m": mt.get("hip_error_detrended_rms_x_m"),
                "hip_error_rms_z_m": mt.get("hip_error_rms_z_m"),
                "speed_m_s": mt.get("mean_forward_speed_m_s"),
                "ground_force_over_weight": (
                    mt.get("mean_vertical_ground_force_N", 0) / mt.get("weight_N", 1)),
            })  # fmt: skip
    order = ["motor ankle", *[f"gait {g}" for g in GAITS], "plain PD"]
    gait_rows.sort(key=lambda r: (readings.index(r["reading"]), order.index(r["run"])))
    _write_csv(out / "gaits.csv", gait_rows)
    per_reading = {}
    for rd in readings:
        gs = [r for r in gait_rows if r["reading"] == rd and r["run"].startswith("gait ")]
        if not gs:
            continue
        good = all(r["status"] == "ok" and abs(r["ground_force_over_weight"] - 1) < 0.02
                   for r in gs)  # fmt: skip
        per_reading[rd] = ("reproduced" if good else "not reproduced",
                           f"{sum(r['status'] == 'ok' for r in gs)} of {len(gs)} gaits walk at "
                           + ", ".join(f"{r['speed_m_s']:.3f}" for r in gs if r["speed_m_s"])
                           + " m/s")  # fmt: skip
    if per_reading:
        finding("The model simulates the different walking gaits", per_reading,
                "every gait walks with the mean ground force within 2 % of the weight")  # fmt: skip
    # 4. model checks -------------------------------------------------------------------------
    bench = ROOT / "docs" / "bench.json"
    conv = None
    if bench.exists():
        acc = json.loads(bench.read_text()).get("convergence", {})
        conv = {case: (next((r for r in sec["rows"] if r["scheme"] == "default"), None),
                       sec.get("spread_within_tolerance"))
                for case, sec in acc.items()}  # fmt: skip
    balance = {
        c: rows[run_label(c, DEFAULT_READING)]["metrics"]["mean_vertical_ground_force_N"]
        / rows[run_label(c, DEFAULT_READING)]["metrics"]["weight_N"]
        for c in ("motor ankle", "passive ankle")
        if run_label(c, DEFAULT_READING) in rows
    }

    # the report ------------------------------------------------------------------------------
    def kinds(f):
        return {v["verdict"] for v in f["per_reading"].values()} - {"n/a"}

    everywhere = [f for f in findings if kinds(f) == {"reproduced"}]
    split = [f for f in findings if "reproduced" in kinds(f) and len(kinds(f)) > 1]
    partly = [f for f in findings if "reproduced" not in kinds(f) and "partly" in kinds(f)]
    never = [f for f in findings if not kinds(f) & {"reproduced", "partly"}]

    sensor_name = {"lag": "with the 1 ms sensor", "instant": "with the instantaneous sensor"}
    delta_name = {"all": "with Delta_max on all points", "support": "with Delta_max on the "
                  "support points", "self": "with the self-consistent Delta_max"}  # fmt: skip

    def depends(f) -> str:
        """Which open point a split verdict follows: the sensor, Delta_max, or both."""
        got = {r: v["verdict"] for r, v in f["per_reading"].items() if v["verdict"] != "n/a"}
        for axis, nm, what in ((0, sensor_name, "the force sensor"),
                               (1, delta_name, "Delta_max")):  # fmt: skip
            groups: dict[str, set[str]] = {}
            for r, v in got.items():
                groups.setdefault(READINGS[r][axis], set()).add(v)
            if len(groups) > 1 and all(len(g) == 1 for g in groups.values()):
                return f"depends on {what}: " + ", ".join(
                    f"{next(iter(g))} {nm[k]}" for k, g in groups.items()
                )
        return f["verdict"]

    def names(fs, why=False):
        return "; ".join(f"*{f['finding'].removeprefix('... ')}*"
                         + (f" ({f['verdict']})" if why else "") for f in fs) or "none"  # fmt: skip

    hip_txt = ""
    if DEFAULT_READING in cmp:
        hc = cmp[DEFAULT_READING]
        hip_txt = (
            "The hip's x error is mostly a steady drift: in the default reading the robot "
            f"runs {1e3 * hc['hip_drift_x_m_per_cycle']['a']:.1f} mm per cycle ahead of its "
            f"plan (passive ankle {1e3 * hc['hip_drift_x_m_per_cycle']['b']:.1f} mm; not the plan "
            "nor slip in the soil: the stance leg over-strokes, which points to the cascade's "
            "force loop, [docs/model.md](../model.md)), so the paper's plain RMS "
            f"({1e3 * hc['hip_error_rms_x_m']['a']:.1f} mm at 4 s) grows with the walk's length "
            "while the RMS about the drift "
            f"({1e3 * hc['hip_error_detrended_rms_x_m']['a']:.1f} mm) does not; both are "
            "reported beside it. "
        )
    inst_tol = tolerances("instant, all points")
    instant_err = ", ".join(
        f"{V.index(k).label} {100 * t:.3g} %" for k, t in inst_tol.items()
        if t > next(x for n, _, x in INDICES if n == k)
    ) or "no index beyond its tolerance"  # fmt: skip
    depending = (
        "; ".join(f"*{f['finding'].removeprefix('... ')}* ({depends(f)})" for f in split) or "none"
    )
    md += [
        "# Reproducing Silva, Machado & Jesus (2006)",
        "",
        "**Summary.** The paper simulates its hexapod walking on compact clay and reports that "
        "a motor-driven ankle needs less power than a passive spring-dashpot one, tracks the "
        "hip trajectory better with lower joint torques, that the passive ankle's behaviour "
        "at touchdown changes with its stiffness K_3 in four described ways and little with "
        "its damping B_3, and that the model walks in the six periodic gaits. We evaluate "
        f"each finding under {len(readings)} readings of the model's two open points (the "
        "foot-force sensor: a 1 ms lag or instantaneous; Delta_max of eq. (11): static on all "
        "points, static on the support legs' points, or self-consistent), and count a "
        "difference only when it exceeds both the index's convergence tolerance and the "
        "spread of three tiny perturbations. "
        f"Holding in every reading: {names(everywhere)}. "
        f"Depending on the reading: {depending}. "
        f"Only partly, in every reading: {names(partly)}. "
        f"Not reproduced in any reading: {names(never)}. The instantaneous sensor's "
        f"touchdown is not converged at the default numerics ({instant_err} against the "
        "reference step, [bench.md](../bench.md)): in its readings the "
        "margin is that measured error where it exceeds the tolerance, so those verdicts "
        f"are the weaker ones. {hip_txt}The K_3 descriptions are words, not numbers: the "
        "thresholds that decide them are ours and listed with each.",
        "",
        f"Generated by `hexapod study paper{' --quick' if quick else ''} --out {out}` (or "
        f"`python scripts/reproduce_paper.py{' --quick' if quick else ''} --out {out}`)"
        + (
            " in **quick mode** (2 s walks, two readings, few K_3 values): numbers for "
            "checking the code only."
            if quick
            else "; 4 s walks, default numerics, Table 1 and 2 values."
        ),
        "Nothing was tuned to match the paper: every value is Table 1/2's or a documented "
        "choice of [docs/model.md](../model.md).",
        "",
        "## Readings",
        "",
        "| reading | force sensor | Delta_max of eq. (11) |",
        "|---|---|---|",
    ]
    sensor_txt = {"lag": "first-order lag, T_s = 1 ms (the default)",
                  "instant": "instantaneous (T_s = 0)"}  # fmt: skip
    delta_txt = {
        "all": "W / (2 n K_z): static on all 2n heel/toe points (the default)",
        "support": "W / (2 n_s K_z), n_s = legs in support (3) = W / (2 n beta K_z) at "
                   "beta = 0.5",
        "self": "self-consistent: the run's own maximum penetration (fixed point, "
                "`ground.max_penetration_m: self_consistent`)",
    }  # fmt: skip
    md += [f"| {r} | {sensor_txt[READINGS[r][0]]} | {delta_txt[READINGS[r][1]]} |"
           for r in readings]  # fmt: skip
    md += [
        "",
        "Delta_max and the maximum penetration it gives (whole cycles after the first); the "
        "self-consistent value stops at the first iterate within 1 % of its run's maximum "
        "penetration, from W / (2 n K_z):",
        "",
        "| reading | case | Delta_max [um] | max penetration [um] | iterations |",
        "|---|---|---|---|---|",
    ]
    for d in delta_rows:
        it = (f"{d['iterations']} ({'converged' if d['converged'] else 'NOT converged'}: "
              + " -> ".join(f"{1e6 * a:.1f}" for a, _ in d["iterates_m"]) + ")"
              if d["iterations"] else "-")  # fmt: skip
        md.append(f"| {d['reading']} | {d['case']} | {1e6 * d['delta_max_m']:.1f} | "
                  f"{1e6 * d['max_penetration_m']:.1f} | {it} |")  # fmt: skip
    md += [
        "",
        "## Findings",
        "",
        "Verdict per reading: reproduced, partly, tie (the difference is inside the margin), "
        "not reproduced (the reverse beyond the margin, or the description fails); "
        "n/a: not run in that reading. Numbers: motor vs passive (difference ± margin); "
        "the per-reading numbers are in [study.json](study.json) and the CSV files.",
        "",
        "| the paper reports | verdict over readings | "
        + " | ".join(short[r] for r in readings)
        + " |",
        "|---|---|" + "---|" * len(readings),
    ]
    for f in findings:
        md.append(f"| {f['finding']} | **{f['verdict']}** | "
                  + " | ".join(f["per_reading"][r]["verdict"] for r in readings)
                  + " |")  # fmt: skip
    md += ["", "What decides each verdict:", ""]
    md += [f"- *{f['finding']}*: {f['threshold']}." for f in findings]
    md += [
        "",
        "## 1. Passive vs motor-driven ankle",
        "",
        "Table 2's gains, tau_max = 400 Nm, tripod gait, compact clay; indices over the "
        "whole cycles after the first ([ankle_comparison.csv](ankle_comparison.csv), one row "
        "per reading and index). Each cell: motor vs passive (passive - motor ± margin). "
        "The margin is the larger of the convergence tolerance of the index "
        "("
        + ", ".join(f"{V.index(k).label} {100 * tol:g} %" for k, _, tol in INDICES)
        + "; from [bench.md](../bench.md); the hip drift indices take the hip error RMS x's) "
        "and the sum of the "
        "two cases' perturbation spreads (" + ", ".join(PERTURBATIONS) + "). With the "
        "instantaneous sensor the default numerics are not converged: there the tolerance "
        f"is replaced by the measured error of bench's '{INSTANT_BENCH_CASE}' case where "
        "that is larger ("
        + ", ".join(
            f"{V.index(k).label} {100 * t:.3g} %"
            for k, t in tolerances("instant, all points").items()
        )
        + "), for both ankles and every Delta_max.",
        "",
        "| index | " + " | ".join(short[r] for r in cmp) + " |",
        "|---|" + "---|" * len(cmp),
    ]
    for key in ANKLE_INDICES:
        cs = []
        for r in cmp:
            c = cmp[r][key]
            mark = {"lower": "motor lower", "higher": "motor higher", "tie": "tie"}[c["outcome"]]
            cs.append(f"{_fmt_cmp(c, key)}: {mark}")
        md.append(f"| {V.index(key).heading} | " + " | ".join(cs) + " |")
    for key in ANKLE_PLAIN:
        ix = V.index(key)
        cs = []
        for r in cmp:
            unit, (a, b) = ix.row([rows[run_label(f"{side} ankle", r)]["metrics"][key]
                                   for side in ("motor", "passive")])  # fmt: skip
            cs.append(f"{a} vs {b} {unit}")
        md.append(f"| {ix.label} (no margin) | " + " | ".join(cs) + " |")
    md += [
        "",
        "![Fig. 6](fig6_torques.png)",
        "",
        "With the instantaneous sensor the peaks are torque spikes at touchdown, where the "
        "cascade's force loop meets the near-rigid clay: both cases saturate at tau_max "
        "there, so the peak cannot separate them (the torque finding is then 'partly' at "
        "best). With the 1 ms sensor neither case saturates and the motor ankle's peaks "
        "are lower too (no margin: peaks have no convergence check).",
        "",
        "**Hip tracking.** Both ankles walk faster than planned in every reading (forward "
        "speed row), so the hip's x error grows linearly and its plain RMS (the paper's "
        "index) depends on the walk's length; "
        "`hip_drift_x_m_per_cycle` (the slope of the error, per gait cycle) and "
        "`hip_error_detrended_rms_x_m` (the RMS about each leg's line) split it into the "
        "speed error and the tracking error proper (`metrics.json`, "
        "[docs/model.md](../model.md) explains where the drift comes from).",
        "",
        "## 2. Passive ankle: K_3 and B_3",
        "",
        "Foot behaviour measured from the contact data of every whole stance after the "
        "first cycle: bounces per touchdown (contact of heel or toe lost and regained "
        "before lift-off), which point lands first and how long after it the other does, "
        "whether the heel touches at all, and the peak-to-peak height of heel and toe from "
        "first contact to lift-off. Two readings of eq. (8): the spring pulls toward the "
        "planned ankle angle theta_i3d(t) (as written), or toward a fixed angle (the "
        "planned angle at touchdown). Foot angles: flat (0) and toe-tip (-0.3 rad). Run with "
        "the default sensor under the Delta_max readings "
        + ", ".join(k3_readings)
        + " ([k3_sweep.csv](k3_sweep.csv)); the figure is the default reading.",
        "",
        "![K3 behaviour](k3_behaviour.png)",
        "",
    ]
    for rd in k3_readings:
        md += [
            f"**{rd}**",
            "",
            "| the paper's K_3 description (our threshold) | "
            + " | ".join(f"{f} foot, {r} rest" for f, r in configs)
            + " |",
            "|---|" + "---|" * len(configs),
        ]
        for name, threshold in k3_thresholds.items():
            cs = []
            for c in configs:
                hit = k3_found[rd, c].get(name)
                cs.append(("yes: " if hit[0] else "no: ") + hit[1] if hit else "n/a")
            md.append(f"| {name} ({threshold}) | " + " | ".join(cs) + " |")
        hits = {c: sum(ok for ok, _ in k3_found[rd, c].values()) for c in configs}
        top = max(hits.values())
        md += ["", f"Best match in {rd}: "
               + ", ".join(f"{c[0]} foot with the {c[1]} rest angle" for c in configs
                           if hits[c] == top)
               + f" ({top} of {len(k3_thresholds)} descriptions).", ""]  # fmt: skip
    md += [
        "Where a description is not reproduced, the likely reasons: the paper gives "
        "no numbers for these behaviours, only words, so thresholds are ours (a bounce is "
        "any loss of contact; 'heel first' is the first sample in contact); the planned "
        "foot angle at touchdown and the early landing of our feet (their segment sags "
        "about 1 cm on the weak vertical spine springs during the swing) decide which "
        "point lands first more than K_3 does.",
        "",
        "## 3. Gaits, and the cascade against plain PD",
        "",
        f"{DEFAULT_READING} ([gaits.csv](gaits.csv) has every reading):",
        "",
        "| run | status | E_av [J/m] | power [W] | hip err x [mm] | hip x drift [mm/cycle] "
        "| hip x about drift [mm] | hip err z [mm] | speed [m/s] | ground force / weight |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in gait_rows:
        if r["reading"] != DEFAULT_READING:
            continue
        if r["status"] == "ok":
            md.append(
                f"| {r['run']} | ok | {r['E_av_J_m']:.1f} | {r['power_W']:.1f} | "
                f"{1e3 * r['hip_error_rms_x_m']:.2f} | {1e3 * r['hip_drift_x_m_per_cycle']:.2f} "
                f"| {1e3 * r['hip_error_detrended_rms_x_m']:.2f} | "
                f"{1e3 * r['hip_error_rms_z_m']:.2f} | "
                f"{r['speed_m_s']:.3f} | {r['ground_force_over_weight']:.4f} |"
            )
        else:
            md.append(f"| {r['run']} | {r['status']} | | | | | | | | |")
    gruns = [o for o in order if any(r["run"] == o for r in gait_rows)]
    md += ["", "E_av [J/m] in every reading:", "",
           "| run | " + " | ".join(short[r] for r in readings) + " |",
           "|---|" + "---|" * len(readings)]  # fmt: skip
    for g in gruns:
        cs = []
        for rd in readings:
            hit = [r for r in gait_rows if r["run"] == g and r["reading"] == rd]
            cs.append(f"{hit[0]['E_av_J_m']:.1f}" if hit and hit[0]["status"] == "ok"
                      else (hit[0]["status"] if hit else ""))  # fmt: skip
        md.append(f"| {g} | " + " | ".join(cs) + " |")
    md += [
        "",
        "## 4. Model checks",
        "",
        f"- Momentum balance ({DEFAULT_READING}): the mean vertical ground force over the "
        "window equals the weight to "
        + ", ".join(f"{c} {100 * (v - 1):+.3f} %" for c, v in balance.items())
        + ".",
        "- Dynamics: MuJoCo's inverse dynamics of a leg equals an independent Lagrangian "
        "computation (`tests/test_model.py`, run in CI).",
        "- Kinematics: MuJoCo's sites equal the planner's forward kinematics "
        "(`tests/test_model.py`, `tests/test_cli.py`).",
    ]
    if conv:
        for case, (r, spread_ok) in conv.items():
            if r:
                worst = max(r["relative_error"].items(), key=lambda kv: abs(kv[1]))
                md.append(
                    f"- Convergence ({case}, default numerics against a fixed "
                    f"{REFERENCE_DT:g} s step, [bench.md](../bench.md)): within every "
                    f"tolerance: {r['within_tolerance']}, perturbation spreads within "
                    f"tolerance: {spread_ok}; largest error {V.index(worst[0]).label} "
                    f"{100 * worst[1]:+.2f} %."
                )
    md += [
        "",
        "## Choices (none tuned to match the paper)",
        "",
        "- Fixed rest angle (the second reading of eq. 8): the planned ankle angle at leg 1's "
        "first planned touchdown, for each foot angle.",
        "- Toe-tip walking: foot angle -0.3 rad (`scenarios/toe_tip_walking.yaml`).",
        "- A bounce is any loss of contact of both heel and toe between the first touchdown "
        "and the planned lift-off; 'first' is the first 1 ms sample with contact.",
        "- The paper's own case decides a K_3 verdict: flat foot (theta_i3hd = 0) and eq. (8) "
        "as written; a description that holds only under another foot or rest angle is "
        "'partly'.",
        "- The K_3 x B_3 section is run with the 1 ms sensor only: the instantaneous sensor's "
        "touchdown is not converged ([bench.md](../bench.md)), and touchdown is what the "
        "descriptions are about.",
        "- Margins: the convergence tolerances and perturbations of `hexapod bench` "
        "(`hexapod.studies.bench.INDICES`, `PERTURBATIONS`), applied to each case in each reading "
        "(the self-consistent reading iterates again for each perturbed run).",
    ]
    (out / "README.md").write_text("\n".join(md) + "\n")
    return {
        "readings": {r: {"sensor": READINGS[r][0], "delta_max": READINGS[r][1]}
                     for r in readings},
        "findings": findings,
        "delta_max": delta_rows,
        "ankle_comparison": cmp,
        "balance": balance,
    }  # fmt: skip
