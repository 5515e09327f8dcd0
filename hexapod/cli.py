"""Command line: ``hexapod run``, ``hexapod model``.

Exit codes: 0 success; 1 internal error; 2 bad input (scenario, option, plan out of reach);
3 the simulation diverged (outputs so far are kept); 130 interrupted (outputs so far kept).
Heavy modules are imported inside the commands so that ``hexapod --help`` is instant.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_USAGE, EXIT_DIVERGED, EXIT_INTERRUPTED = 0, 2, 3, 130


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hexapod",
        description="Planar hexapod walking simulator (Silva, Machado & Jesus 2006) on MuJoCo.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def scenario_args(q):
        q.add_argument("scenario", nargs="?", help="scenario YAML (default: the paper's "
                       "hexapod, motor-driven ankle, compact clay, tripod gait, 4 s)")  # fmt: skip
        q.add_argument("--set", dest="overrides", action="append", default=[],
                       metavar="SECTION.KEY=VALUE",
                       help="override a scenario value, e.g. simulation.duration_s=2 "
                       "(repeatable)")  # fmt: skip

    run = sub.add_parser("run", help="simulate a scenario and write its outputs")
    scenario_args(run)
    run.add_argument("--out", type=Path, help="output folder (default runs/<name>-<time>/)")
    run.add_argument("--quiet", action="store_true", help="no progress line")

    model = sub.add_parser("model", help="write the MJCF model of a scenario")
    scenario_args(model)
    model.add_argument("--out", type=Path, required=True, help="MJCF file to write")
    return p


def _error(msg: str) -> None:
    print(f"hexapod: error: {msg}", file=sys.stderr)


def _load(args):
    from hexapod.scenario import load_scenario

    return load_scenario(args.scenario, args.overrides)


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
    from hexapod.observers.outputs import CsvSink, write_metrics
    from hexapod.sim import Simulation, SimulationDiverged

    sim = Simulation(scn)  # builds and checks the plan before any output is written
    out = args.out or Path("runs") / f"{scn.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "scenario.yaml").write_text(scn.to_yaml())
    sim_s = scn.simulation
    print(f"hexapod run: {scn.name}: {sim_s.duration_s:g} s simulated in {scn.steps} steps "
          f"of {sim_s.dt_s:g} s -> {out}/", file=sys.stderr)  # fmt: skip
    progress = _Progress(sim_s.duration_s, not args.quiet)
    try:
        result = sim.run([CsvSink(out / "timeseries.csv")], progress)
    except SimulationDiverged as err:
        write_metrics(out / "metrics.json", {"status": "diverged", "error": str(err),
                                             "simulated_s": err.t})  # fmt: skip
        _error(f"{err}\n  outputs up to t = {err.t:.5f} s are in {out}/")
        return EXIT_DIVERGED
    except KeyboardInterrupt:
        write_metrics(out / "metrics.json", {"status": "interrupted"})
        _error(f"interrupted; outputs so far are in {out}/")
        return EXIT_INTERRUPTED
    write_metrics(out / "metrics.json", result.metrics)
    m = result.metrics
    print(f"\n{scn.name}: {m['simulated_s']:g} s simulated in {m['wall_s']:.1f} s wall "
          f"({m['real_time_factor']:.2f}x real time); metrics over t = "
          f"[{m['window_s'][0]:g}, {m['window_s'][1]:g}] s")  # fmt: skip
    print(format_summary(m))
    print(f"\noutputs: {out}/ (scenario.yaml, timeseries.csv, metrics.json)")
    return EXIT_OK


def cmd_model(args) -> int:
    scn = _load(args)
    from hexapod.plant.model import build_mjcf

    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(build_mjcf(scn))
    print(f"wrote {args.out}")
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from hexapod.scenario import ScenarioError

    try:
        from hexapod.planner import PlanError
    except ImportError:  # pragma: no cover
        PlanError = ScenarioError
    try:
        return {"run": cmd_run, "model": cmd_model}[args.command](args)
    except (ScenarioError, PlanError) as err:
        _error(str(err))
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
