"""Recording overhead: the same run with and without run.rrd + run.mcap, in one process.

    python scripts/bench_recording.py [--duration 4] [--repeats 3] [--set k=v ...]

Prints the wall and CPU seconds of each (CPU: ``time.process_time``, all threads of the
process, so the recorders' background threads count and other load on the machine does
not), the ratios (recordings on / off) and the file sizes, and writes the results to
docs/bench_recording.json. The CSV and JSON outputs are written in both cases; a warm-up
run comes first (the first run of a process also pays the kernels' load).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", type=Path, default=Path("docs") / "bench_recording.json")
    args = ap.parse_args(argv)
    from hexapod.runner import run_to_dir
    from hexapod.scenario import scenario_from_dict

    scn = scenario_from_dict({}, [f"simulation.duration_s={args.duration}", *args.overrides])
    tmp = Path(tempfile.mkdtemp())
    run_to_dir(scenario_from_dict({}, ["simulation.duration_s=0.01"]), tmp / "warm")
    walls = {False: [], True: []}
    cpus = {False: [], True: []}
    sizes = {}
    for rep in range(args.repeats):
        for record in (False, True):
            out = tmp / f"run-{rep}-{record}"
            t0, c0 = time.perf_counter(), time.process_time()
            run_to_dir(scn, out, record=record)
            walls[record].append(time.perf_counter() - t0)
            cpus[record].append(time.process_time() - c0)
            if record:
                sizes = {p.name: p.stat().st_size for p in sorted(out.iterdir())}
    # the minimum over interleaved repeats: other load on a shared machine only adds time
    off, on = min(walls[False]), min(walls[True])
    cpu_off, cpu_on = min(cpus[False]), min(cpus[True])
    result = {
        "scenario": scn.name, "duration_s": scn.simulation.duration_s, "repeats": args.repeats,
        "statistic": "minimum over interleaved repeats",
        "dt_s": scn.simulation.dt_s, "rate_hz": scn.output.rate_hz,
        "wall_s_recordings_off": off, "wall_s_recordings_on": on,
        "ratio_on_off": on / off, "cpu_s_recordings_off": cpu_off,
        "cpu_s_recordings_on": cpu_on, "cpu_ratio_on_off": cpu_on / cpu_off,
        "file_bytes": sizes,
    }  # fmt: skip
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
