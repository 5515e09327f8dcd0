"""Side-by-side comparison of scenarios (``hexapod compare``, :func:`compare`).

Input: scenarios (files or objects), an output folder, a worker count.
Output: each run's own folder (``<out>/<name>/``), ``comparison.csv`` (one row per index,
one column per scenario, plus the ratio to the first), ``comparison.md`` (the table and the
figures) and figures in the manner of the paper's Fig. 6, each as a 150 dpi PNG and an SVG:
``torques`` (tau_11m and tau_12m against time, interval means, +-tau_max marked),
``hip_errors`` (leg 1 hip tracking error, x and z) and ``power`` (mechanical power of the
motor-driven joints), the metrics window of each run shaded.
"""

from __future__ import annotations

import contextlib
import csv
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hexapod import vocabulary as V
from hexapod.observers.figures import styled as _styled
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
        """The table as the CLI prints it: one row per index, its unit (chosen by the row's
        magnitude, :meth:`hexapod.vocabulary.Index.row`), each run's value, the ratios to
        the first run; every column aligned."""
        cells = [(r["index"], *V.index(r["key"]).row(r["values"])) for r in self.table]
        w0 = max(len("index"), *(len(c[0]) for c in cells))
        wu = max(len("unit"), *(len(c[1]) for c in cells))
        w = max(12, *(len(n) for n in self.names), *(len(t) for c in cells for t in c[2]))
        head = f"  {'index':<{w0}}  {'unit':<{wu}}" + "".join(f"  {n:>{w}}" for n in self.names)
        head += "".join(f"  {'ratio ' + str(i + 2):>9}" for i in range(len(self.names) - 1))
        lines = [head, "  " + "-" * (len(head) - 2)]
        for (label, unit, texts), r in zip(cells, self.table, strict=True):
            vals = "".join(f"  {t:>{w}}" for t in texts)
            ratios = "".join(f"  {_fmt(x, ratio=True):>9}" for x in r["ratios"][1:])
            lines.append(f"  {label:<{w0}}  {unit:<{wu}}{vals}{ratios}")
        lines += [f"  {line}" for line in self.convergence_lines()]
        return "\n".join(lines)

    @property
    def checks(self) -> dict[str, dict[str, Any]]:
        """The convergence check of each run that has one (metrics.json ``convergence``)."""
        return {n: o.metrics[V.CONVERGENCE] for n, o in zip(self.names, self.outcomes, strict=True)
                if isinstance(o.metrics.get(V.CONVERGENCE), dict)}  # fmt: skip

    def convergence_lines(self) -> list[str]:
        """One line per run with a convergence check: its verdict and worst index (none
        when no run has one)."""
        from hexapod.convergence import settings_text, verdict

        checks = self.checks
        if not checks:
            return []
        w = max(len(n) for n in checks)
        lines = ["", "convergence check (each run again with tighter numerics):"]
        for n, conv in checks.items():
            lines.append(f"  {n:<{w}}  at {settings_text(conv)}: {verdict(conv)}")
        return lines


def _fmt(x, ratio=False) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:.3f}" if ratio else f"{x:.4g}"


def _run_one(job: dict[str, Any]) -> dict[str, Any]:
    """One scenario of a comparison, run into its folder (a job of
    :mod:`hexapod.studies.backend`). With ``ship`` (Ray: the node may not share the caller's
    file system) it runs into a temporary folder of the node instead, and the row carries
    the folder's files back (``files``: name -> bytes) for the caller to write
    (:func:`hexapod.studies.backend.land`)."""
    scn = scenario_from_dict(job["scenario"])
    if not job.get("ship"):
        o = run_to_dir(scn, Path(job["out"]))
        return {"index": job["index"], "key": job["key"], "status": o.status,
                "metrics": o.metrics, "error": o.error}  # fmt: skip
    from hexapod.studies.backend import run_shipped

    o, files = run_shipped(scn, Path(job["out"]).name)
    return {"index": job["index"], "key": job["key"], "status": o.status,
            "metrics": o.metrics, "error": o.error, "files": files}  # fmt: skip


def compare(
    scenarios: list[Scenario | str | Path],
    out: str | Path,
    workers: int | None = None,
    overrides: list[str] = (),
    progress=None,
    claim: str = "exclusive",
    backend: str = "local",
    address: str | None = None,
    connect_timeout: float | None = None,
    overwrite: bool = False,
    option: str = "out=",
) -> Comparison:
    """Run ``scenarios`` (in parallel, on the ``backend`` of :mod:`hexapod.studies.backend`:
    "local" worker processes or "ray" at ``address``) and write the comparison into ``out``.

    ``overrides`` (``section.key=value``) apply to every scenario. ``progress(name,
    outcome)`` is called as each run finishes. The first scenario is the reference of the
    ratios. ``out`` is claimed as a run folder is (:func:`hexapod.runner.claim_folder`,
    marker comparison.md): a folder that holds a comparison already is refused
    (:class:`~hexapod.runner.FolderTaken`), unless ``overwrite`` (the old comparison is
    removed first) or ``claim`` "fresh" (a new folder beside it, ``out-2``, ...):
    ``Comparison.out`` is the folder used. Each scenario gets its own folder, ``<name>``,
    ``<name>-2``, ... ``option`` is how errors name the folder (the CLI's ``--out``).
    """
    import shutil

    from hexapod.runner import FolderTaken

    out = Path(out)
    if claim not in ("exclusive", "fresh"):
        raise ValueError(f"claim={claim!r}: allowed: 'exclusive' (refuse a folder that holds a "
                         "comparison), 'fresh' (a new folder beside it)")  # fmt: skip
    taken = (out / "comparison.md").is_file()
    if taken and claim == "exclusive" and not overwrite:
        if option == "out=":  # the Python API's words
            raise FolderTaken(f"out={str(out)!r}: that folder already holds a comparison "
                              "(comparison.md): pass overwrite=True to replace it, "
                              "claim='fresh' for a new folder beside it (Comparison.out names "
                              "it), or choose another out=")  # fmt: skip
        raise FolderTaken(f"{option} {out}/ already holds a comparison (comparison.md): choose "
                          f"another {option}, or remove that folder")  # fmt: skip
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
    from hexapod.studies.backend import RAY_CONNECT_TIMEOUT_S, BackendError, land, make_backend

    workers = max(1, min(workers or os.cpu_count() or 1, len(scns)))
    runner = make_backend(backend, workers, address, execute_fn=_run_one,
                          connect_timeout=connect_timeout or RAY_CONNECT_TIMEOUT_S)  # fmt: skip
    try:  # Ray, once started, is closed whatever happens (a folder taken, an interruption)
        if hasattr(runner, "connect"):  # a cluster that does not answer: before any folder
            runner.connect()
        if overwrite and taken and claim == "exclusive":  # only a comparison's folder
            shutil.rmtree(out)
        out, marker = claim_folder(out, claim, marker="comparison.md")
        with marker:
            marker.write("# Scenario comparison\n\n(running)\n")
        # on Ray a run's folder is written on the node that ran it: its files come back in
        # its row (no shared file system is assumed)
        ship = getattr(runner, "name", "") == "ray"
        jobs = [{"index": i, "key": n, "scenario": s.to_dict(), "out": str(out / n), "ship": ship}
                for i, (s, n) in enumerate(zip(scns, names, strict=True))]  # fmt: skip
        outcomes: list[RunOutcome | None] = [None] * len(jobs)
        try:
            for row in runner.run(jobs):  # a worker that dies costs its run only ("died")
                i = row["index"]
                if row.get("files") is not None:
                    land(out / names[i], row.pop("files"))
                outcomes[i] = RunOutcome(out / names[i], row["status"], row.get("metrics") or {},
                                         row.get("error") or None)  # fmt: skip
                if progress:
                    progress(names[i], outcomes[i])
        except BackendError:  # no worker could start: nothing ran, leave no folder behind
            if not any(outcomes):
                (out / "comparison.md").unlink(missing_ok=True)
                with contextlib.suppress(OSError):
                    out.rmdir()
            raise
    finally:
        if hasattr(runner, "close"):
            runner.close()
    cmp = Comparison(out, names, outcomes)
    # a run that did not finish has no values (its metrics.json holds its status only)
    flats = [V.flatten(o.metrics) if o.status == "ok" else {} for o in outcomes]
    for key in V.COMPARED:  # values in SI units (the vocabulary's display units in reports)
        ix = V.index(key)
        vals = [f.get(key) for f in flats]
        first = vals[0]
        ratios = [None if (v is None or not first) else v / first for v in vals]
        cmp.table.append(
            {
                "index": ix.label,
                "key": key,
                "unit": ix.row(vals)[0],  # the reports' unit of this row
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


#: The torque columns of torques.png: the interval means (they hold the touchdown
#: impulses, which the torque sampled at 1/rate_hz misses).
TORQUE_COLUMNS = ("L1.hip.tau_mean_Nm", "L1.knee.tau_mean_Nm")
FIGURE_CAPTIONS = {
    "torques": "Leg 1 hip and knee torques, interval means over each sample interval (they "
    "hold the touchdown impulses the sampled torque misses), +-tau_max dashed, the metrics "
    "window shaded.",
    "hip_errors": "Leg 1 hip tracking error (actual - planned, eq. 1), the metrics window shaded.",
    "power": "Mechanical power of the motor-driven joints of all legs, interval means (the "
    "integrand of the mean absolute power and E_av), the metrics window shaded.",
}


@_styled
def _figures(cmp: Comparison, scns) -> list[Path]:
    """torques.png, hip_errors.png, power.png (each with its SVG): one colour per run, the
    limits and the metrics window of each run (metrics.json ``window_s``), the legend
    below the axes."""
    from hexapod.observers import figures as fg
    from hexapod.observers.outputs import read_timeseries, timeseries_file

    plt = fg.pyplot()
    series = []
    for k, (name, o) in enumerate(zip(cmp.names, cmp.outcomes, strict=True)):
        if (found := timeseries_file(o.out)) is not None:
            cols, data = read_timeseries(found)
            d = {c: data[:, j] for j, c in enumerate(cols)}
            legs = sorted({c.split(".")[0] for c in cols if c.startswith("L")})
            d["power_mean_W"] = sum(d[f"{leg}.motors.power_mean_W"] for leg in legs)
            for axis in ("x", "z"):
                d[f"L1.hip.{axis}_err_m"] = d[f"L1.hip.{axis}_m"] - d[f"L1.hip.{axis}_des_m"]
            series.append((name, fg.RUN_COLORS[k % len(fg.RUN_COLORS)], d))
    windows = fg.windows_by_run(cmp.names, [o.metrics if o.status == "ok" else None
                                         for o in cmp.outcomes])  # fmt: skip
    tmax = [s.control.torque_max_Nm for s in scns]
    paths = []

    def panels(columns, title, name, limits=False, like=None, height=5.2):
        fig, axes = plt.subplots(len(columns), 1, figsize=(8, height), sharex=True,
                                 squeeze=False, layout="constrained")  # fmt: skip
        for k, (ax, col) in enumerate(zip(axes[:, 0], columns, strict=True)):
            label, scale = fg.channel_heading(col, like[k] if like else None)
            for run, color, d in series:
                ax.plot(d["t_s"], scale * d[col], lw=0.8, color=color,
                        label=run if k == 0 else None)  # fmt: skip
            if limits:
                fg.torque_limits(ax, tmax, label=k == 0)
            fg.shade_windows(ax, windows, label=k == 0)
            ax.margins(y=0.08)
            ax.set_ylabel(label)
        axes[-1, 0].set_xlabel(fg.time_label())
        fig.suptitle(title)
        fg.legend_outside(fig, ncols=min(4, len(series) + 2))
        paths.append(fg.save_figure(fig, cmp.out / f"{name}.png"))

    panels(TORQUE_COLUMNS, "Leg 1 joint torques, interval means", "torques", limits=True)
    panels(("L1.hip.x_err_m", "L1.hip.z_err_m"), "Leg 1 hip tracking error (actual - planned)",
           "hip_errors", like=("hip_error_rms_x_m", "hip_error_rms_z_m"))  # fmt: skip
    panels(("power_mean_W",), "Mechanical power of the motor-driven joints", "power", height=3.4)
    return paths


def _write_markdown(cmp: Comparison, scns) -> None:
    from hexapod.convergence import step_text

    names = cmp.names
    lines = ["# Scenario comparison", ""]
    for n, s, o in zip(names, scns, cmp.outcomes, strict=True):
        m = o.metrics
        status = "ok" if o.status == "ok" else f"**{o.status}**: {o.error}"
        extra = (f", metrics over t = [{m['window_s'][0]:g}, {m['window_s'][1]:g}] s"
                 if o.status == "ok" else "")  # fmt: skip
        steps = step_text(s, m if o.status == "ok" else None)
        lines.append(f"- `{n}`: {s.simulation.duration_s:g} s, {steps}, "
                     f"ankle {s.ankle.mode}, control {s.control.law}, gait "
                     f"{s.locomotion.gait} ({status}{extra}); outputs in `{n}/`")  # fmt: skip
    lines += ["", "| index | unit | " + " | ".join(names) + " | "
              + " | ".join(f"ratio {n} / {names[0]}" for n in names[1:]) + " |",
              "|---|---|" + "---|" * (2 * len(names) - 1)]  # fmt: skip
    for r in cmp.table:
        vals = " | ".join(V.index(r["key"]).row(r["values"])[1])
        ratios = " | ".join(_fmt(x, ratio=True) for x in r["ratios"][1:])
        lines.append(f"| {r['index']} | {r['unit']} | {vals} | {ratios} |")
    lines.append("")
    if checks := cmp.checks:
        lines += _convergence_markdown(checks)
    for p in cmp.figures:
        lines += [
            f"![{p.stem}]({p.name})",
            "",
            f"*{FIGURE_CAPTIONS[p.stem]}* (vector: "
            f"[{p.with_suffix('.svg').name}]({p.with_suffix('.svg').name}))",
            "",
        ]
    (cmp.out / "comparison.md").write_text("\n".join(lines))


def _convergence_markdown(checks: dict[str, dict[str, Any]]) -> list[str]:
    """The runs' convergence checks: per index, each run's relative difference from its
    tightened run and the tolerance, then each run's verdict."""
    from hexapod.convergence import settings_text, verdict

    names = list(checks)
    keys = list(dict.fromkeys(k for c in checks.values() for k in c.get("indices") or {}))
    lines = ["## Convergence check", "",
             "Each run again with tighter numerics; the relative difference of each index "
             "from the tightened run (*NOT within* its tolerance marked).", "",
             "| index | tolerance | " + " | ".join(names) + " |",
             "|---|---|" + "---|" * len(names)]  # fmt: skip
    for k in keys:
        cells = []
        for n in names:
            e = (checks[n].get("indices") or {}).get(k)
            d = e.get("relative_difference") if e else None
            text = "-" if d is None else f"{100 * d:+.3f} %"
            cells.append(text if not e or e.get("within") else f"{text} *NOT within*")
        lines.append(f"| {V.index(k).label} | {100 * V.index(k).tolerance:g} % | "
                     + " | ".join(cells) + " |")  # fmt: skip
    lines.append("")
    lines += [f"- `{n}` (at {settings_text(c)}): {verdict(c)}" for n, c in checks.items()]
    return [*lines, ""]
