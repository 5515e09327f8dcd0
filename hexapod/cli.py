"""Command line: ``hexapod run | compare | validate | view | recover | sweep | optimize ...``.

Exit codes: 0 success; 1 a run's indices are out of tolerance of its ``--expect`` baseline;
2 bad input (scenario, option, baseline, plan out of reach); 3 a simulation diverged
(outputs so far are kept); 130 interrupted (outputs so far are kept).
Heavy modules are imported inside the commands so that ``hexapod --help`` is instant.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_REGRESSION, EXIT_USAGE, EXIT_DIVERGED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
SET_HELP = "override a scenario value, e.g. simulation.duration_s=2 (repeatable)"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hexapod",
        description="Planar hexapod walking simulator (Silva, Machado & Jesus 2006) on MuJoCo.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def overrides(q, help_text=SET_HELP):
        q.add_argument(
            "--set", dest="overrides", action="append", default=[],
            metavar="SECTION.KEY=VALUE", help=help_text,
        )  # fmt: skip

    def scenario_args(q):
        q.add_argument(
            "scenario", nargs="?",
            help="scenario YAML (default: the paper's hexapod, motor-driven ankle, compact "
            "clay, tripod gait, 4 s)",
        )  # fmt: skip
        overrides(q)

    run = sub.add_parser("run", help="simulate a scenario and write its outputs")
    scenario_args(run)
    run.add_argument("--out", type=Path, help="output folder (default runs/<name>-<time>/)")
    run.add_argument("--quiet", action="store_true", help="no progress line")
    run.add_argument(
        "--expect", type=Path, metavar="BASELINE.json",
        help="compare the indices with a stored metrics.json and exit 1 if any is out of "
        'tolerance (per-index rtol under "tolerances" in the file)',
    )  # fmt: skip
    run.add_argument("--rtol", type=float, default=0.01, help="rtol of --expect (0.01)")
    run.add_argument("--no-record", action="store_true", help="write no run.rrd / run.mcap")

    cmp = sub.add_parser("compare", help="run scenarios side by side and compare their indices")
    cmp.add_argument("scenarios", nargs="*", type=Path, help="scenario YAML files (2 or more)")
    cmp.add_argument("--paper", action="store_true", help="the paper's motor vs passive ankle")
    overrides(cmp, "override a value in every scenario (repeatable)")
    cmp.add_argument("--out", type=Path, help="output folder (default runs/compare-<time>/)")
    cmp.add_argument("--workers", type=int, help="parallel runs (default: one per core)")

    val = sub.add_parser("validate", help="check scenario files without running them")
    val.add_argument("files", nargs="+", type=Path, help="scenario YAML files")

    view = sub.add_parser("view", help="open runs' recordings in the Rerun viewer")
    view.add_argument("run", type=Path, nargs="+",
                      help="run folder (or its run.rrd); several open side by side")  # fmt: skip

    rec = sub.add_parser(
        "recover", help="rewrite a hard-killed run's run.rrd / run.mcap from its CSV"
    )
    rec.add_argument("run", type=Path, help="run folder")

    sch = sub.add_parser("schema", help="print the JSON Schema of scenario files")
    sch.add_argument("--out", type=Path, help="write it to this file instead")

    def backend_args(q, what):
        q.add_argument("--backend", choices=("local", "ray"), default="local",
                       help="local process pool (default) or Ray")  # fmt: skip
        q.add_argument("--workers", type=int, help=f"parallel {what} (default: all cores)")
        q.add_argument("--address", help="Ray cluster to join ('auto' or ray://host:port); "
                       "default: start a local Ray")  # fmt: skip

    sw = sub.add_parser("sweep", help="run a parameter sweep (resumable) and tabulate it")
    sw.add_argument("sweep", type=Path, help="sweep YAML (see sweeps/)")
    backend_args(sw, "runs")
    sw.add_argument("--out", type=Path, help="output folder (default runs/sweeps/<name>/); "
                    "the same folder resumes")  # fmt: skip
    sw.add_argument("--keep-runs", action="store_true", help="keep each run's output folder")
    sw.add_argument("--retry-failed", action="store_true", help="run failed runs again")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.add_argument("--list", action="store_true", help="print the runs and exit")

    op = sub.add_parser("optimize", help="search gaits and gains for an objective "
                        "(differential evolution, resumable)")  # fmt: skip
    op.add_argument("optimization", type=Path, help="optimisation YAML (see optimizations/)")
    backend_args(op, "evaluations")
    op.add_argument("--out", type=Path, help="output folder (default "
                    "runs/optimizations/<name>/)")  # fmt: skip
    op.add_argument("--resume", action="store_true", help="reuse the evaluations already in "
                    "the output folder (after an interruption, or to extend a search)")  # fmt: skip
    op.add_argument("--quiet", action="store_true", help="no progress bar")

    st = sub.add_parser("study", help="regenerate a study report (paper: docs/study/)")
    st.add_argument("name", choices=("paper",), help="paper: reproduce Silva et al. (2006)")
    st.add_argument("--out", type=Path, default=Path("docs") / "study", help="report folder")
    st.add_argument("--workers", type=int, default=2, help="parallel runs (2)")
    st.add_argument("--quick", action="store_true", help="short runs, few K_3 (a check only)")
    st.add_argument(
        "--render",
        action="store_true",
        help="rewrite the report from the saved runs (runs.json), run nothing",
    )

    bench = sub.add_parser(
        "bench", help="measure speed, memory and accuracy (writes bench.json/.md and a plot)"
    )
    bench.add_argument("--out", type=Path, default=Path("docs"), help="folder (default docs/)")
    bench.add_argument("--quick", action="store_true", help="tiny sizes (CI: checks it runs)")
    bench.add_argument("--workers", type=int, default=2, help="parallel accuracy runs (2)")
    bench.add_argument("--repeats", type=int, default=3, help="repeats of the per-step timing")
    bench.add_argument(
        "--only", default="", help="comma-separated sections to rerun (per_step, realtime, legs, "
        "memory, convergence), keeping the others of OUT/bench.json",
    )  # fmt: skip

    model = sub.add_parser("model", help="write the MJCF model of a scenario")
    scenario_args(model)
    model.add_argument("--out", type=Path, required=True, help="MJCF file to write")
    return p


def _error(msg: str) -> None:
    print(f"hexapod: error: {msg}", file=sys.stderr)


def _load(args):
    from hexapod.scenario import load_scenario

    return load_scenario(args.scenario, args.overrides, check_plan=True)


class _Progress:
    def __init__(self, duration: float, enabled: bool):
        self.duration = duration
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.last = -1
        self.t0 = time.perf_counter()

    def __call__(self, fraction: float, t: float) -> None:
        if not self.enabled:
            return
        pct = int(fraction * 100)
        step = 1 if self.tty else 10
        if pct // step == self.last:
            return
        self.last = pct // step
        wall = time.perf_counter() - self.t0
        eta = wall * (1 - fraction) / fraction if fraction > 0 else float("nan")
        line = f"  simulating {t:6.3f} / {self.duration:g} s  {pct:3d}%  eta {eta:5.1f} s"
        print(("\r" + line) if self.tty else line, end="" if self.tty else "\n",
              file=sys.stderr, flush=True)  # fmt: skip
        if self.tty and fraction >= 1.0:
            print(file=sys.stderr)


def format_summary(metrics: dict) -> str:
    rows = [
        ("distance", metrics["distance_m"], "m"),
        ("mean forward speed", metrics["mean_forward_speed_m_s"], "m/s"),
        ("energy per distance E_av", metrics["energy_per_distance_J_m"], "J/m"),
        ("mean absolute power", metrics["mean_abs_power_W"], "W"),
        ("hip error RMS x", metrics["hip_error_rms_x_m"] * 1e3, "mm"),
        ("hip error RMS z", metrics["hip_error_rms_z_m"] * 1e3, "mm"),
        ("foot error RMS x", metrics["foot_error_rms_x_m"] * 1e3, "mm"),
        ("foot error RMS z", metrics["foot_error_rms_z_m"] * 1e3, "mm"),
    ]
    for kind in ("hip", "knee", "ankle"):
        peak, rms = metrics["torque_peak_Nm"][kind], metrics["torque_rms_Nm"][kind]
        rows.append((f"{kind} torque peak / RMS", f"{peak:.1f} / {rms:.1f}", "Nm"))
        rows.append((f"{kind} saturated", metrics["saturated_fraction"][kind] * 100, "%"))
    rows += [
        ("max penetration", metrics["max_penetration_m"] * 1e6, "um"),
        ("mean vertical ground force", metrics["mean_vertical_ground_force_N"], "N"),
        ("robot weight", metrics["weight_N"], "N"),
        ("duty factor measured (legs)",
         " ".join(f"{x:.3f}" for x in metrics["duty_factor_measured"]), "-"),
        ("touchdowns (legs)", " ".join(str(x) for x in metrics["touchdowns"]), "-"),
    ]  # fmt: skip
    w0 = max(len(r[0]) for r in rows)
    out = [f"  {'index':<{w0}}  {'value':>14}  unit", f"  {'-' * w0}  {'-' * 14}  ----"]
    for name, value, unit in rows:
        v = f"{value:14.4g}" if isinstance(value, float) else f"{value:>14}"
        out.append(f"  {name:<{w0}}  {v}  {unit}")
    return "\n".join(out)


def cmd_run(args) -> int:
    scn = _load(args)
    from hexapod.runner import check_against, format_checks, load_baseline, run_to_dir

    baseline = None
    if args.expect is not None:
        try:
            baseline = load_baseline(args.expect)
        except (OSError, ValueError) as err:
            _error(f"--expect {args.expect}: {err}")
            return EXIT_USAGE
    if args.rtol < 0:
        _error(f"--rtol must be >= 0, got {args.rtol}")
        return EXIT_USAGE
    out = args.out or Path("runs") / f"{scn.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    sim_s = scn.simulation
    print(
        f"hexapod run: {scn.name}: {sim_s.duration_s:g} s simulated in steps of "
        + (
            f"{sim_s.dt_s:g} s"
            if sim_s.dt_coarse_s is None
            else f"{sim_s.dt_coarse_s:g} s, {sim_s.dt_s:g} s at contact events"
        )
        + f" -> {out}/",
        file=sys.stderr,
    )
    outcome = run_to_dir(scn, out, _Progress(sim_s.duration_s, not args.quiet),
                         record=not args.no_record)  # fmt: skip
    if outcome.status == "diverged":
        _error(f"{outcome.error}\n  outputs up to that time are in {out}/")
        return EXIT_DIVERGED
    if outcome.status == "interrupted":
        _error(f"interrupted; outputs so far are in {out}/")
        return EXIT_INTERRUPTED
    m = outcome.metrics
    print(
        f"\n{scn.name}: {m['simulated_s']:g} s simulated in {m['wall_s']:.1f} s wall "
        f"({m['real_time_factor']:.2f}x real time); metrics over t = "
        f"[{m['window_s'][0]:g}, {m['window_s'][1]:g}] s"
    )
    print(format_summary(m))
    files = [f.name for f in sorted(out.iterdir()) if f.is_file()]
    print(f"\noutputs: {out}/ ({', '.join(files)})")
    if (out / "run.rrd").is_file():
        print(f"open the recording: hexapod view {out}  (or: rerun {out / 'run.rrd'}; "
              "run.mcap opens in Foxglove or Lichtblick)")  # fmt: skip
    if baseline is not None:
        checks = check_against(m, *baseline, rtol=args.rtol)
        failed = [c for c in checks if not c.ok]
        print(f"\nagainst {args.expect}:\n{format_checks(checks)}")
        if failed:
            print(f"{len(failed)} of {len(checks)} indices out of tolerance", file=sys.stderr)
            return EXIT_REGRESSION
        print(f"all {len(checks)} indices within tolerance")
    return EXIT_OK


def cmd_compare(args) -> int:
    from hexapod.comparison import compare
    from hexapod.scenario import load_scenario, paper_scenarios

    items = paper_scenarios() if args.paper else []
    items += [load_scenario(f, check_plan=True) for f in args.scenarios]
    if len(items) < 2:
        _error("compare needs two or more scenario files, or --paper")
        return EXIT_USAGE
    if args.workers is not None and args.workers < 1:
        _error(f"--workers must be >= 1, got {args.workers}")
        return EXIT_USAGE
    out = args.out or Path("runs") / f"compare-{time.strftime('%Y%m%d-%H%M%S')}"
    print(f"hexapod compare: {len(items)} scenarios -> {out}/", file=sys.stderr)

    def progress(name, outcome):
        wall = outcome.metrics.get("wall_s")
        took = f" in {wall:.1f} s" if wall else ""
        print(f"  {name}: {outcome.status}{took}", file=sys.stderr, flush=True)

    result = compare(items, out, args.workers, args.overrides, progress)
    print(result.format_table())
    figures = ", ".join(p.name for p in result.figures)
    print(f"\n{out}/: comparison.md (table and figures), comparison.csv, {figures}; "
          "each run's outputs in <name>/")  # fmt: skip
    return EXIT_OK if result.ok else EXIT_DIVERGED


def cmd_validate(args) -> int:
    from hexapod.scenario import ScenarioError, load_scenario

    bad = 0
    for f in args.files:
        try:
            scn = load_scenario(f, check_plan=True)
        except ScenarioError as err:
            bad += 1
            print(f"{f}: {err}", file=sys.stderr)
            continue
        print(
            f"{f}: ok ({scn.name}: {scn.robot.legs} legs, {scn.locomotion.gait}, "
            f"ankle {scn.ankle.mode}, control {scn.control.law}, "
            f"{scn.simulation.duration_s:g} s)"
        )
    return EXIT_USAGE if bad else EXIT_OK


def cmd_view(args) -> int:
    import shutil
    import subprocess

    rrds = [run if run.suffix == ".rrd" else run / "run.rrd" for run in args.run]
    for rrd in rrds:
        if not rrd.is_file():
            _error(f"no recording at {rrd}: run `hexapod run` (without --no-record) first")
            return EXIT_USAGE
    rrd = rrds[0]
    viewer = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(viewer).is_file():
        _error("the Rerun viewer is not installed: `pip install rerun-sdk` provides the "
               f"`rerun` command; or open {rrd} at https://app.rerun.io, or "
               f"{rrd.with_suffix('.mcap')} in Foxglove or Lichtblick")  # fmt: skip
        return EXIT_USAGE
    print(f"opening {', '.join(map(str, rrds))} in the Rerun viewer ({viewer})", file=sys.stderr)
    return subprocess.call([viewer, *map(str, rrds)])


def cmd_recover(args) -> int:
    from hexapod.runner import recover

    samples, t = recover(args.run)
    print(f"{args.run}: run.rrd and run.mcap rewritten from timeseries.csv: {samples} "
          f"samples, t = 0 .. {t:g} s")  # fmt: skip
    return EXIT_OK


def cmd_schema(args) -> int:
    import json

    from hexapod.scenario import json_schema

    text = json.dumps(json_schema(), indent=2) + "\n"
    if args.out:
        args.out.write_text(text)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return EXIT_OK


def cmd_model(args) -> int:
    scn = _load(args)
    from hexapod.plant.model import build_mjcf

    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(build_mjcf(scn))
    print(f"wrote {args.out}")
    return EXIT_OK


def _backend(args):
    """The run backend of --backend, --workers, --address; None once a problem is printed."""
    from hexapod.sweep import make_backend

    try:
        return make_backend(args.backend, args.workers, args.address)
    except (RuntimeError, ValueError) as err:
        _error(str(err))
        return None


def cmd_sweep(args) -> int:
    from hexapod import sweep as sw

    if args.workers is not None and args.workers < 1:
        _error(f"--workers must be >= 1, got {args.workers}")
        return EXIT_USAGE
    spec = sw.load_sweep(args.sweep)
    if args.list:
        for r in spec.runs:
            print(f"{r.index:4d}  {r.key}  " + "  ".join(f"{k}={v}" for k, v in r.params.items()))
        return EXIT_OK
    backend = _backend(args)
    if backend is None:
        return EXIT_USAGE
    out = args.out or Path("runs") / "sweeps" / spec.name
    print(f"hexapod sweep: {spec.name}: {len(spec.runs)} runs ({', '.join(spec.parameters)}) "
          f"on {args.backend} -> {out}/", file=sys.stderr)  # fmt: skip
    res = sw.run_sweep(spec, out, backend, keep_runs=args.keep_runs,
                       retry_failed=args.retry_failed, progress=not args.quiet)  # fmt: skip
    print(f"{spec.name}: {len(res.rows)} of {len(spec.runs)} runs in the table "
          f"({res.computed} computed now, {res.skipped} already done), "
          f"{len(res.failed)} failed -> {out / 'results.csv'}, results.parquet, plots")  # fmt: skip
    for r in res.failed:
        params = ", ".join(f"{k}={r[k]}" for k in spec.parameters)
        print(f"  run {r['index']} ({params}): {r['status']}: {r['error']}")
    if res.interrupted:
        _error("interrupted; finished runs are kept, run the same command again to resume")
        return EXIT_INTERRUPTED
    return EXIT_REGRESSION if res.failed else EXIT_OK  # 1: some runs failed


def cmd_optimize(args) -> int:
    from hexapod import optimize as opt_mod

    if args.workers is not None and args.workers < 1:
        _error(f"--workers must be >= 1, got {args.workers}")
        return EXIT_USAGE
    spec = opt_mod.load_optimization(args.optimization)
    out = args.out or Path("runs") / "optimizations" / spec.name
    log = out / "evaluations.jsonl"
    if log.exists() and log.stat().st_size and not args.resume:
        _error(f"{log} holds evaluations already: pass --resume to reuse them (nothing is "
               "computed twice), or choose another --out")  # fmt: skip
        return EXIT_USAGE
    backend = _backend(args)
    if backend is None:
        return EXIT_USAGE
    print(f"hexapod optimize: {spec.name}: minimise {spec.objective_text} over "
          f"{', '.join(spec.parameters)} on {args.backend} -> {out}/", file=sys.stderr)  # fmt: skip
    res = opt_mod.run_optimization(spec, out, backend, progress=not args.quiet)
    infeasible = sum(not r["feasible"] for r in res.evaluations)
    print(f"{spec.name}: {len(res.evaluations)} evaluations ({res.computed} computed now, "
          f"{res.reused} from the log), {infeasible} infeasible, {res.generations} "
          f"generations, {res.wall_s:.1f} s; {res.message}")  # fmt: skip
    print(opt_mod.format_result(spec, res))
    print(f"-> {out / 'report.md'}, best.yaml, evaluations.parquet, convergence.png, "
          "variables.png")  # fmt: skip
    if res.interrupted:
        _error("interrupted; evaluations so far are kept: run the same command with "
               "--resume to go on")  # fmt: skip
        return EXIT_INTERRUPTED
    return EXIT_OK if res.best is not None else EXIT_REGRESSION


def cmd_study(args) -> int:
    if args.workers < 1:
        _error(f"--workers must be >= 1, got {args.workers}")
        return EXIT_USAGE
    from hexapod import study

    if args.render:
        if not (args.out / "runs.json").exists():
            _error(f"--render: no saved runs in {args.out}/ (run the study first)")
            return EXIT_USAGE
        report = study.render_study(args.out)
    else:
        report = study.run_study(args.out, workers=args.workers, quick=args.quick)
    for f in report["findings"]:
        print(f"{f['verdict']:>16s}  {f['finding']}: {f['numbers']}")
    print(f"wrote {args.out / 'README.md'} and its figures and tables")
    return EXIT_OK


def cmd_bench(args) -> int:
    if args.workers < 1 or args.repeats < 1:
        _error(f"--workers and --repeats must be >= 1, got {args.workers}, {args.repeats}")
        return EXIT_USAGE
    from hexapod import bench

    only = tuple(x.strip() for x in args.only.split(",") if x.strip())
    report = bench.run(args.out, quick=args.quick, workers=args.workers, repeats=args.repeats,
                       command="hexapod bench" + (" --quick" if args.quick else "")
                       + (f" --only {','.join(only)}" if only else ""), only=only)  # fmt: skip
    ps = report["per_step"]
    print(
        f"per step at dt {ps['dt_s']:g} s: floor {ps['floor_us_per_step']:.2f} us, full "
        f"{ps['full_us_per_step']:.2f} us ({ps['ratio_full_floor']:.2f}x), recorded "
        f"{ps['recorded_us_per_step']:.2f} us ({ps['ratio_recorded_full']:.3f}x full)"
    )
    for case, r in report["realtime"].items():
        print(f"{case}: {r['real_time_factor_cpu']:.2f}x real time (CPU), "
              f"{r['steps']} steps ({r['fine_steps']} fine)")  # fmt: skip
    print(f"wrote {args.out / 'bench.md'}, bench.json, accuracy_speed.png")
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import signal

    from hexapod.planner import PlanError

    def terminate(signum, frame):  # SIGTERM ends a run like Ctrl-C: outputs are kept
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminate)
    from hexapod.scenario import ScenarioError

    commands = {
        "run": cmd_run,
        "compare": cmd_compare,
        "validate": cmd_validate,
        "schema": cmd_schema,
        "view": cmd_view,
        "recover": cmd_recover,
        "model": cmd_model,
        "bench": cmd_bench,
        "sweep": cmd_sweep,
        "optimize": cmd_optimize,
        "study": cmd_study,
    }
    try:
        return commands[args.command](args)
    except (ScenarioError, PlanError, ValueError) as err:
        _error(str(err))
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
