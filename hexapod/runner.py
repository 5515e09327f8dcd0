"""Run a scenario into an output folder, and check metrics against a baseline.

``run_to_dir`` is what ``hexapod run`` and ``hexapod compare`` do for each scenario: write
``scenario.yaml`` first, stream ``timeseries.csv`` during the run and ``metrics.json`` at
the end (also, with the status, when the run diverges or is interrupted).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hexapod.observers.outputs import CsvSink, write_metrics
from hexapod.scenario import Scenario

#: Metrics that depend on the machine, not the model: never compared with a baseline.
UNCOMPARED = {"status", "wall_s", "real_time_factor", "us_per_step", "contact_fallback_steps"}


@dataclass
class RunOutcome:
    out: Path
    status: str  # "ok", "diverged" or "interrupted"
    metrics: dict[str, Any]
    error: str | None = None


def run_to_dir(scenario: Scenario, out: Path, progress=None, record: bool = True) -> RunOutcome:
    """Simulate ``scenario`` writing scenario.yaml, timeseries.csv, metrics.json in ``out``,
    and the recordings run.rrd and run.mcap (``output.rerun``/``output.mcap``; ``record``
    False skips both).

    The model is built and the plan checked before the folder is created, so bad input
    leaves nothing behind. Divergence and Ctrl-C are caught and reported in the outcome.
    """
    from hexapod.sim import Simulation, SimulationDiverged

    sim = Simulation(scenario)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "scenario.yaml").write_text(scenario.to_yaml())
    sinks = [CsvSink(out / "timeseries.csv")]
    if record and scenario.output.rerun:
        from hexapod.observers.recording import RerunSink

        sinks.append(RerunSink(out / "run.rrd"))
    if record and scenario.output.mcap:
        from hexapod.observers.recording import McapSink

        sinks.append(McapSink(out / "run.mcap"))
    try:
        result = sim.run(sinks, progress)
    except SimulationDiverged as err:
        metrics = {"status": "diverged", "error": str(err), "simulated_s": err.t}
        write_metrics(out / "metrics.json", metrics)
        return RunOutcome(out, "diverged", metrics, str(err))
    except KeyboardInterrupt:
        metrics = {"status": "interrupted"}
        write_metrics(out / "metrics.json", metrics)
        return RunOutcome(out, "interrupted", metrics, "interrupted")
    write_metrics(out / "metrics.json", result.metrics)
    return RunOutcome(out, "ok", result.metrics)


def flatten(metrics: dict[str, Any], prefix: str = "") -> dict[str, float]:
    """Numeric metrics as ``name`` / ``name.hip`` / ``name.3`` (leg 3) -> value."""
    flat: dict[str, float] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if key in UNCOMPARED or key == "tolerances":
            continue
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        elif isinstance(value, list | tuple):
            for i, v in enumerate(value):
                if isinstance(v, int | float):
                    flat[f"{name}.{i + 1}"] = float(v)
        elif isinstance(value, bool):
            continue
        elif isinstance(value, int | float):
            flat[name] = float(value)
    return flat


@dataclass
class Check:
    name: str
    baseline: float
    value: float | None
    rtol: float
    ok: bool

    @property
    def rel_diff(self) -> float:
        if self.value is None:
            return math.nan
        if self.baseline == 0:
            return 0.0 if self.value == 0 else math.inf
        return self.value / self.baseline - 1.0


def load_baseline(path: Path) -> tuple[dict[str, float], dict[str, float]]:
    """A baseline file: a ``metrics.json``, optionally with ``"tolerances": {name: rtol}``
    (names as printed by the check, e.g. ``torque_rms_Nm.hip``)."""
    data = json.loads(Path(path).read_text())
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a baseline must be a JSON object of metrics")
    tol = data.get("tolerances", {}) or {}
    if not all(isinstance(v, int | float) and v >= 0 for v in tol.values()):
        raise ValueError(f"{path}: 'tolerances' must map index names to rtol values >= 0")
    return flatten(data), {k: float(v) for k, v in tol.items()}


def check_against(
    metrics: dict[str, Any], baseline: dict[str, float], tolerances: dict[str, float],
    rtol: float, atol: float = 1e-12,
) -> list[Check]:  # fmt: skip
    """Each baseline index against the run: |value - base| <= rtol |base| + atol."""
    run = flatten(metrics)
    checks = []
    for name, base in baseline.items():
        tol = tolerances.get(name, tolerances.get(name.split(".")[0], rtol))
        value = run.get(name)
        ok = value is not None and abs(value - base) <= tol * abs(base) + atol
        checks.append(Check(name, base, value, tol, ok))
    return checks


def format_checks(checks: list[Check]) -> str:
    w = max([len(c.name) for c in checks] + [5])
    lines = [f"  {'index':<{w}}  {'baseline':>13}  {'run':>13}  {'diff':>9}  {'rtol':>7}",
             f"  {'-' * w}  {'-' * 13}  {'-' * 13}  {'-' * 9}  {'-' * 7}"]  # fmt: skip
    for c in checks:
        run = "missing" if c.value is None else f"{c.value:13.6g}"
        mark = "" if c.ok else "  FAIL"
        lines.append(f"  {c.name:<{w}}  {c.baseline:13.6g}  {run:>13}  "
                     f"{c.rel_diff * 100:+8.3f}%  {c.rtol:7.2g}{mark}")  # fmt: skip
    return "\n".join(lines)


def read_complete_rows(path: Path, width: int):
    """The rows of a ``timeseries.csv`` that were written whole: a run killed hard may
    leave a last line cut short. Returns (columns, data)."""
    import io

    import numpy as np

    text = Path(path).read_text()
    header, _, body = text.partition("\n")
    columns = tuple(header.strip().split(","))
    if len(columns) != width:
        raise ValueError(f"{path}: {len(columns)} columns, the scenario has {width}")
    lines = body.split("\n")
    if lines and not text.endswith("\n"):
        lines = lines[:-1]  # cut short by the kill
    lines = [ln for ln in lines if ln.count(",") == width - 1]
    data = np.loadtxt(io.StringIO("\n".join(lines)), delimiter=",", ndmin=2)
    return columns, data.reshape(-1, width)


def recover(out: Path) -> tuple[int, float]:
    """Rewrite ``run.rrd`` and ``run.mcap`` of a run folder whole, from its
    ``scenario.yaml`` and ``timeseries.csv`` (after a hard kill, SIGKILL or power loss,
    the recordings have no footer and miss their last seconds; the CSV is flushed every
    250 samples). The values are the CSV's (10 significant digits). ``metrics.json`` is
    written with status "killed" if the run left none. Returns (samples, last t [s])."""
    from hexapod.observers.recording import McapSink, RerunSink
    from hexapod.scenario import load_scenario
    from hexapod.sim import timeseries_columns

    out = Path(out)
    for name in ("scenario.yaml", "timeseries.csv"):
        if not (out / name).is_file():
            raise ValueError(f"{out}: no {name}, not a run folder of `hexapod run`")
    scenario = load_scenario(out / "scenario.yaml")
    columns = timeseries_columns(scenario.robot.legs)
    found, data = read_complete_rows(out / "timeseries.csv", len(columns))
    if found != columns:
        raise ValueError(f"{out / 'timeseries.csv'}: its columns are not this version's")
    metrics_path = out / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else None
    if metrics is None:
        t = float(data[-1, 0]) if len(data) else 0.0
        write_metrics(metrics_path, {"status": "killed", "simulated_s": t})
    finished = metrics if metrics and metrics.get("status") == "ok" else None
    for sink in (RerunSink(out / "run.rrd"), McapSink(out / "run.mcap")):
        sink.start(columns, scenario)
        if len(data):
            sink.write(data)
        sink.close(finished)
    return len(data), float(data[-1, 0]) if len(data) else 0.0
