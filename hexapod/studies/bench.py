"""Speed, memory and accuracy benchmark (``hexapod bench``, ``scripts/bench.py``).

Measured in one process, side by side, on the default scenario (sections of the report):

1. **per step at the same timestep** (``simulation.dt_s``, fixed): (1) the floor, MuJoCo's
   own ``mj_step`` on the same compiled model in a compiled loop with nothing else computed;
   (2) the full simulation, no outputs written; (3) a run without recordings (``hexapod run
   --no-record``: scenario.yaml, the time series, metrics.json); (4) a run with recordings
   (Rerun + MCAP as well), against (3); (5) as (2) with the built-in control and contact
   laws called as user laws (the same walk through the C callbacks of :mod:`hexapod.laws`:
   what a user law costs). CPU time (``time.process_time``: all threads, so the recorders'
   background threads count and other load on a shared machine does not), median over
   interleaved repeats.
2. **real-time factor** of the default settings (the adaptive step) for both paper cases.
3. **recordings at the default settings**: a short and the default 4 s walk with and
   without run.rrd + run.mcap (CPU and wall, in one process), and from the two the
   recordings' cost per run and per sample.
4. **scaling**: per-step cost and floor for n = 4, 6, 8, 12 legs.
5. **memory**: peak resident memory of a 10 s and a 60 s run in a fresh process, against the
   size of the logged samples (the rest must not grow with simulated time).
5b. **end to end** (``--only end_to_end``): whole processes as a user runs them, the
   medians of 7 interleaved runs of each command (the interpreter alone, ``import
   hexapod.cli``, ``hexapod validate``, ``hexapod run --no-record`` with the Parquet and the
   CSV time series, ``hexapod run`` with the recordings): wall time and peak RSS of the
   process, and from each run's metrics.json the time before the run, the simulation loop's
   wall time and printed real-time factor, and the closing; the time-series writers' own
   CPU against the simulation's; peak RSS of ``hexapod run`` by walk length (10 s, 600 s),
   with and without the recordings.
6. **convergence**: for both paper cases, two configurations no test tunes (EPFC gait with
   the motor ankle, heel walking with the passive ankle) and the ideal force sensor, each
   index at the default numerics and at fixed 2e-5, 1e-5 and 1e-6 s steps against a fixed
   5e-7 s reference, with the CPU seconds each took, and the spread of every index under
   three tiny perturbations (hip Kp x (1 +- 1e-6), body height + 1 um) at the default and at
   the reference. Tolerances: E_av, power, hip z error and torque RMS 1 %; maximum
   penetration and hip x error 3 %.
7. **convergence on a random sample** (``--only sample``): :func:`draw_sample` draws, with a
   fixed seed (``--sample-seed``, default :data:`SAMPLE_SEED`), 24 configurations across the
   schema (``--sample-count``): 4-12 legs, every gait, duty factor, speed, step length, body
   height and foot angle within reach, the soil's stiffness x 0.1-10, motor or passive
   ankle with K_3 0-1000, cascade or pd control, sensor time constant 0.5-5 ms, body mass
   x 0.5-2; each walks 3 s at the default numerics and at a fixed 1e-6 s step, and every
   index's relative error, the worst error / tolerance, the CPU time and real-time factor
   of the default run are reported. The sample was drawn before anything was tuned and
   nothing is tuned to it; another seed is the check.

Writes ``bench.json``, ``bench.md`` and ``accuracy_speed.png`` (+ .svg) to the output folder. The
quick mode (CI) runs every section on tiny sizes so the code cannot rot; its numbers mean
nothing and nothing is asserted on timings.
"""

from __future__ import annotations

import itertools
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from hexapod import vocabulary as V
from hexapod.observers.figures import styled as _styled

REFERENCE_DT = 5e-7
CASES = {"motor ankle": [], "passive ankle": ["ankle.mode=passive"]}
#: Convergence cases: the paper's two, two configurations no test tunes (kept fixed), and
#: the ideal (instantaneous) force sensor, whose touchdown is not well-posed. Each is
#: (overrides, walk duration [s]).
CONVERGENCE_CASES = {
    "motor ankle": ([], 4.0),
    "passive ankle": (["ankle.mode=passive"], 4.0),
    "EPFC gait, motor ankle": (["locomotion.gait=equal_phase_full_cycle"], 3.0),
    "heel walking, passive ankle": (["locomotion.foot_angle_rad=0.3", "ankle.mode=passive"],
                                    3.0),
    # its steps are pinned at the shortest (it does not converge, docs/model.md): at the
    # default dt_s / 10 its runs would take ten times the 1.6 M steps, so it keeps the
    # earlier shortest step, dt_s (2.5e-6 s, the default dt_s the cases keep; the fixed and
    # rules schemes do not read min_step_s)
    "ideal sensor, motor ankle (shortest step dt_s)": (
        ["control.force_sensor.time_constant_s=0", "simulation.min_step_s=2.5e-6"], 4.0),
}  # fmt: skip
#: A fixed step of ``simulation.dt_s`` (every step the same).
FIXED = ("simulation.stepping=fixed",)


#: (label, settings) of the schemes compared with the reference; "default" is the
#: scenario's own numerics (the adaptive step).
def _tolerance_x(factor: float) -> list[str]:
    """Every ``simulation.tolerance`` of the default times ``factor``."""
    from hexapod.params import STEP_TOLERANCE

    return [f"simulation.tolerance.{k}={v * factor:.6g}" for k, v in STEP_TOLERANCE.items()]


#: The error control's tolerance curve: index error and CPU against the tolerance.
TOLERANCE_FACTORS = (10.0, 3.0, 0.3, 0.1)
SCHEMES = (
    ("default", []),
    *((f"tolerance x {f:g}", _tolerance_x(f)) for f in TOLERANCE_FACTORS),
    # without the extrapolation (whose error floor no tolerance lowers: docs/model.md,
    # "Richardson's floor"), first order, at a tenth of the tolerance
    ("halves, tolerance x 0.1", ["simulation.error_estimate=halves", *_tolerance_x(0.1)]),
    ("doubling, tolerance x 0.1", ["simulation.error_estimate=doubling", *_tolerance_x(0.1)]),
    ("step rules (the earlier default)", ["simulation.stepping=rules"]),
    ("fixed 2e-5", ["simulation.dt_s=2e-5", *FIXED]),
    ("fixed 1e-5", ["simulation.dt_s=1e-5", *FIXED]),
    ("fixed 1e-6", ["simulation.dt_s=1e-6", *FIXED]),
)
REFERENCE = (f"fixed {REFERENCE_DT:g} (reference)", [f"simulation.dt_s={REFERENCE_DT}", *FIXED])
#: The tiny perturbations of the repeatability check (relative to the case's own values):
#: hip Kp x (1 + 1e-6), x (1 - 1e-6), body height + 1 um.
PERTURBATIONS = ("hip Kp x(1+1e-6)", "hip Kp x(1-1e-6)", "body height +1 um")


def _getter(key: str):
    return lambda m: V.flatten(m)[key]


#: (metrics key, getter, relative tolerance) of the indices held to a convergence
#: tolerance (:data:`hexapod.vocabulary.CONVERGED`; tolerances from the vocabulary).
INDICES = tuple((k, _getter(k), V.index(k).tolerance) for k in V.CONVERGED)
LEGS = (4, 6, 8, 12)


def _scenario(overrides):
    from hexapod.scenario import scenario_from_dict

    return scenario_from_dict({}, list(overrides))


def floor_cpu_s(scenario, steps: int) -> float:
    """CPU seconds of ``steps`` raw ``mj_step`` calls (compiled loop) on the scenario's model
    at ``simulation.dt_s``, from its initial planned state."""
    from hexapod.plant.loop import raw_steps
    from hexapod.sim import Simulation

    sim = Simulation(scenario)
    m, d = sim.model, sim.data
    m.opt.timestep = scenario.simulation.dt_s
    raw_steps(m._address, d._address, 1)  # load the compiled loop
    c0 = time.process_time()
    raw_steps(m._address, d._address, steps)
    return time.process_time() - c0


def full_cpu_s(scenario, record: bool | None, workdir: Path | None = None) -> tuple[float, int]:
    """CPU seconds and physics steps of a whole run: ``record`` None: no outputs at all
    (``Simulation.run``); False: a run without recordings (``run_to_dir``: scenario.yaml,
    the time series, metrics.json, as ``hexapod run --no-record``); True: with the
    recordings the scenario asks for (run.rrd, run.mcap)."""
    return _timed_run(scenario, record, workdir)[0::2]


def _timed_run(scenario, record: bool | None, workdir: Path | None = None):
    """(CPU s, wall s, steps) of a run as :func:`full_cpu_s` describes."""
    from hexapod.runner import run_to_dir
    from hexapod.sim import Simulation

    if record is None:
        sim = Simulation(scenario)
        c0, w0 = time.process_time(), time.perf_counter()
        res = sim.run()
        return time.process_time() - c0, time.perf_counter() - w0, res.metrics["steps"]
    c0, w0 = time.process_time(), time.perf_counter()
    outcome = run_to_dir(scenario, workdir, record=record, claim="overwrite")
    return time.process_time() - c0, time.perf_counter() - w0, outcome.metrics["steps"]


def per_step_section(duration: float, repeats: int, workdir: Path) -> dict[str, Any]:
    """Rows (1)-(5) of the report at one fixed step: the floor, the simulation without
    outputs, a run without recordings (its time series, metrics, scenario), with them, and the
    built-in laws as user laws; CPU time, medians of interleaved repeats."""
    fixed = _scenario([f"simulation.duration_s={duration}", *FIXED])
    recorded = _scenario([f"simulation.duration_s={duration}", *FIXED,
                          "output.rerun=true", "output.mcap=true"])  # fmt: skip
    user = user_law_scenario(fixed)
    short = ["simulation.duration_s=0.002"]
    full_cpu_s(_scenario(short), None)  # warm-up: kernels loaded, recorders imported
    full_cpu_s(user_law_scenario(_scenario(short)), None)
    full_cpu_s(_scenario([*short, "output.rerun=true", "output.mcap=true"]), True,
               workdir / "warm")  # fmt: skip
    steps = fixed.steps
    floor, off, outputs, on, laws = [], [], [], [], []
    for rep in range(repeats):
        floor.append(1e6 * floor_cpu_s(fixed, steps) / steps)
        cpu, n = full_cpu_s(fixed, None)
        off.append(1e6 * cpu / n)
        cpu, n = full_cpu_s(user, None)
        laws.append(1e6 * cpu / n)
        cpu, n = full_cpu_s(fixed, False, workdir / f"out-{rep}")
        outputs.append(1e6 * cpu / n)
        cpu, n = full_cpu_s(recorded, True, workdir / f"rec-{rep}")
        on.append(1e6 * cpu / n)
    f, a, b = statistics.median(floor), statistics.median(off), statistics.median(on)
    o, u = statistics.median(outputs), statistics.median(laws)
    return {
        "dt_s": fixed.simulation.dt_s, "duration_s": duration, "steps": steps,
        "samples": round(duration * fixed.output.rate_hz),
        "repeats": repeats, "statistic": "median over interleaved repeats, CPU time",
        "floor_us_per_step": f, "full_us_per_step": a, "outputs_us_per_step": o,
        "recorded_us_per_step": b, "user_laws_us_per_step": u,
        "ratio_full_floor": a / f, "ratio_outputs_full": o / a, "ratio_recorded_outputs": b / o,
        "ratio_user_laws_full": u / a,
        "samples_us": {"floor": floor, "full": off, "outputs": outputs, "recorded": on,
                       "user_laws": laws},
    }  # fmt: skip


def recordings_section(durations: tuple[float, float], repeats: int, workdir: Path
                       ) -> dict[str, Any]:  # fmt: skip
    """What the recordings (run.rrd + run.mcap) cost at the default settings (the adaptive
    step), against a run without them (``--no-record``: scenario.yaml, the time series,
    metrics.json written all the same): CPU (every thread) and wall time of ``run_to_dir``
    in one process, medians of interleaved repeats, for a short and a long walk. From the
    two, the cost per recorded run and per sample (a straight line through both: the
    recordings' work is a fixed part, opening the files and the layout, plus a part per
    sample)."""
    rows = {}
    for duration in durations:
        base = [f"simulation.duration_s={duration}"]
        off = _scenario([*base, "output.rerun=false", "output.mcap=false"])
        on = _scenario([*base, "output.rerun=true", "output.mcap=true"])
        _timed_run(on, True, workdir / "warm")  # kernels loaded, recorders imported
        cpu: dict[str, list[float]] = {"off": [], "on": []}
        wall: dict[str, list[float]] = {"off": [], "on": []}
        for rep in range(repeats):
            for key, scn in (("off", off), ("on", on)):
                c, w, _ = _timed_run(scn, key == "on", workdir / f"{key}-{rep}")
                cpu[key].append(c)
                wall[key].append(w)
        med = {f"{q}_{k}_s": statistics.median(v[k]) for q, v in (("cpu", cpu), ("wall", wall))
               for k in ("off", "on")}  # fmt: skip
        rows[f"{duration:g}"] = {
            "duration_s": duration, "samples": round(duration * on.output.rate_hz),
            "repeats": repeats, **med,
            "ratio_cpu": med["cpu_on_s"] / med["cpu_off_s"],
            "ratio_wall": med["wall_on_s"] / med["wall_off_s"],
            "cpu_s_samples": cpu, "wall_s_samples": wall,
        }  # fmt: skip
    (a, b) = (rows[f"{d:g}"] for d in durations)
    extra = lambda r: r["cpu_on_s"] - r["cpu_off_s"]  # noqa: E731
    per_sample = (extra(b) - extra(a)) / (b["samples"] - a["samples"])
    return {
        "rows": rows,
        "statistic": "median over interleaved repeats",
        "per_sample_us_cpu": 1e6 * per_sample,
        "per_run_ms_cpu": 1e3 * (extra(a) - per_sample * a["samples"]),
    }


def user_law_scenario(scenario):
    """``scenario`` with the built-in laws named as user laws: the same walk through the
    C-callback path of :mod:`hexapod.laws` (what a user law costs over the inlined one)."""
    from hexapod_controllers.cascade import CONTROL_PARAMS, control_params

    from hexapod.plant.soil import SOIL_PARAMS, soil_params
    from hexapod.scenario import scenario_from_dict

    tree = scenario.to_dict()
    tree["control"]["law"] = "hexapod_controllers.cascade:paper_control"
    tree["control"]["law_params"] = dict(
        zip(CONTROL_PARAMS, control_params(scenario).tolist(), strict=True)
    )
    tree["ground"]["law"] = "hexapod.plant.soil:paper_soil"
    tree["ground"]["law_params"] = dict(
        zip(SOIL_PARAMS, soil_params(scenario).tolist(), strict=True)
    )
    return scenario_from_dict(tree)


def realtime_section(duration: float, repeats: int = 5) -> dict[str, Any]:
    """CPU and wall time of the default walk for both paper cases: the median of ``repeats``
    runs, the cases interleaved, each run a new Simulation (the compiled loop loaded)."""
    from hexapod.sim import Simulation

    scenarios = {c: _scenario([f"simulation.duration_s={duration}", *x]) for c, x in CASES.items()}
    cpus: dict[str, list[float]] = {c: [] for c in CASES}
    walls: dict[str, list[float]] = {c: [] for c in CASES}
    metrics: dict[str, dict[str, Any]] = {}
    for _ in range(repeats):
        for case, scn in scenarios.items():
            sim = Simulation(scn)
            c0, w0 = time.process_time(), time.perf_counter()
            metrics[case] = sim.run().metrics
            cpus[case].append(time.process_time() - c0)
            walls[case].append(time.perf_counter() - w0)
    out = {}
    for case, scn in scenarios.items():
        m = metrics[case]
        cpu, wall = statistics.median(cpus[case]), statistics.median(walls[case])
        out[case] = {
            "duration_s": duration, "dt_s": scn.simulation.dt_s, "stepping": m["stepping"],
            "min_step_s": m["min_step_s"],
            # the longest step the scheme takes (stepping 'error': dt_max_s, whole ticks)
            "dt_coarse_s": m["dt_coarse_s"], "steps": m["steps"],
            "fine_steps": m["fine_steps"], "impact_steps": m["impact_steps"],
            "rejected_steps": m["rejected_steps"], "event_steps": m["event_steps"],
            "step_evaluations": m["step_evaluations"],
            "repeats": repeats, "cpu_s_samples": cpus[case], "cpu_s": cpu, "wall_s": wall,
            "cpu_s_per_simulated_s": cpu / duration, "wall_s_per_simulated_s": wall / duration,
            "real_time_factor_cpu": duration / cpu, "real_time_factor_wall": duration / wall,
            "us_per_step_cpu": 1e6 * cpu / m["steps"],
            "us_per_evaluation_cpu": 1e6 * cpu / m["step_evaluations"],
        }  # fmt: skip
    return out


def legs_section(duration: float) -> dict[str, Any]:
    out = {}
    for n in LEGS:
        extra = [f"robot.legs={n}", f"simulation.duration_s={duration}", *FIXED]
        if n == 4:  # the shipped quadruped's settings, so the plan stays in reach
            extra += ["locomotion.duty_factor=0.75", "locomotion.body_height_m=0.85"]
        full_cpu_s(_scenario([*extra, "simulation.duration_s=0.001"]), None)  # warm-up
        scn = _scenario(extra)
        cpu, steps = full_cpu_s(scn, None)
        floor = floor_cpu_s(scn, steps)
        out[str(n)] = {"legs": n, "steps": steps, "full_us_per_step": 1e6 * cpu / steps,
                       "floor_us_per_step": 1e6 * floor / steps,
                       "ratio_full_floor": cpu / floor}  # fmt: skip
    return out


# the peak is the process's own (VmHWM): getrusage also counts the pages of the parent it
# was forked from, until its exec
_MEMORY_CHILD = """
import json, sys
from hexapod.scenario import scenario_from_dict
from hexapod.sim import simulate
res = simulate(scenario_from_dict({}, sys.argv[1:]))
hwm = [l for l in open("/proc/self/status") if l.startswith("VmHWM")][0].split()[1]
print(json.dumps({"peak_rss_bytes": int(hwm) * 1024,
                  "samples_bytes": res.data.nbytes, "samples": res.data.shape[0],
                  "steps": res.metrics["steps"]}))
"""


def memory_section(durations: tuple[float, ...]) -> dict[str, Any]:
    out = {}
    for duration in durations:
        proc = subprocess.run(
            [sys.executable, "-c", _MEMORY_CHILD, f"simulation.duration_s={duration}"],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        row["rss_less_samples_bytes"] = row["peak_rss_bytes"] - row["samples_bytes"]
        out[f"{duration:g}"] = {"duration_s": duration, **row}
    return out


#: Runs a command and reports its wall time and peak RSS: a child forked from this small
#: process, so that the peak it reports is the command's own (a child forked from the
#: bench's large process is charged the bench's pages until its exec).
_SPAWN = """
import json, os, subprocess, sys, time
cmd, cwd = json.loads(sys.argv[1]), sys.argv[2]
t0 = time.perf_counter()
proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.DEVNULL)
_, status, usage = os.wait4(proc.pid, 0)
print(json.dumps({"wall_s": time.perf_counter() - t0, "code": os.waitstatus_to_exitcode(status),
                  "peak_rss_bytes": usage.ru_maxrss * 1024}))
"""


def _process(args: list[str], cwd: Path) -> tuple[float, int, str]:
    """Run ``python -m hexapod ARGS`` (or ``python ARGS`` when ARGS start with ``-c``):
    (wall s of the whole process, its peak RSS bytes, stderr). Raises on a non-zero exit."""
    cmd = [sys.executable, *args] if args[0] == "-c" else [sys.executable, "-m", "hexapod", *args]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    out = subprocess.run([sys.executable, "-c", _SPAWN, json.dumps(cmd), str(cwd)],
                         capture_output=True, text=True, env=env)  # fmt: skip
    try:
        got = json.loads(out.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        got = {"code": out.returncode}
    if got["code"]:
        raise RuntimeError(f"{' '.join(cmd)} exited {got['code']}: {out.stderr[-2000:]}")
    return got["wall_s"], got["peak_rss_bytes"], out.stderr


#: The commands of the "end to end" section: (label, arguments; ``{out}`` a fresh folder).
END_TO_END = (
    ("python -c pass (the interpreter)", ["-c", "pass"]),
    ("import hexapod.cli", ["-c", "import hexapod.cli"]),
    ("hexapod validate (the default scenario)", ["validate", "{scenario}"]),
    ("hexapod run --no-record (Parquet)", ["run", "--no-record", "--quiet", "--out", "{out}"]),
    ("hexapod run --no-record (CSV)", ["run", "--no-record", "--quiet", "--out", "{out}",
                                       "--set", "output.timeseries=csv"]),
    ("hexapod run (Parquet + run.rrd + run.mcap)", ["run", "--quiet", "--out", "{out}"]),
)  # fmt: skip


def end_to_end_section(duration: float, repeats: int, workdir: Path,
                       memory_durations: tuple[float, ...]) -> dict[str, Any]:  # fmt: skip
    """Whole processes as a user runs them: each command of :data:`END_TO_END` ``repeats``
    times, the commands interleaved, each in a fresh process and folder (warm caches: one
    run of each first, not counted). Per command: the median wall time of the process and
    peak RSS; for the runs, from their metrics.json, the median time before the run
    (interpreter, imports, validation, the model), the simulation loop's wall time and
    real-time factor (what the run prints), and the closing (the writers' last rows). The
    time-series writers' own CPU is measured in this process on the same walk's samples,
    against the simulation's CPU (no outputs). Memory: :func:`run_memory` at
    ``memory_durations``."""
    from hexapod.observers.outputs import timeseries_sink
    from hexapod.sim import Simulation

    scenario_file = workdir / "e2e.yaml"
    scenario_file.write_text(_scenario([f"simulation.duration_s={duration}"]).to_yaml())
    rows: dict[str, dict[str, list]] = {label: {} for label, _ in END_TO_END}
    count = 0
    for r in range(repeats + 1):
        for label, args in END_TO_END:
            count += 1
            out = workdir / f"e2e-{count}"
            argv = [a.format(out=out, scenario=scenario_file) for a in args]
            if argv[0] == "run":
                argv += ["--set", f"simulation.duration_s={duration}"]
            wall, rss, _ = _process(argv, workdir)
            if r == 0:
                continue  # the warm-up round
            got = rows[label]
            got.setdefault("wall_s", []).append(wall)
            got.setdefault("peak_rss_bytes", []).append(rss)
            if (out / "metrics.json").is_file():
                m = json.loads((out / "metrics.json").read_text())
                for key in ("before_run_s", "startup_s", "wall_s", "closing_s",
                            "real_time_factor"):  # fmt: skip
                    got.setdefault(f"run.{key}", []).append(m[key])
            shutil.rmtree(out, ignore_errors=True)
    section: dict[str, Any] = {"duration_s": duration, "repeats": repeats, "commands": {}}
    for label, got in rows.items():
        section["commands"][label] = {k: statistics.median(v) for k, v in got.items()}
        section["commands"][label]["wall_s_samples"] = got["wall_s"]
    # the writers alone, on this walk's samples, against the simulation's own CPU
    scn = _scenario([f"simulation.duration_s={duration}"])
    sim_cpus = []
    for _ in range(3):
        sim = Simulation(scn)
        c0 = time.process_time()
        res = sim.run()
        sim_cpus.append(time.process_time() - c0)
    sim_cpu = statistics.median(sim_cpus)
    writers = {}
    for fmt in ("parquet", "csv"):
        cpus = []
        for k in range(3):
            folder = workdir / f"writer-{fmt}-{k}"
            folder.mkdir()
            sink = timeseries_sink(folder, fmt)
            c0 = time.process_time()
            sink.start(res.columns, scn)
            for i in range(0, res.data.shape[0], 250):  # as the run hands them over
                sink.write(res.data[i : i + 250])
            sink.close(res.metrics)
            cpus.append(time.process_time() - c0)
            size = next(folder.iterdir()).stat().st_size
            shutil.rmtree(folder, ignore_errors=True)
        cpu = statistics.median(cpus)
        writers[fmt] = {"cpu_s": cpu, "fraction_of_simulation_cpu": cpu / sim_cpu,
                        "file_bytes": size}  # fmt: skip
    section["simulation_cpu_s"] = sim_cpu
    section["writers"] = writers
    section["memory"] = run_memory(memory_durations, workdir)
    return section


def run_memory(durations: tuple[float, ...], workdir: Path) -> dict[str, Any]:
    """Peak resident memory of ``hexapod run`` (a fresh process each) for each walk
    duration, without and with the recordings: flat when nothing grows with the walk."""
    out = {}
    for duration in durations:
        for record in (False, True):
            folder = workdir / f"memory-{duration:g}-{int(record)}"
            args = ["run", "--quiet", "--out", str(folder),
                    "--set", f"simulation.duration_s={duration}"]  # fmt: skip
            if not record:
                args.insert(1, "--no-record")
            wall, rss, _ = _process(args, workdir)
            m = json.loads((folder / "metrics.json").read_text())
            shutil.rmtree(folder, ignore_errors=True)
            out[f"{duration:g}{' recorded' if record else ''}"] = {
                "duration_s": duration, "recordings": record, "peak_rss_bytes": rss,
                "wall_s": wall, "steps": m["steps"],
                "samples": round(duration * _scenario([]).output.rate_hz),
            }  # fmt: skip
    for record in (False, True):
        rows = [r for r in out.values() if r["recordings"] == record]
        first = min(rows, key=lambda r: r["duration_s"])
        for r in rows:
            r["rss_vs_shortest"] = r["peak_rss_bytes"] / first["peak_rss_bytes"] - 1.0
    return out


def perturbed(overrides: list[str], which: str, scenario=None) -> list[str]:
    """``overrides`` with one of the PERTURBATIONS applied to the scenario they make (or to
    ``scenario``, the one they make from a file: :mod:`hexapod.studies.paper`)."""
    scn = scenario if scenario is not None else _scenario(overrides)
    if which == "body height +1 um":
        return [*overrides, f"locomotion.body_height_m={scn.locomotion.body_height_m + 1e-6!r}"]
    kp = list(scn.control.kp)
    kp[0] *= 1.0 + (1e-6 if which.endswith("(1+1e-6)") else -1e-6)
    return [*overrides, f"control.kp=[{', '.join(repr(k) for k in kp)}]"]


def _convergence_job(job: dict[str, Any]) -> dict[str, Any]:
    """One convergence run (a job of :mod:`hexapod.studies.backend`): metrics and CPU time."""
    from hexapod.sim import Simulation

    sim = Simulation(_scenario(job["overrides"]))
    c0 = time.process_time()
    m = sim.run().metrics
    return {"index": job["index"], "key": job["key"], "status": "ok", "metrics": m,
            "cpu_s": time.process_time() - c0}  # fmt: skip


def _composed(case: list[str], scheme: list[str]) -> list[str]:
    """A case's overrides then a scheme's; a scheme that sets its own stepping (fixed,
    rules) drops the case's ``simulation.min_step_s``, which only error control reads."""
    if any(s.startswith("simulation.stepping=") for s in scheme):
        case = [s for s in case if not s.startswith("simulation.min_step_s=")]
    return [*case, *scheme]


def convergence_section(workers: int, cases=CONVERGENCE_CASES, schemes=SCHEMES,
                        durations=None, progress: bool = True) -> dict[str, Any]:  # fmt: skip
    """Every index of each case at each scheme against the fixed ``REFERENCE_DT`` step, and
    the spread that the tiny PERTURBATIONS cause at the default scheme and the reference.

    A scheme is converged when every index is within its tolerance of the reference AND
    the default's and the reference's perturbation spreads are within it too.
    """
    ref_label, ref_settings = REFERENCE
    jobs = []
    for case, (extra, duration) in cases.items():
        duration = (durations or {}).get(case, duration)
        base = [*extra, f"simulation.duration_s={duration}"]
        for label, settings in (REFERENCE, *schemes):
            jobs.append((case, label, None, _composed(base, settings)))
        for label, settings in ((ref_label, ref_settings), ("default", [])):
            for which in PERTURBATIONS:
                jobs.append((case, label, which, perturbed(_composed(base, settings), which)))
    jobs.sort(key=lambda j: j[1] != ref_label)  # the long runs first
    results: dict[str, dict[tuple[str, str | None], tuple[dict, float]]] = {c: {} for c in cases}
    from hexapod.studies.backend import LocalBackend

    tasks = [{"index": i, "key": f"{c} | {lbl} | {w}", "overrides": o}
             for i, (c, lbl, w, o) in enumerate(jobs)]  # fmt: skip
    from hexapod.progress import Bar

    with Bar(len(tasks), "run", "bench convergence", progress) as bar:
        for row in LocalBackend(workers, _convergence_job).run(tasks):
            case, label, which, _ = jobs[row["index"]]
            if row["status"] != "ok":
                raise RuntimeError(f"bench convergence run {row['key']} failed: {row['error']}")
            results[case][label, which] = (row["metrics"], row["cpu_s"])
            bar.update()
    out = {}
    for case, (extra, _duration) in cases.items():
        got = results[case]
        ref, _ = got[ref_label, None]

        def spread(label, got=got, ref=ref):
            runs = [got[label, None][0]] + [got[label, w][0] for w in PERTURBATIONS]
            return {lbl: (max(map(get, runs)) - min(map(get, runs))) / abs(get(ref))
                    for lbl, get, _ in INDICES}  # fmt: skip

        spreads = {"default": spread("default"), ref_label: spread(ref_label)}
        spread_ok = all(abs(v[lbl]) <= tol for v in spreads.values() for lbl, _, tol in INDICES)
        rows = []
        for label, _settings in (REFERENCE, *schemes):
            m, cpu = got[label, None]
            errs = {lbl: get(m) / get(ref) - 1.0 for lbl, get, _ in INDICES}
            within = all(abs(errs[lbl]) <= tol for lbl, _, tol in INDICES)
            rows.append({
                "scheme": label, "reference": label == ref_label, "cpu_s": cpu,
                "real_time_factor_cpu": m["simulated_s"] / cpu, "steps": m["steps"],
                "fine_steps": m["fine_steps"], "relative_error": errs,
                "within_tolerance": within, "touchdowns": m["touchdowns"],
                "values": {lbl: get(m) for lbl, get, _ in INDICES},
            })  # fmt: skip
        out[case] = {
            "overrides": extra,
            "duration_s": ref["simulated_s"],
            "reference": {lbl: get(ref) for lbl, get, _ in INDICES},
            "spread": spreads,
            "spread_within_tolerance": spread_ok,
            "rows": rows,
        }
    return out


# -- convergence on a random sample ---------------------------------------------------------

#: The random sample's default seed. The sample is drawn before anything is tuned and the
#: seed stays fixed; nothing is tuned to it (a second seed, run once, is the check).
SAMPLE_SEED = 20261222
SAMPLE_COUNT = 24
SAMPLE_DURATION_S = 3.0
SAMPLE_REFERENCE_DT = 1e-6
#: What :func:`draw_sample` draws: the number of legs (one of these, equally likely), every
#: gait of :data:`hexapod.planner.gaits.GAITS`, every soil preset, motor or passive ankle,
#: cascade or pd control (each equally likely), and these [low, high] ranges: uniform, but
#: the soil stiffness scale and K_3 log-uniform, K_3 = 0 with probability SAMPLE_K3_ZERO.
#: The step length, body height and foot angle are the ranges a draw starts from: a draw
#: whose plan is out of reach is drawn again (so the sample holds reachable plans only).
SAMPLE_LEGS = (4, 6, 8, 10, 12)
SAMPLE_RANGES = {
    "locomotion.duty_factor": (0.5, 0.85),
    "locomotion.speed_m_s": (0.3, 2.0),
    "locomotion.step_length_m": (0.5, 1.2),
    "locomotion.body_height_m": (0.7, 0.95),
    "locomotion.foot_angle_rad": (-0.3, 0.3),
    "soil stiffness scale": (0.1, 10.0),  # x the preset's K_xF and K_yF, log-uniform
    "ankle.stiffness_Nm_rad": (0.1, 1000.0),  # K_3, log-uniform (or 0)
    "control.force_sensor.time_constant_s": (0.5e-3, 5e-3),
    "body mass scale": (0.5, 2.0),  # x Table 1's M_b
}
SAMPLE_K3_ZERO = 0.2
#: Draws of one configuration before :func:`draw_sample` gives up (a reachable plan is
#: found within a few in practice).
SAMPLE_MAX_DRAWS = 1000
GAIT_ABBREVIATIONS = {
    "wave": "W", "backward_wave": "BW", "equal_phase_half_cycle": "EPHC",
    "backward_equal_phase_half_cycle": "BEPHC", "equal_phase_full_cycle": "EPFC",
    "backward_equal_phase_full_cycle": "BEPFC",
}  # fmt: skip


def _draw_configuration(rng) -> tuple[str, list[str]]:
    """One configuration drawn from ``rng``: a short label and its ``--set`` overrides,
    every drawn value (rounded: 4 significant digits, the soil and body mass scales 3; the
    overrides are what runs). K_3 is drawn in [0.1, 1000] only when it is not 0."""
    import math

    from hexapod import params
    from hexapod.planner.gaits import GAITS

    def uniform(key):
        lo, hi = SAMPLE_RANGES[key]
        return float(rng.uniform(lo, hi))

    def log_uniform(key):
        lo, hi = SAMPLE_RANGES[key]
        return math.exp(float(rng.uniform(math.log(lo), math.log(hi))))

    def sig(x: float, digits: int = 4) -> float:
        return float(f"{x:.{digits}g}")

    legs = int(rng.choice(SAMPLE_LEGS))
    gait = str(rng.choice(GAITS))
    drawn = ("duty_factor", "speed_m_s", "step_length_m", "body_height_m", "foot_angle_rad")
    loco = {k: sig(uniform(f"locomotion.{k}")) for k in drawn}
    preset = str(rng.choice(sorted(params.SOIL_PRESETS)))
    soil_scale = sig(log_uniform("soil stiffness scale"), 3)
    ankle = str(rng.choice(("motor", "passive")))
    k3_zero = float(rng.uniform()) < SAMPLE_K3_ZERO
    k3 = 0.0 if k3_zero else sig(log_uniform("ankle.stiffness_Nm_rad"))
    law = str(rng.choice(("cascade", "pd")))
    sensor = sig(uniform("control.force_sensor.time_constant_s"))
    mass_scale = sig(uniform("body mass scale"), 3)
    soil = params.SOIL_PRESETS[preset]
    overrides = [
        f"robot.legs={legs}", f"locomotion.gait={gait}",
        *(f"locomotion.{k}={v!r}" for k, v in loco.items()),
        f"ground.preset={preset}",
        f"ground.stiffness_x_N_m={sig(soil['stiffness_x_N_m'] * soil_scale, 7)!r}",
        f"ground.stiffness_z_N_m={sig(soil['stiffness_z_N_m'] * soil_scale, 7)!r}",
        f"ankle.mode={ankle}", f"ankle.stiffness_Nm_rad={k3!r}", f"control.law={law}",
        f"control.force_sensor.time_constant_s={sensor!r}",
        f"robot.body_mass_kg={sig(params.TABLE1_ROBOT['body_mass_kg'] * mass_scale, 7)!r}",
    ]  # fmt: skip
    label = (f"{legs} legs {GAIT_ABBREVIATIONS[gait]}, {ankle}, {law}, soil x{soil_scale:g}, "
             f"mass x{mass_scale:g}")  # fmt: skip
    return label, overrides


def draw_sample(seed: int, count: int = SAMPLE_COUNT) -> list[tuple[str, list[str]]]:
    """``count`` configurations across the schema, (label, ``--set`` overrides) each,
    drawn with ``numpy.random.default_rng(seed)`` from :data:`SAMPLE_LEGS` and
    :data:`SAMPLE_RANGES`. A draw that does not validate or whose plan is out of reach
    (:func:`hexapod.scenario.plan_problems`) is drawn again from the same generator, so the
    sample depends on the seed alone, and the first k of a sample are the sample of k.
    ``hexapod run --set ...`` with a row's overrides runs that configuration."""
    import numpy as np

    from hexapod.scenario import ScenarioError, scenario_from_dict

    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        for _ in range(SAMPLE_MAX_DRAWS):
            label, overrides = _draw_configuration(rng)
            try:
                scenario_from_dict({}, overrides, check_plan=True)
            except ScenarioError:
                continue
            break
        else:
            raise RuntimeError(f"draw_sample: no reachable configuration in {SAMPLE_MAX_DRAWS} "
                               f"draws (seed {seed}, configuration {i + 1})")  # fmt: skip
        out.append((f"{i + 1:02d} {label}", overrides))
    return out


#: Set in a worker once it has run a tiny walk: the compiled loop is loaded, so that no
#: timed run pays for loading it.
_WARM: list[bool] = []


def _sample_job(job: dict[str, Any]) -> dict[str, Any]:
    """One run of the sample (a job of :mod:`hexapod.studies.backend`): its metrics and CPU
    seconds (``time.process_time`` around ``Simulation.run``); a diverged run is a row
    with status 'diverged', any other failure one with status 'error' (never raises)."""
    from hexapod.sim import Simulation, SimulationDiverged

    row: dict[str, Any] = {"index": job["index"], "key": job["key"]}
    try:
        if not _WARM:
            Simulation(_scenario(["simulation.duration_s=0.002"])).run()
            _WARM.append(True)
        sim = Simulation(_scenario(job["overrides"]))
        c0 = time.process_time()
        try:
            m = sim.run().metrics
        except SimulationDiverged as err:
            row.update(status="diverged", error=str(err), cpu_s=time.process_time() - c0)
            return row
        row.update(status="ok", metrics=m, cpu_s=time.process_time() - c0)
    except Exception as err:
        row.update(status="error", error=f"{type(err).__name__}: {err}")
    return row


def _relative_error(value: float, ref: float) -> float:
    """value / ref - 1; 0 when both are 0; inf (beyond any tolerance) when ``ref`` alone is
    0 or either is not finite."""
    import math

    if not (math.isfinite(value) and math.isfinite(ref)):
        return math.inf
    if ref == 0.0:
        return 0.0 if value == 0.0 else math.inf
    return value / ref - 1.0


def _sample_run(row: dict[str, Any]) -> dict[str, Any]:
    """What the section keeps of one run: status, CPU, step counts, the indices."""
    out: dict[str, Any] = {"status": row["status"], "cpu_s": row.get("cpu_s")}
    if row["status"] != "ok":
        out["error"] = row.get("error", "")
        return out
    m = row["metrics"]
    out.update({
        "steps": m["steps"], "step_evaluations": m["step_evaluations"],
        "rejected_steps": m["rejected_steps"], "event_steps": m["event_steps"],
        "stepping": m["stepping"], "simulated_s": m["simulated_s"],
        "real_time_factor_cpu": m["simulated_s"] / row["cpu_s"] if row["cpu_s"] else None,
        "values": {lbl: get(m) for lbl, get, _ in INDICES},
    })  # fmt: skip
    return out


def sample_section(seed: int = SAMPLE_SEED, count: int = SAMPLE_COUNT,
                   duration: float = SAMPLE_DURATION_S,
                   reference_dt: float = SAMPLE_REFERENCE_DT, workers: int = 2,
                   progress: bool = True, recheck: str = "beyond") -> dict[str, Any]:  # fmt: skip
    """Convergence on a random sample: each configuration of :func:`draw_sample` walked
    for ``duration`` s at the default numerics and at a fixed ``reference_dt`` step (the
    reference), in ``workers`` worker processes; for every index of :data:`INDICES` the
    default's relative error against the reference, the worst |error| / tolerance, the
    default run's CPU seconds and real-time factor (simulated s per CPU s). A run that
    diverged (or failed) makes a row saying so.

    Is the reference itself settled? ``recheck`` ('beyond': the rows beyond tolerance;
    'all'; 'none') walks those configurations again at ``reference_dt`` / 2: each row gets
    ``finer_reference``, ``reference_drift`` (the reference's relative difference from
    it, per index) and ``reference_settled`` (every drift within its tolerance). A row
    beyond tolerance against a reference that is not settled says nothing yet about the
    default."""
    if recheck not in ("beyond", "all", "none"):
        raise ValueError(f"recheck must be 'beyond', 'all' or 'none', got {recheck!r}")
    from hexapod.progress import Bar
    from hexapod.studies.backend import LocalBackend

    draws = draw_sample(seed, count)
    base = [f"simulation.duration_s={duration}"]
    reference = [*FIXED, f"simulation.dt_s={reference_dt}"]
    settings = {"reference": reference, "default": []}
    jobs = [(i, which, [*overrides, *base, *settings[which]])
            for which in settings for i, (_, overrides) in enumerate(draws)]  # fmt: skip
    tasks = [{"index": k, "key": f"{draws[i][0]} | {which}", "overrides": o}
             for k, (i, which, o) in enumerate(jobs)]  # fmt: skip
    got: dict[tuple[int, str], dict[str, Any]] = {}
    with Bar(len(tasks), "run", "bench sample", progress) as bar:
        for row in LocalBackend(workers, _sample_job).run(tasks):  # the references first
            i, which, _ = jobs[row["index"]]
            got[i, which] = row
            bar.update()
    rows = []
    for i, (label, overrides) in enumerate(draws):
        ref, default = (_sample_run(got[i, w]) for w in ("reference", "default"))
        row: dict[str, Any] = {"label": label, "overrides": overrides, "default": default,
                               "reference": ref}  # fmt: skip
        if ref["status"] == default["status"] == "ok":
            errs = {lbl: _relative_error(default["values"][lbl], ref["values"][lbl])
                    for lbl, _, _ in INDICES}  # fmt: skip
            ratios = {lbl: abs(errs[lbl]) / tol for lbl, _, tol in INDICES}
            worst = max(ratios, key=ratios.__getitem__)
            row.update(status="ok", relative_error=errs, ratio=ratios, worst_ratio=ratios[worst],
                       worst_index=worst, within_tolerance=ratios[worst] <= 1.0)  # fmt: skip
        else:
            runs = (("default", default), ("reference", ref))
            failed = [w for w, r in runs if r["status"] != "ok"]
            row.update(status=" and ".join(f"{w} {got[i, w]['status']}" for w in failed),
                       worst_ratio=None, worst_index=None, within_tolerance=False)  # fmt: skip
        rows.append(row)
    compared = [r for r in rows if r["status"] == "ok"]
    worst = max(compared, key=lambda r: r["worst_ratio"], default=None)
    rtf = [r["default"]["real_time_factor_cpu"] for r in rows
           if r["default"]["status"] == "ok" and r["default"]["real_time_factor_cpu"]]  # fmt: skip
    sec = {
        "seed": seed, "count": count, "duration_s": duration, "reference_dt_s": reference_dt,
        "reference": [*FIXED, f"simulation.dt_s={reference_dt}"],
        "legs": list(SAMPLE_LEGS), "ranges": {k: list(v) for k, v in SAMPLE_RANGES.items()},
        "k3_zero_probability": SAMPLE_K3_ZERO,
        "tolerances": {lbl: tol for lbl, _, tol in INDICES},
        "rows": rows,
        "summary": {
            "worst_ratio": worst["worst_ratio"] if worst else None,
            "worst_label": worst["label"] if worst else None,
            "worst_index": worst["worst_index"] if worst else None,
            "within_tolerance": sum(r["within_tolerance"] for r in rows),
            "compared": len(compared), "configurations": len(rows),
            "not_compared": [f"{r['label']}: {r['status']}" for r in rows if r["status"] != "ok"],
            "median_real_time_factor_cpu": statistics.median(rtf) if rtf else None,
        },
    }  # fmt: skip
    return recheck_sample(sec, recheck, workers, progress)


def recheck_sample(sec: dict[str, Any], recheck: str = "beyond", workers: int = 2,
                   progress: bool = True) -> dict[str, Any]:  # fmt: skip
    """The second references of a sample section (:func:`sample_section`, also one read
    back from bench.json): the configurations ``recheck`` names walked again at half the
    reference's step, into their rows; the summary's ``beyond_unsettled`` counts the rows
    beyond tolerance against a reference that is not settled. Returns ``sec``."""
    if recheck not in ("beyond", "all", "none"):
        raise ValueError(f"recheck must be 'beyond', 'all' or 'none', got {recheck!r}")
    rows = sec["rows"]
    draws = [(r["label"], r["overrides"]) for r in rows]
    # the section's own reference settings, its step halved
    kept = [o for o in sec["reference"] if not o.startswith("simulation.dt_s=")]
    finer = [f"simulation.duration_s={sec['duration_s']}", *kept,
             f"simulation.dt_s={sec['reference_dt_s'] / 2!r}"]  # fmt: skip
    _recheck_references(rows, draws, finer, recheck, workers, progress)
    beyond = [r for r in rows if r["status"] == "ok" and not r["within_tolerance"]]
    sec["summary"]["beyond_rechecked"] = sum("reference_settled" in r for r in beyond)
    sec["summary"]["beyond_unsettled"] = sum(r.get("reference_settled") is False for r in beyond)
    return sec


def _recheck_references(rows, draws, finer: list[str], recheck: str, workers: int,
                        progress: bool) -> None:  # fmt: skip
    """:func:`recheck_sample`'s runs (``finer``: the overrides of a step half as long),
    for the rows that ``recheck`` names, into those rows."""
    from hexapod.progress import Bar
    from hexapod.studies.backend import LocalBackend

    wanted = {"all": lambda r: True, "beyond": lambda r: not r["within_tolerance"],
              "none": lambda r: False}[recheck]  # fmt: skip
    pick = [i for i, r in enumerate(rows) if r["status"] == "ok" and wanted(r)]
    if not pick:
        return
    tasks = [{"index": k, "key": f"{draws[i][0]} | finer reference",
              "overrides": [*draws[i][1], *finer]} for k, i in enumerate(pick)]  # fmt: skip
    with Bar(len(tasks), "run", "bench sample, finer references", progress) as bar:
        for got in LocalBackend(workers, _sample_job).run(tasks):
            row = rows[pick[got["index"]]]
            fine = _sample_run(got) | {"key": got["key"]}
            row.pop("reference_drift", None)  # (a section read back: no stale verdict)
            row.pop("reference_settled", None)
            row["finer_reference"] = fine
            if fine["status"] == "ok":
                ref = row["reference"]["values"]
                drift = {k: _relative_error(ref[k], fine["values"][k]) for k, _, _ in INDICES}
                row["reference_drift"] = drift
                row["reference_settled"] = all(abs(drift[k]) <= tol for k, _, tol in INDICES)
            bar.update()


#: The marker of each numerical scheme in accuracy_speed.png (others: the spare ones).
SCHEME_MARKERS = {"default": "*", "fixed 2e-5": "s", "fixed 1e-5": "^", "fixed 1e-6": "o"}


def _scheme_order(scheme: str) -> tuple[int, float]:
    """default first, then the tolerances from the loosest, the step rules, the fixed steps
    from the coarsest."""
    m = re.search(r"\d[\d.e+-]*", scheme)
    number = -float(m.group(0)) if m else 0.0
    if scheme == "default":
        return (0, 0.0)
    if scheme.startswith("tolerance"):
        return (1, number)
    return (3, number) if scheme.startswith("fixed") else (2, 0.0)


@_styled
def plot_accuracy(acc: dict[str, Any], path: Path) -> None:
    """accuracy_speed.png (+ .svg): each case's worst |relative error| / tolerance over the
    converged indices against its real-time factor, one colour per case, one marker per
    scheme, the tolerance line; both keys beside the axes."""
    from matplotlib.lines import Line2D

    from hexapod.observers.figures import LIMIT_COLOR, RUN_COLORS, pyplot, save_figure

    plt = pyplot()
    floor = 1e-3
    fig, ax = plt.subplots(figsize=(9, 4.8), layout="constrained")
    spare = itertools.cycle("vDPXph<>hd8")
    markers: dict[str, str] = {}
    refs, floored = set(), False
    case_handles = []
    for k, (case, sec) in enumerate(acc.items()):
        refs |= {r["scheme"] for r in sec["rows"] if r["reference"]}
        rows = sorted((r for r in sec["rows"] if not r["reference"]),
                      key=lambda r: r["real_time_factor_cpu"])  # fmt: skip
        worst = [max(abs(r["relative_error"][lbl]) / tol for lbl, _, tol in INDICES) for r in rows]
        floored |= any(y < floor for y in worst)
        rtf = [r["real_time_factor_cpu"] for r in rows]
        ys = [max(y, floor) for y in worst]
        color = RUN_COLORS[k % len(RUN_COLORS)]
        ax.plot(rtf, ys, color=color, lw=1, alpha=0.6, zorder=2)
        for r, x, y in zip(rows, rtf, ys, strict=True):
            m = markers.setdefault(r["scheme"], SCHEME_MARKERS.get(r["scheme"]) or next(spare))
            ax.scatter(x, y, marker=m, s=150 if m == "*" else 45, color=color, edgecolor="k",
                       linewidth=0.5, zorder=3)  # fmt: skip
        case_handles.append(Line2D([], [], color=color, lw=2, label=case))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.axhline(1.0, color=LIMIT_COLOR, lw=1.4, ls="--", zorder=1)
    ax.set_xlabel(f"{V.index('real_time_factor').label} (simulated s per CPU s)")
    ref_dt = {m.group(0) for r in refs if (m := re.search(r"\d[\d.e+-]*", r))}
    ref = " / ".join(sorted(ref_dt)) or f"{REFERENCE_DT:g}"
    ax.set_ylabel(f"worst |relative error| / tolerance over the\nconverged indices, against "
                  f"a fixed {ref} s step")  # fmt: skip
    ax.set_title("Accuracy against speed")
    ax.grid(True, which="both", alpha=0.3)
    scheme_handles = [
        Line2D([], [], ls="none", marker=m, ms=11 if m == "*" else 6.5, mfc="0.6", mec="k",
               mew=0.5, label="default numerics" if s == "default"
               else f"{s} s step" if s.startswith("fixed") else s)
        for s, m in sorted(markers.items(), key=lambda sm: _scheme_order(sm[0]))
    ]  # fmt: skip
    scheme_handles.append(Line2D([], [], color=LIMIT_COLOR, lw=1.4, ls="--",
                                 label="tolerance (ratio 1)"))  # fmt: skip
    if floored:
        scheme_handles.append(
            Line2D([], [], ls="none", label=f"ratios < {floor:g} drawn at {floor:g}")
        )
    fig.legend(handles=case_handles, title="case (colour)", loc="outside right upper",
               alignment="left")  # fmt: skip
    fig.legend(handles=scheme_handles, title="numerics (marker)", loc="outside right lower",
               alignment="left")  # fmt: skip
    save_figure(fig, path)


def machine() -> dict[str, Any]:
    import mujoco
    import numba

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"date": time.strftime("%Y-%m-%d"), "cpu": cpu, "cores": os.cpu_count(),
            "python": platform.python_version(), "mujoco": mujoco.__version__,
            "numba": numba.__version__, "platform": platform.platform()}  # fmt: skip


def recordings_markdown(sec: dict[str, Any] | None) -> list[str]:
    if not sec:
        return []
    lines = ["", "## Recordings, default settings", "",
             "The default scenario (adaptive step, 1 kHz samples) without recordings "
             "(`--no-record`: scenario.yaml, the time series, metrics.json) and with them "
             f"(run.rrd + run.mcap as well), in one process, {sec['statistic']}. CPU counts "
             "every thread (the writer threads, Rerun's own); wall is what the run takes.",
             "", "| walk [s] | samples | repeats | CPU off / on [s] | CPU ratio | "
             "wall off / on [s] | wall ratio |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in sec["rows"].values():
        lines.append(
            f"| {r['duration_s']:g} | {r['samples']} | {r['repeats']} | {r['cpu_off_s']:.3f} / "
            f"{r['cpu_on_s']:.3f} | **{r['ratio_cpu']:.2f} x** | {r['wall_off_s']:.3f} / "
            f"{r['wall_on_s']:.3f} | **{r['ratio_wall']:.2f} x** |"
        )
    lines += ["", f"The recordings' CPU, as a line through the two walks: "
              f"{sec['per_run_ms_cpu']:.0f} ms per run (opening the files, the layout, the "
              f"static data) + {sec['per_sample_us_cpu']:.1f} us per sample (the "
              "simulation itself costs about as much per sample as the real-time section's "
              "CPU per simulated s / 1000)."]  # fmt: skip
    return lines


def sample_markdown(sec: dict[str, Any] | None) -> list[str]:
    """The random sample's section of bench.md ([] for a report without one)."""
    if not sec:
        return []
    import math

    labels = [V.index(k).label for k, _, _ in INDICES]
    tols = ", ".join(f"{V.index(k).label} {100 * tol:g} %" for k, tol in sec["tolerances"].items())
    ranges = "; ".join(f"{k} {lo:g} to {hi:g}" for k, (lo, hi) in sec["ranges"].items())
    ref = " ".join(f"`--set {o}`" for o in sec["reference"])
    duration = f"simulation.duration_s={sec['duration_s']:g}"
    rerun = f"--only sample --sample-seed {sec['seed']}" + (
        f" --sample-count {sec['count']}" if sec["count"] != SAMPLE_COUNT else ""
    )
    lines = ["", "## Convergence on a random sample", "",
             f"{sec['count']} configurations drawn with `numpy.random.default_rng"
             f"({sec['seed']})` (`hexapod bench {rerun}`, "
             f"`hexapod.studies.bench.draw_sample`): legs {', '.join(map(str, sec['legs']))}, "
             f"every gait, both ankles, cascade and pd control, every soil preset; {ranges} "
             f"(the soil stiffness scale and K_3 log-uniform, K_3 = 0 with probability "
             f"{sec['k3_zero_probability']:g}); a draw out of reach is drawn again. The "
             "sample was drawn before anything was tuned and nothing is tuned to it. Each "
             f"configuration walks {sec['duration_s']:g} s at the default numerics and at the "
             f"reference ({ref}); each index's relative error against the reference, "
             f"**bold** beyond its tolerance ({tols}). *worst*: the largest |error| / "
             "tolerance and its index. CPU [s] and RTF (simulated s per CPU s) of the "
             "default run, in its worker process (the runs share the machine's cores); "
             "steps / evaluations / rejected: its accepted steps, step evaluations and "
             "steps rejected by the error control (+ at contact events). The overrides "
             "of each row follow the table.", ""]  # fmt: skip
    head = ["#", "configuration", "CPU [s]", "RTF", "steps / evaluations / rejected",
            "reference CPU [s]", *labels, "worst", "within"]  # fmt: skip
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cell(e: float, tol: float) -> str:
        text = f"{100 * e:+.2f} %" if math.isfinite(e) else "inf"
        return text if abs(e) <= tol else f"**{text}**"

    def run_cells(r: dict[str, Any]) -> list[str]:
        if r["status"] != "ok":
            return [f"{r['cpu_s']:.2f}" if r.get("cpu_s") is not None else "", "", ""]
        evals = r["step_evaluations"] if r["step_evaluations"] is not None else "-"
        return [f"{r['cpu_s']:.2f}", f"{r['real_time_factor_cpu']:.2f}",
                f"{r['steps']} / {evals} / {r['rejected_steps']} + {r['event_steps']}"]  # fmt: skip

    for row in sec["rows"]:
        num, _, name = row["label"].partition(" ")
        d, ref_run = row["default"], row["reference"]
        ref_cpu = f"{ref_run['cpu_s']:.2f}" if ref_run.get("cpu_s") is not None else ""
        if row["status"] == "ok":
            errs = [cell(row["relative_error"][k], tol) for k, tol in sec["tolerances"].items()]
            worst = f"{row['worst_ratio']:.2f} ({V.index(row['worst_index']).label})"
            within = "yes" if row["within_tolerance"] else "no"
        else:
            errs = [""] * len(labels)
            worst, within = f"**{row['status']}**", "no"
        lines.append("| " + " | ".join([num, name, *run_cells(d), ref_cpu, *errs, worst, within])
                     + " |")  # fmt: skip
    s = sec["summary"]
    worst = "none"
    if s["worst_ratio"] is not None:
        worst = (f"**{s['worst_ratio']:.2f}** ({s['worst_label']}, "
                 f"{V.index(s['worst_index']).label})")  # fmt: skip
    rtf = s["median_real_time_factor_cpu"]
    text = (f"Worst |error| / tolerance over the sample: {worst}. Within tolerance: "
            f"**{s['within_tolerance']} of {s['configurations']}** configurations")  # fmt: skip
    beyond = s["compared"] - s["within_tolerance"]
    if beyond and s.get("beyond_rechecked"):
        text += (f" (of the {beyond} beyond it, {s['beyond_rechecked']} with the reference "
                 f"rechecked at half its step: {s['beyond_unsettled']} against a reference "
                 "that moves beyond tolerance)")  # fmt: skip
    if s["not_compared"]:
        text += f" ({len(s['not_compared'])} not compared: {'; '.join(s['not_compared'])})"
    if rtf is not None:
        text += f". Median RTF of the default runs: **{rtf:.2f}**"
    lines += ["", text + ".", ""]
    lines += _recheck_markdown(sec)
    lines += ["| # | the configuration at its default numerics |", "|---|---|"]
    for row in sec["rows"]:
        num = row["label"].partition(" ")[0]
        sets = " ".join(f"--set {o}" for o in [*row["overrides"], duration])
        lines.append(f"| {num} | `hexapod run {sets}` |")
    return lines


def _recheck_markdown(sec: dict[str, Any]) -> list[str]:
    """The sample's second references (:func:`_recheck_references`) as a paragraph."""
    checked = [r for r in sec["rows"] if "finer_reference" in r]
    if not checked:
        return []
    fine_dt = sec["reference_dt_s"] / 2
    out = [f"Is the reference settled? These configurations walked again at a fixed "
           f"{fine_dt:g} s step; the reference's largest |difference| from it / tolerance "
           "(settled: every index within its tolerance):", ""]  # fmt: skip
    for row in checked:
        num = row["label"].partition(" ")[0]
        if "reference_drift" not in row:
            out.append(f"- {num}: the finer run {row['finer_reference']['status']}")
            continue
        ratios = {k: abs(row["reference_drift"][k]) / tol for k, _, tol in INDICES}
        worst = max(ratios, key=ratios.__getitem__)
        verdict = "settled: the default's error is its own"
        if not row["reference_settled"]:
            verdict = "**not settled**: the default's error against it says nothing yet"
        out.append(f"- {num}: {ratios[worst]:.2f} ({V.index(worst).label}, "
                   f"{100 * row['reference_drift'][worst]:+.2f} %), {verdict}")  # fmt: skip
    return [*out, ""]


def markdown(report: dict[str, Any]) -> str:
    mc, ps = report["machine"], report["per_step"]
    # a report of the error-controlled step (its rows name their stepping): the shortest and
    # longest step; an earlier one: the fine and coarse step of the step rules
    stepped = any("stepping" in r for r in report["realtime"].values())
    lines = [
        "# Benchmark: speed, memory and accuracy",
        "",
        f"Generated by `{report['command']}` on {mc['date']}: {mc['cpu']}, {mc['cores']} "
        f"cores (shared VM), Python {mc['python']}, MuJoCo {mc['mujoco']}, numba "
        f"{mc['numba']}. CPU times (all threads of the process). "
        + ("**Quick mode: sizes too small for the numbers to mean anything.**"
           if report["quick"] else ""),
        "",
        "## Per step, at the same timestep",
        "",
        f"Default scenario at a fixed {ps['dt_s']:g} s step, {ps['duration_s']:g} s "
        f"simulated ({ps['steps']} steps), {ps['statistic']} ({ps['repeats']}).",
        "",
        "| | us / step | ratio |",
        "|---|---|---|",
        f"| (1) floor: `mj_step` alone, compiled loop | {ps['floor_us_per_step']:.2f} | 1 |",
        f"| (2) full simulation, no outputs written | {ps['full_us_per_step']:.2f} | "
        f"{ps['ratio_full_floor']:.2f} x (1) |",
        f"| (3) a run without recordings (`--no-record`: time series, metrics, scenario) | "
        f"{ps['outputs_us_per_step']:.2f} | {ps['ratio_outputs_full']:.3f} x (2) |",
        f"| (4) a run with recordings (Rerun + MCAP as well) | {ps['recorded_us_per_step']:.2f} "
        f"| **{ps['ratio_recorded_outputs']:.3f} x (3)** |",
        f"| (5) as (2), the built-in laws called as user laws (C callbacks, "
        f"`hexapod.laws`) | {ps['user_laws_us_per_step']:.2f} | "
        f"{ps['ratio_user_laws_full']:.3f} x (2) |",
        "",
        f"Outputs and recordings cost per sample ({ps['samples']} samples here, one per "
        f"{ps['steps'] // max(ps['samples'], 1)} steps), not per step: see the recordings "
        "at the default settings below for a walk with one sample per 7-8 steps.",
        "",
        "## Real time, default settings",
        "",
        "Each run alone on one core, the two cases interleaved, median of 5 (CPU time).",
        "",
        "| case | dt " + ("shortest / longest" if stepped else "fine / coarse")
        + " [s] | steps (fine) | CPU s per simulated s | real-time factor (CPU) | us / step |",
        "|---|---|---|---|---|---|",
    ]  # fmt: skip
    for case, r in report["realtime"].items():
        lines.append(
            f"| {case} | {r.get('min_step_s', r['dt_s']):g} / {r['dt_coarse_s'] or r['dt_s']:g} | "
            f"{r['steps']} "
            f"({r['fine_steps']}) | {r['cpu_s_per_simulated_s']:.2f} | "
            f"{r['real_time_factor_cpu']:.2f} | {r['us_per_step_cpu']:.1f} |"
        )
    evaluated = [(c, r) for c, r in report["realtime"].items() if "us_per_evaluation_cpu" in r]
    if evaluated:
        lines += ["", "The error control's cost: each accepted step is evaluated (kernel + "
                  "MuJoCo step) more than once, rejected attempts included; per evaluation it "
                  "costs about what a fixed step costs (compare the per-step table above).", "",
                  "| case | evaluations | rejected (error) | retried (event) | evaluations per "
                  "step | us / evaluation |", "|---|---|---|---|---|---|"]  # fmt: skip
        for case, r in evaluated:
            lines.append(f"| {case} | {r['step_evaluations']} | {r['rejected_steps']} | "
                         f"{r['event_steps']} | {r['step_evaluations'] / r['steps']:.2f} | "
                         f"{r['us_per_evaluation_cpu']:.1f} |")  # fmt: skip
    lines += recordings_markdown(report.get("recordings"))
    lines += [
        "",
        "## Scaling with the number of legs",
        "",
        "| legs | us / step (full) | us / step (floor) | ratio |",
        "|---|---|---|---|",
    ]
    for r in report["legs"].values():
        lines.append(f"| {r['legs']} | {r['full_us_per_step']:.2f} | "
                     f"{r['floor_us_per_step']:.2f} | {r['ratio_full_floor']:.2f} |")  # fmt: skip
    lines += ["", "## Memory", "",
              "| simulated [s] | steps | samples | peak RSS [MB] | logged samples [MB] | "
              "RSS less samples [MB] |", "|---|---|---|---|---|---|"]  # fmt: skip
    for r in report["memory"].values():
        lines.append(f"| {r['duration_s']:g} | {r['steps']} | {r['samples']} | "
                     f"{r['peak_rss_bytes'] / 1e6:.1f} | {r['samples_bytes'] / 1e6:.1f} | "
                     f"{r['rss_less_samples_bytes'] / 1e6:.1f} |")  # fmt: skip
    lines += end_to_end_markdown(report.get("end_to_end"))
    tols = ", ".join(f"{V.index(k).label} {100 * tol:g} %" for k, _, tol in INDICES)
    lines += ["", "## Convergence: accuracy against speed", "",
              f"Each index's relative error against a fixed {REFERENCE_DT:g} s step; **bold** "
              f"exceeds its tolerance ({tols}). *Spread*: the largest minus the smallest value "
              "of an index over the unperturbed run and three tiny perturbations "
              f"({', '.join(PERTURBATIONS)}), relative to the reference; a result whose spread "
              "exceeds its tolerance is not converged, whatever its distance to the reference. "
              "RTF: simulated seconds per CPU second, this run (the runs share 2 cores). "
              "![accuracy against speed](accuracy_speed.png)", "",
              "Vector: [accuracy_speed.svg](accuracy_speed.svg).", ""]  # fmt: skip
    for case, sec in report["convergence"].items():
        labels = [V.index(k).label for k, _, _ in INDICES]
        head = ["scheme", "CPU [s]", "RTF", "steps (fine)", *labels, "within"]
        extra = " ".join(f"`--set {o}`" for o in sec["overrides"]) or "the paper's defaults"
        lines += [f"### {case} ({sec['duration_s']:g} s walk; {extra})", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]  # fmt: skip

        def cell(e, tol, ref=False):
            if ref:
                return "ref"
            return f"{100 * e:+.2f} %" if abs(e) <= tol else f"**{100 * e:+.2f} %**"

        for row in sec["rows"]:
            cells = [cell(row["relative_error"][lbl], tol, row["reference"])
                     for lbl, _, tol in INDICES]  # fmt: skip
            lines.append(
                f"| {row['scheme']} | {row['cpu_s']:.1f} | "
                f"{row['real_time_factor_cpu']:.2f} | {row['steps']} ({row['fine_steps']}) | "
                + " | ".join(cells)
                + f" | {'yes' if row['within_tolerance'] else 'no'} |"
            )
        for label, spread in sec["spread"].items():
            cells = [cell(spread[lbl], tol) for lbl, _, tol in INDICES]
            ok = all(abs(spread[lbl]) <= tol for lbl, _, tol in INDICES)
            lines.append(f"| spread at {label.removesuffix(' (reference)')} | | | | "
                         + " | ".join(cells) + f" | {'yes' if ok else 'no'} |")  # fmt: skip
        default = next(r for r in sec["rows"] if r["scheme"] == "default")
        verdict = default["within_tolerance"] and sec["spread_within_tolerance"]
        ref = ", ".join(f"{k} = {v:.6g} {V.index(k).unit}"
                        for k, v in sec["reference"].items())  # fmt: skip
        lines += ["", f"Default numerics converged: **{'yes' if verdict else 'no'}**. "
                  f"Reference values (SI): {ref}", ""]  # fmt: skip
    if sample := sample_markdown(report.get("sample")):
        lines += sample[1:]  # (the convergence sections end with an empty line)
    return "\n".join(lines) + "\n"


def end_to_end_markdown(sec: dict[str, Any] | None) -> list[str]:
    """The "end to end" section's lines (none for a report without it)."""
    if not sec:
        return []
    lines = ["", "## End to end", "",
             f"Whole processes as a user runs them, the default walk ({sec['duration_s']:g} s "
             f"simulated), warm caches; median of {sec['repeats']} runs, the commands "
             "interleaved. *Before the run*: the interpreter, imports, validation and the "
             "model (metrics.json `before_run_s`); *simulation*: the step loop's wall time "
             "with the outputs written meanwhile (`wall_s`), and the real-time factor the run "
             "prints; *closing*: the writers' last rows and footers (`closing_s`).", "",
             "| command | wall [s] | before the run [s] | simulation [s] | real-time factor "
             "| closing [s] | peak RSS [MB] |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for label, r in sec["commands"].items():
        if "run.wall_s" in r:
            cells = (f"{r['run.before_run_s']:.2f} | {r['run.wall_s']:.2f} | "
                     f"{r['run.real_time_factor']:.1f}x | {r['run.closing_s']:.2f}")  # fmt: skip
        else:
            cells = " | | | "
        lines.append(f"| `{label}` | **{r['wall_s']:.2f}** | {cells} | "
                     f"{r['peak_rss_bytes'] / 1e6:.0f} |")  # fmt: skip
    lines += ["", "The time-series writers alone on this walk's samples (CPU, all threads), "
              f"against the simulation's own CPU ({sec['simulation_cpu_s']:.2f} s, no "
              "outputs):", "", "| format | CPU [s] | of the simulation's CPU | file [MB] |",
              "|---|---|---|---|"]  # fmt: skip
    for fmt, w in sec["writers"].items():
        lines.append(f"| {fmt} | {w['cpu_s']:.3f} | {100 * w['fraction_of_simulation_cpu']:.1f} % "
                     f"| {w['file_bytes'] / 1e6:.1f} |")  # fmt: skip
    lines += ["", "Peak resident memory of `hexapod run` by walk length (a fresh process each):",
              "", "| simulated [s] | recordings | samples | peak RSS [MB] | vs the shortest |",
              "|---|---|---|---|---|"]  # fmt: skip
    for r in sec["memory"].values():
        lines.append(f"| {r['duration_s']:g} | {'yes' if r['recordings'] else 'no'} | "
                     f"{r['samples']} | {r['peak_rss_bytes'] / 1e6:.0f} | "
                     f"{100 * r['rss_vs_shortest']:+.1f} % |")  # fmt: skip
    return lines


SECTIONS = (
    "per_step",
    "realtime",
    "recordings",
    "legs",
    "memory",
    "end_to_end",
    "convergence",
    "sample",
)
#: The layout of bench.json's sections: ``--only`` refuses a report of another format. A
#: section added later (recordings, sample) is optional in a report of the format it came
#: in with (:func:`markdown` renders a report without it), so adding one needs no new
#: format; changing an existing section's layout does.
FORMAT = 2
#: The random sample at ``--quick``: (configurations, walk [s], reference step [s]).
QUICK_SAMPLE = (2, 0.05, 1e-5)


def run(out: Path, quick: bool = False, workers: int = 2, repeats: int = 3,
        command: str = "hexapod bench", only: tuple[str, ...] = (),
        progress: bool = True, sample_seed: int = SAMPLE_SEED,
        sample_count: int | None = None) -> dict[str, Any]:  # fmt: skip
    """Run every section (or ``only`` those, keeping the others of ``out``/bench.json) and
    write bench.json, bench.md, accuracy_speed.png into ``out``. The random sample:
    ``sample_count`` configurations (default SAMPLE_COUNT, at ``quick`` QUICK_SAMPLE's) of
    ``sample_seed``."""
    unknown = [x for x in only if x not in SECTIONS]
    if unknown:
        raise ValueError(f"bench --only: unknown section(s) {unknown}; choose from {SECTIONS}")
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="hexapod-bench-"))
    say = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    if quick:
        sizes = {"per_step": 0.004, "realtime": 0.05, "recordings": (0.01, 0.02), "legs": 0.002,
                 "memory": (0.05, 0.1), "repeats": 1,
                 "end_to_end": (0.05, 1, (0.05, 0.1))}  # fmt: skip
        cases = {c: CONVERGENCE_CASES[c] for c in ("motor ankle", "passive ankle")}
        durations = dict.fromkeys(cases, 0.01)
        schemes = tuple(s for s in SCHEMES if s[0] in ("default", "fixed 2e-5"))
        count, sample_s, sample_dt = QUICK_SAMPLE
    else:
        sizes = {"per_step": 0.2, "realtime": 4.0, "recordings": (0.5, 4.0), "legs": 0.05,
                 "memory": (10.0, 60.0), "repeats": repeats,
                 "end_to_end": (4.0, 7, (10.0, 600.0))}  # fmt: skip
        cases, durations, schemes = CONVERGENCE_CASES, None, SCHEMES
        count, sample_s, sample_dt = SAMPLE_COUNT, SAMPLE_DURATION_S, SAMPLE_REFERENCE_DT
    count = count if sample_count is None else sample_count
    report: dict[str, Any] = {}
    if only:
        previous = out / "bench.json"
        if not previous.is_file():
            raise ValueError(f"bench --only needs an earlier full report at {previous}")
        report = json.loads(previous.read_text())
        if report.get("quick") != quick:
            raise ValueError(f"bench --only: {previous} was made with quick={report.get('quick')}")
        if report.get("format") != FORMAT:
            raise ValueError(
                f"bench --only: {previous} is of an older format (its sections "
                "differ from this version's): run them all, without --only"
            )
        command = f"{report.get('command', 'hexapod bench')}; then {command}"
    report.update({"command": command, "quick": quick, "format": FORMAT, "machine": machine()})
    todo = only or SECTIONS
    jobs = {
        "per_step": ("per step: floor, full, outputs, recorded, user laws ...",
                     lambda: per_step_section(sizes["per_step"], sizes["repeats"], work)),
        "realtime": ("real time, default settings ...",
                     lambda: realtime_section(sizes["realtime"], 1 if quick else 5)),
        "recordings": ("recordings, default settings ...",
                       lambda: recordings_section(sizes["recordings"], sizes["repeats"], work)),
        "legs": ("legs ...", lambda: legs_section(sizes["legs"])),
        "memory": ("memory ...", lambda: memory_section(sizes["memory"])),
        "end_to_end": ("end to end: whole commands, writers, memory ...",
                       lambda: end_to_end_section(*sizes["end_to_end"][:2], work,
                                                  sizes["end_to_end"][2])),
        "convergence": ("convergence: accuracy against speed ...",
                        lambda: convergence_section(workers, cases, schemes, durations,
                                                    progress)),
        "sample": (f"convergence on a random sample (seed {sample_seed}, {count} "
                   "configurations) ...",
                   lambda: sample_section(sample_seed, count, sample_s, sample_dt, workers,
                                          progress, "all" if quick else "beyond")),
    }  # fmt: skip
    try:
        for name in SECTIONS:
            if name in todo:
                say(jobs[name][0])
                report[name] = jobs[name][1]()
    finally:
        shutil.rmtree(work, ignore_errors=True)  # the runs' folders
    try:  # rendered before anything is written: a report that cannot be shown is not kept
        text = markdown(report)
        plot_accuracy(report["convergence"], Path(work.parent) / f"{work.name}.png")
    except Exception:
        # ... but what was computed is not lost either: the raw report, for a re-render
        kept = out / "bench.unrendered.json"
        kept.write_text(json.dumps(report, indent=2) + "\n")
        say(f"bench: the report did not render; what was computed is in {kept}")
        raise
    (out / "bench.json").write_text(json.dumps(report, indent=2) + "\n")
    shutil.move(Path(work.parent) / f"{work.name}.png", out / "accuracy_speed.png")
    svg = Path(work.parent) / f"{work.name}.svg"
    if svg.exists():
        shutil.move(svg, out / "accuracy_speed.svg")
    (out / "bench.md").write_text(text)
    return report
