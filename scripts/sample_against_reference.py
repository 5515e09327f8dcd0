"""A random sample's default runs again with other numerics, against its stored references.

``hexapod bench --only sample`` (or ``hexapod.studies.bench.sample_section``) walks each
configuration at the default numerics and at a fixed reference step, and keeps both in its
JSON (``docs/bench.json`` under ``sample``, or a section saved on its own). The reference
is the costly half (tens of seconds per configuration). This script re-runs only the
default half, with extra ``--set`` overrides, and compares it with the stored references:
how a change of numerics moves each configuration, at a tenth of the cost of a new sample.
It prints, per configuration, the stored worst |error| / tolerance and the new one (with
the index), the steps and the real-time factor (CPU), then the count within tolerance and
the median real-time factor.

Usage::

    python scripts/sample_against_reference.py docs/bench.json --set simulation.min_step_s=2.5e-6
    python scripts/sample_against_reference.py runs/sample-20261224/sample.json --rows 1,6,23 \\
        --set simulation.tolerance.rtol=0.0003 --set simulation.tolerance.atol_m=1.5e-06
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def _run(overrides: list[str]) -> tuple[dict[str, float], float, int] | str:
    """The converged indices, CPU [s] and steps of one run; its error in words if it fails."""
    from hexapod import vocabulary as V
    from hexapod.scenario import scenario_from_dict
    from hexapod.sim import simulate

    c0 = time.process_time()
    try:
        m = simulate(scenario_from_dict({}, overrides)).metrics
    except Exception as err:  # a diverged or refused run is a row of the table, not a stop
        return f"{type(err).__name__}: {err}"
    flat = V.flatten(m)
    return {k: flat[k] for k in V.CONVERGED}, time.process_time() - c0, m["steps"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sample", type=Path, help="bench.json (its 'sample') or a sample section")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--rows", help="comma-separated configuration numbers (default: all)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    from hexapod import vocabulary as V

    sec = json.loads(args.sample.read_text())
    sec = sec.get("sample", sec)
    rows = sec["rows"]
    if args.rows:
        rows = [rows[int(k) - 1] for k in args.rows.split(",")]
    jobs = [[*r["overrides"], f"simulation.duration_s={sec['duration_s']}", *args.sets]
            for r in rows]  # fmt: skip
    with ProcessPoolExecutor(args.workers) as ex:
        results = list(ex.map(_run, jobs))
    within, rtfs = 0, []
    for r, got in zip(rows, results, strict=True):
        if isinstance(got, str):
            print(f"{r['label'][:60]:60s} stored {r['worst_ratio']:.2f} | now failed: {got}")
            continue
        values, cpu, steps = got
        ref = r["reference"]["values"]
        ratio = {}
        for k in values:
            rel = abs(values[k] / ref[k] - 1) if ref[k] else abs(values[k])
            ratio[k] = rel / V.index(k).tolerance if math.isfinite(rel) else math.inf
        worst = max(ratio, key=ratio.get)
        within += ratio[worst] <= 1.0
        rtfs.append(sec["duration_s"] / cpu)
        print(f"{r['label'][:60]:60s} stored {r['worst_ratio']:.2f} | now {ratio[worst]:.2f} "
              f"({worst}), {steps} steps, {rtfs[-1]:.2f}x real time")  # fmt: skip
    median = statistics.median(rtfs) if rtfs else math.nan
    print(f"within tolerance: {within} of {len(rows)}; median real time {median:.2f}x; "
          f"overrides: {' '.join(args.sets) or 'none'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
