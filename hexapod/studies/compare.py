"""Side-by-side comparison of scenarios (``hexapod compare``, :func:`compare`).

Input: scenarios (files or objects), an output folder, a worker count.
Output: each run's own folder (``<out>/<name>/``), ``comparison.csv`` (one row per index,
one column per scenario, plus the ratio to the first), ``comparison.md`` (the table and the
figures) and PNG figures in the manner of the paper's Fig. 6: ``torques.png`` (tau_11m and
tau_12m against time, tau_max marked), ``hip_errors.png`` (leg 1 hip tracking error, x and
z) and ``power.png`` (total absolute joint power).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hexapod import vocabulary as V
from hexapod.runner import RunOutcome, claim_folder, run_to_dir
from hexapod.scenario import Scenario, load_scenario, scenario_from_dict


@dataclass
class Comparison:
    out: Path
    names: list[str]
    outcomes: list[RunOutcome]
    table: list[dict[str, Any]] = field(default_factory=list)  # one row per index
    figures: list[Path] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(o.status == "ok" for o in self.outcomes)

    def format_table(self) -> str:
        w0 = max(len(r["index"]) for r in self.table)
        w = max(12, *(len(n) for n in self.names))
        head = f"  {'index':<{w0}}  {'unit':<4}" + "".join(f"  {n:>{w}}" for n in self.names)
        head += "".join(f"  {'ratio ' + str(i + 2):>9}" for i in range(len(self.names) - 1))
        lines = [head, "  " + "-" * (len(head) - 2)]
        for r in self.table:
            ix = V.index(r["key"])
            vals = "".join(f"  {ix.text(v):>{w}}" for v in r["values"])
            ratios = "".join(f"  {_fmt(x, ratio=True):>9}" for x in r["ratios"][1:])
            lines.append(f"  {r['index']:<{w0}}  {r['unit']:<4}{vals}{ratios}")
        return "\n".join(lines)


def _fmt(x, ratio=False) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:.3f}" if ratio else f"{x:.4g}"


def _metric(metrics: dict, key: str) -> float | None:
    if metrics.get("status") != "ok":
        return None
    return V.flatten(metrics).get(key)


def _run_one(job: dict[str, Any]) -> dict[str, Any]:
    """One scenario of a comparison, run into its folder (a job of
    :mod:`hexapod.studies.backend`)."""
    o = run_to_dir(scenario_from_dict(job["scenario"]), Path(job["out"]))
    return {"index": job["index"], "key": job["key"], "status": o.status,
            "metrics": o.metrics, "error": o.error}  # fmt: skip


def compare(
    scenarios: list[Scenario | str | Path],
    out: str | Path,
    workers: int | None = None,
    overrides: list[str] = (),
    progress=None,
    claim: str = "exclusive",
    backend: str = "local",
    address: str | None = None,
) -> Comparison:
    """Run ``scenarios`` (in parallel, on the ``backend`` of :mod:`hexapod.studies.backend`:
    "local" worker processes or "ray" at ``address``) and write the comparison into ``out``.

    ``overrides`` (``section.key=value``) apply to every scenario. ``progress(name,
    outcome)`` is called as each run finishes. The first scenario is the reference of the
    ratios. ``out`` is claimed as a run folder is (:func:`hexapod.runner.claim_folder`,
    marker comparison.md; ``claim`` "fresh" picks a new name on a clash): ``Comparison.out``
    is the folder used. Each scenario gets its own folder, ``<name>``, ``<name>-2``, ...
    """
    scns = []
    for s in scenarios:
        if isinstance(s, Scenario):
            s = scenario_from_dict(s.to_dict(), overrides) if overrides else s
        else:
            s = load_scenario(s, overrides)
        scns.append(s)
    if len(scns) < 2:
        raise ValueError("compare needs at least two scenarios")
    names: list[str] = []
    for s in scns:  # unique folder names (a name may itself look like "a-2")
        name, k = s.name, 1
        while name in names:
            k += 1
            name = f"{s.name}-{k}"
        names.append(name)
    out, marker = claim_folder(Path(out), claim, marker="comparison.md")
    with marker:
        marker.write("# Scenario comparison\n\n(running)\n")
    jobs = [{"index": i, "key": n, "scenario": s.to_dict(), "out": str(out / n)}
            for i, (s, n) in enumerate(zip(scns, names, strict=True))]  # fmt: skip
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    outcomes: list[RunOutcome | None] = [None] * len(jobs)
    from hexapod.studies.backend import make_backend

    runner = make_backend(backend, workers, address, execute_fn=_run_one)
    for row in runner.run(jobs):  # a worker that dies costs its run only (status "died")
        i = row["index"]
        outcomes[i] = RunOutcome(out / names[i], row["status"], row.get("metrics") or {},
                                 row.get("error") or None)  # fmt: skip
        if progress:
            progress(names[i], outcomes[i])
    cmp = Comparison(out, names, outcomes)
    for key in V.COMPARED:  # values in SI units (the vocabulary's display units in reports)
        ix = V.index(key)
        vals = [_metric(o.metrics, key) for o in outcomes]
        first = vals[0]
        ratios = [None if (v is None or not first) else v / first for v in vals]
        cmp.table.append(
            {
                "index": ix.label,
                "key": key,
                "unit": ix.shown_unit,
                "si_unit": ix.unit,
                "values": vals,
                "ratios": ratios,
            }
        )
    _write_csv(cmp, scns)
    cmp.figures = _figures(cmp, scns)
    _write_markdown(cmp, scns)
    return cmp


def _write_csv(cmp: Comparison, scns) -> None:
    with (cmp.out / "comparison.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        # one row per index: its metrics.json key, label and SI unit, the values in SI
        w.writerow(["key", "index", "unit", *cmp.names,
                    *[f"ratio_{n}" for n in cmp.names[1:]]])  # fmt: skip
        for r in cmp.table:
            vals = ["" if v is None else f"{v:.10g}" for v in r["values"]]
            ratios = ["" if v is None else f"{v:.10g}" for v in r["ratios"][1:]]
            w.writerow([r["key"], r["index"], r["si_unit"], *vals, *ratios])


def _figures(cmp: Comparison, scns) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hexapod.observers.outputs import read_timeseries

    series = []
    for name, o in zip(cmp.names, cmp.outcomes, strict=True):
        if (o.out / "timeseries.csv").is_file():
            cols, data = read_timeseries(o.out / "timeseries.csv")
            series.append((name, {c: data[:, k] for k, c in enumerate(cols)}))
    tmax = max(s.control.torque_max_Nm for s in scns)
    paths = []

    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, dpi=90)
    panels = (("L1.hip.tau_Nm", r"$\tau_{11m}$ hip"), ("L1.knee.tau_Nm", r"$\tau_{12m}$ knee"))
    for ax, (col, label) in zip(axes, panels, strict=True):
        for name, d in series:
            ax.plot(d["t_s"], d[col], lw=0.8, label=name)
        for sign in (1, -1):
            ax.axhline(sign * tmax, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"{label} [Nm]")
        ax.grid(alpha=0.3)
    axes[0].set_title(rf"Leg 1 joint torques ($\tau_{{max}}$ = {tmax:g} Nm dashed)")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("t [s]")
    paths.append(_save(fig, cmp.out / "torques.png"))

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True, dpi=90)
    for ax, axis in zip(axes, ("x", "z"), strict=True):
        for name, d in series:
            ax.plot(d["t_s"], 1e3 * (d[f"L1.hip.{axis}_m"] - d[f"L1.hip.{axis}_des_m"]), lw=0.8,
                    label=name)  # fmt: skip
        ax.set_ylabel(f"hip {axis} error [mm]")
        ax.grid(alpha=0.3)
    axes[0].set_title("Leg 1 hip tracking error (actual - planned)")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("t [s]")
    paths.append(_save(fig, cmp.out / "hip_errors.png"))

    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=90)
    for name, d in series:
        ax.plot(d["t_s"], d["power_W"], lw=0.8, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"$\sum |\tau \dot\theta|$ [W]")
    ax.set_title("Total absolute joint power")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    paths.append(_save(fig, cmp.out / "power.png"))
    return paths


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def _write_markdown(cmp: Comparison, scns) -> None:
    names = cmp.names
    lines = ["# Scenario comparison", ""]
    for n, s, o in zip(names, scns, cmp.outcomes, strict=True):
        m = o.metrics
        status = "ok" if o.status == "ok" else f"**{o.status}**: {o.error}"
        extra = (f", metrics over t = [{m['window_s'][0]:g}, {m['window_s'][1]:g}] s"
                 if o.status == "ok" else "")  # fmt: skip
        lines.append(f"- `{n}`: {s.simulation.duration_s:g} s, dt {s.simulation.dt_s:g} s, "
                     f"ankle {s.ankle.mode}, control {s.control.law}, gait "
                     f"{s.locomotion.gait} ({status}{extra}); outputs in `{n}/`")  # fmt: skip
    lines += ["", "| index | unit | " + " | ".join(names) + " | "
              + " | ".join(f"ratio {n} / {names[0]}" for n in names[1:]) + " |",
              "|---|---|" + "---|" * (2 * len(names) - 1)]  # fmt: skip
    for r in cmp.table:
        vals = " | ".join(V.index(r["key"]).text(v) for v in r["values"])
        ratios = " | ".join(_fmt(x, ratio=True) for x in r["ratios"][1:])
        lines.append(f"| {r['index']} | {r['unit']} | {vals} | {ratios} |")
    lines.append("")
    for p in cmp.figures:
        lines += [f"![{p.stem}]({p.name})", ""]
    (cmp.out / "comparison.md").write_text("\n".join(lines))
