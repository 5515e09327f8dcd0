"""What the recordings cost: the default walk with and without run.rrd + run.mcap.

Both cases write scenario.yaml, the time series (timeseries.parquet, the default
``output.timeseries``) and metrics.json (that is ``--no-record``);
the recorded case adds the Rerun and MCAP sinks. Two measurements, interleaved repeats,
medians and their ratio (recorded / not recorded):

- in one process (``run_to_dir``, the modules imported and the kernels compiled once
  before), CPU time of the process (all threads: the writers' background threads count)
  and wall time;
- the whole command ``hexapod run`` in a fresh process (start-up and imports included:
  what a user waits for), wall time and CPU time of the child.

The machine may be shared: what other processes used during the measurements (all CPU time
of the machine from /proc/stat, minus this process's and its children's) is printed with
the tables, in cores. The recordings are written in threads of their own that run while
the step loop simulates (without the GIL), on a second core if one is free: with the
other cores busy, the wall ratio tends to the CPU ratio.

Usage: ``python scripts/bench_recording.py [--repeats 5] [--duration 4] [--out FILE.md]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def machine_busy_s() -> float:
    """CPU time [s] the whole machine has spent busy so far (Linux /proc/stat; 0 elsewhere)."""
    try:
        with open("/proc/stat") as fh:
            ticks = [int(x) for x in fh.readline().split()[1:]]
    except OSError:
        return 0.0
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")  # less idle, iowait


def in_process(duration: float, repeats: int, work: Path) -> dict[str, list[float]]:
    import foxglove  # noqa: F401  (imported once, as in a long session)
    import rerun  # noqa: F401

    from hexapod.runner import run_to_dir
    from hexapod.scenario import load_scenario

    scn = load_scenario(None, [f"simulation.duration_s={duration}"])
    run_to_dir(scn, work / "warm", record=True)  # compile, load, first writes
    out: dict[str, list[float]] = {"cpu_off": [], "cpu_on": [], "wall_off": [], "wall_on": [],
                                   "others_off": [], "others_on": []}  # fmt: skip
    for rep in range(repeats):
        for record in (False, True):
            key = "on" if record else "off"
            folder = work / f"{key}-{rep}"
            b0, c0, w0 = machine_busy_s(), time.process_time(), time.perf_counter()
            run_to_dir(scn, folder, record=record)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            out[f"cpu_{key}"].append(cpu)
            out[f"wall_{key}"].append(wall)
            out[f"others_{key}"].append(max(0.0, machine_busy_s() - b0 - cpu) / wall)
            shutil.rmtree(folder)
    return out


def whole_command(duration: float, repeats: int, work: Path) -> dict[str, list[float]]:
    exe = [sys.executable, "-m", "hexapod.cli", "run", "--quiet",
           "--set", f"simulation.duration_s={duration}"]  # fmt: skip
    out: dict[str, list[float]] = {"cpu_off": [], "cpu_on": [], "wall_off": [], "wall_on": [],
                                   "others_off": [], "others_on": []}  # fmt: skip
    for rep in range(repeats):
        for record in (False, True):
            key = "on" if record else "off"
            folder = work / f"cmd-{key}-{rep}"
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            b0, c0, w0 = machine_busy_s(), time.process_time(), time.perf_counter()
            subprocess.run([*exe, "--out", str(folder), *([] if record else ["--no-record"])],
                           check=True, capture_output=True)  # fmt: skip
            wall = time.perf_counter() - w0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
            out[f"cpu_{key}"].append(cpu)
            out[f"wall_{key}"].append(wall)
            own = cpu + time.process_time() - c0
            out[f"others_{key}"].append(max(0.0, machine_busy_s() - b0 - own) / wall)
            shutil.rmtree(folder)
    return out


def table(title: str, r: dict[str, list[float]]) -> list[str]:
    med = {k: statistics.median(v) for k, v in r.items()}
    return [
        f"{title}:",
        "",
        "| | no recordings [s] | Rerun + MCAP [s] | ratio |",
        "|---|---|---|---|",
        f"| CPU | {med['cpu_off']:.3f} | {med['cpu_on']:.3f} | "
        f"{med['cpu_on'] / med['cpu_off']:.2f} x |",
        f"| wall | {med['wall_off']:.3f} | {med['wall_on']:.3f} | "
        f"{med['wall_on'] / med['wall_off']:.2f} x |",
        "",
        f"Other processes meanwhile: {med['others_off']:.2f} / {med['others_on']:.2f} cores "
        f"(median; this machine has {os.cpu_count()}).",
        "",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--duration", type=float, default=4.0, help="simulated time [s]")
    ap.add_argument("--out", type=Path, help="also write the tables to this Markdown file")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="hexapod-bench-rec-") as tmp:
        work = Path(tmp)
        proc = in_process(args.duration, args.repeats, work)
        cmd = whole_command(args.duration, max(1, args.repeats // 2 + 1), work)
    lines = [
        f"## Recording overhead: default walk, {args.duration:g} s simulated "
        f"(medians of interleaved repeats; {time.strftime('%Y-%m-%d')})",
        "",
        *table(f"In one process ({args.repeats} repeats)", proc),
        *table("The whole `hexapod run` command", cmd),
    ]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
