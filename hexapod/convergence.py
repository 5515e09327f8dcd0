"""The convergence check: is a run's result a property of the model or of its step size?

``simulation.check_convergence`` (``hexapod run --check-convergence``; sweeps and
optimisations for a stated fraction of their points, the optimiser for its best point)
runs a scenario again with tighter numerics (:func:`tightened`: every
``simulation.tolerance`` x 0.1 under ``stepping: error``, with the halves' state kept
instead of the Richardson extrapolation, whose error floor no tolerance lowers; the step
dt_s / 10 under ``fixed``; dt_s and dt_coarse_s / 10 under ``rules``) and compares each
index that has a convergence tolerance (:data:`hexapod.vocabulary.CONVERGED`, the bench's
indices and tolerances) with the tightened run's (:func:`difference`):

    relative difference d = value / tightened - 1,    within: abs(d) <= tolerance

and the run is within tolerance when every index is. ``worst_ratio`` is the largest
abs(d) / tolerance (at most 1 when within). The result is a JSON-safe dict (non-finite
numbers are None), written under ``convergence`` in metrics.json.

Where it sits: above :mod:`hexapod.sim` (it drives a simulation), below the runner and the
studies that call it. Not an observer: the observers (metrics, outputs, recordings) are fed
by ``hexapod.sim``, which imports them; a module there that runs ``hexapod.sim`` would turn
that layering round.
"""

from __future__ import annotations

import math
import time
from typing import Any

from hexapod import params
from hexapod import vocabulary as V
from hexapod.scenario import Scenario

#: The default factor: tolerances x 0.1, fixed steps / 10.
FACTOR = params.CONVERGENCE_CHECK_FACTOR


def _divisor(factor: float) -> int:
    """The whole number k = 1 / factor that divides a fixed or rules step (so that the
    tightened dt_s still divides the sample interval)."""
    k = round(1.0 / factor)
    if k < 2 or abs(1.0 / factor - k) > 1e-9 * k:
        raise ValueError(f"the convergence check's factor must be 1/k for a whole k >= 2 "
                         f"under stepping fixed or rules (got {factor:g}): the tightened "
                         "dt_s must divide the sample interval")  # fmt: skip
    return k


def _whole(factor: float) -> int:
    """The whole number k <= 1 / factor (at least 2) that divides the shortest step under
    error control (any whole k keeps dt_s a divisor of the sample interval)."""
    return max(2, math.floor(1.0 / factor + 1e-9))


def tightened(scenario: Scenario, factor: float = FACTOR) -> Scenario:
    """``scenario`` with tighter numerics: stepping 'error': every ``simulation.tolerance``
    times ``factor`` and dt_s (the event location precision; the shortest step follows it
    when min_step_s is null) and event_precision_s and min_step_s (if set) / k, k the whole
    number <= 1 / factor (dt_max_s kept); 'fixed': dt_s / k; 'rules': dt_s and
    dt_coarse_s / k (k = 1 / factor, a whole number >= 2: the rules' time constants are
    kept). ``check_convergence`` is off in it. ValueError (one
    line, naming the field) when the result is not a valid scenario, e.g. dt_s / k below
    the shortest step."""
    if not (isinstance(factor, int | float) and math.isfinite(factor) and 0 < factor < 1):
        raise ValueError(f"the convergence check's factor must lie in (0, 1), got {factor!r}")
    tree = scenario.to_dict()
    sim = tree["simulation"]
    sim["check_convergence"] = False
    own = scenario.simulation
    if own.stepping == "error":
        sim["tolerance"] = own.tolerance.scaled(factor)
        # the shortest step too: a step the error control wants shorter than the shortest
        # (min_step_s; null: dt_s / 10, following dt_s) is taken at it unchecked, and the
        # contact events are located within dt_s, so a tolerance alone cannot tighten what
        # they limit (issue 23: a walk 3.8 % off its reference, which tolerance x 0.1 moved
        # by at most 0.2 %)
        sim["dt_s"] = own.dt_s / _whole(factor)
        for name in ("event_precision_s", "min_step_s"):  # likewise, when set
            if getattr(own, name) is not None:
                sim[name] = getattr(own, name) / _whole(factor)
        # and without the local extrapolation: it has an error floor that a tighter
        # tolerance does not lower (docs/model.md, "Richardson's floor"), so a check at its
        # own tolerance / 10 would agree with itself, off the reference by the same bias
        if own.error_estimate == "richardson":
            sim["error_estimate"] = "doubling"
    else:
        k = _divisor(factor)
        sim["dt_s"] = own.dt_s / k
        if own.stepping == "rules" and own.dt_coarse_s is not None:
            sim["dt_coarse_s"] = own.dt_coarse_s / k
    from pydantic import ValidationError

    from hexapod.scenario import _problems

    try:
        return Scenario.model_validate(tree)
    except ValidationError as err:
        detail = "; ".join(f"{p}: {m}" for p, _, m in _problems(err))
        raise ValueError(f"the convergence check cannot tighten {scenario.name}: "
                         f"{detail}") from None  # fmt: skip


def changes(scenario: Scenario, tight: Scenario) -> dict[str, list[Any]]:
    """The settings the tightened scenario changed: dotted path -> [run's, tightened]."""
    a, b = scenario.simulation, tight.simulation
    out: dict[str, list[Any]] = {}
    for name in type(a.tolerance).model_fields:
        x, y = getattr(a.tolerance, name), getattr(b.tolerance, name)
        if x != y:
            out[f"simulation.tolerance.{name}"] = [x, y]
    for name in ("dt_s", "min_step_s", "event_precision_s", "dt_coarse_s", "error_estimate"):
        x, y = getattr(a, name), getattr(b, name)
        if x != y:
            out[f"simulation.{name}"] = [x, y]
    return out


def _finite(x: Any) -> float | int | None:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return None
    return x


def relative_difference(value: Any, reference: Any) -> float | None:
    """value / reference - 1 (0 when both are 0); None when either is missing or not finite,
    or the reference is 0 and the value is not."""
    v, r = _finite(value), _finite(reference)
    if v is None or r is None:
        return None
    if r == 0:
        return 0.0 if v == 0 else None
    d = v / r - 1.0
    return d if math.isfinite(d) else None


def difference(metrics: dict[str, Any], reference: dict[str, Any]) -> dict[str, Any]:
    """Each index of :data:`hexapod.vocabulary.CONVERGED` of ``metrics`` against the
    tightened run's ``reference`` (metrics.json dicts, or their flattened rows): ``within``,
    ``worst_ratio``, ``worst_index`` and per index ``value``, ``tightened``,
    ``relative_difference``, ``tolerance``, ``within``. A missing or non-finite value is
    not within (its ratio unknown: ``worst_ratio`` None, ``worst_index`` that index); an
    index neither has is left out, and with none to compare the check is not within."""
    flat, ref = V.flatten(metrics), V.flatten(reference)
    indices: dict[str, dict[str, Any]] = {}
    worst, worst_key = 0.0, None
    for key in V.CONVERGED:
        if key not in flat and key not in ref:
            continue
        tol = V.index(key).tolerance
        d = relative_difference(flat.get(key), ref.get(key))
        ratio = abs(d) / tol if d is not None else math.inf
        indices[key] = {"value": _finite(flat.get(key)), "tightened": _finite(ref.get(key)),
                        "relative_difference": d, "tolerance": tol,
                        "within": ratio <= 1.0}  # fmt: skip
        if worst_key is None or ratio > worst:
            worst, worst_key = ratio, key
    if not indices:
        worst = math.inf
    return {"within": bool(indices) and all(e["within"] for e in indices.values()),
            "worst_ratio": worst if math.isfinite(worst) else None,
            "worst_index": worst_key, "indices": indices}  # fmt: skip


def check(scenario: Scenario, metrics: dict[str, Any], factor: float = FACTOR,
          progress=None) -> dict[str, Any]:  # fmt: skip
    """Run :func:`tightened` (``hexapod.sim.Simulation(...).run()``, no outputs) and compare
    ``metrics`` (the run's) with it (:func:`difference`). Returns the JSON-safe dict written
    under ``convergence`` in metrics.json: ``factor``, ``stepping``, ``changed`` (the
    settings tightened, [run's, tightened]), ``status`` ("ok", or "diverged" with
    ``error``: then not within), ``within``, ``worst_ratio``, ``worst_index``, ``indices``,
    ``steps`` (of the tightened run) and ``cpu_s`` (its CPU time). ``progress(fraction, t)``
    as for :meth:`hexapod.sim.Simulation.run`. A KeyboardInterrupt passes through."""
    from hexapod.sim import Simulation, SimulationDiverged

    tight = tightened(scenario, factor)
    out: dict[str, Any] = {"factor": factor, "stepping": scenario.simulation.stepping,
                           "changed": changes(scenario, tight)}  # fmt: skip
    c0 = time.process_time()
    try:
        reference = Simulation(tight).run(progress=progress).metrics
    except SimulationDiverged as err:
        out.update(diverged(str(err)))
    else:
        out["status"] = "ok"
        out.update(difference(metrics, reference))
        out["steps"] = reference["steps"]
    out["cpu_s"] = time.process_time() - c0
    return out


def diverged(error: str, status: str = "diverged") -> dict[str, Any]:
    """The verdict of a check whose tightened run did not give indices (``status``: why)."""
    return {"status": status, "error": error, "within": False, "worst_ratio": None,
            "worst_index": None, "indices": {}}  # fmt: skip


def interrupted(scenario: Scenario, factor: float = FACTOR) -> dict[str, Any]:
    """The ``convergence`` block of a run whose check was interrupted (no verdict)."""
    return {"factor": factor, "stepping": scenario.simulation.stepping,
            "status": "interrupted", "within": None, "worst_ratio": None}  # fmt: skip


def _tightened_fields(conv: dict[str, Any]) -> str:
    """The settings a check tightens, by name."""
    stepping = conv.get("stepping")
    if stepping == "error":
        return "simulation.tolerance"
    return "simulation.dt_s and dt_coarse_s" if stepping == "rules" else "simulation.dt_s"


def settings_text(conv: dict[str, Any]) -> str:
    """What the check tightened, in words (``simulation.tolerance x 0.1``, ``dt_s / 10``)."""
    factor = conv.get("factor", FACTOR)
    if conv.get("stepping") == "error":
        text = f"{_tightened_fields(conv)} x {factor:g}"
        dt = (conv.get("changed") or {}).get("simulation.dt_s")
        if dt is None and "changed" in conv:  # a check from before dt_s was divided too
            return text
        text = f"{text} and dt_s / {round(dt[0] / dt[1]) if dt else _whole(factor)}"
        est = (conv.get("changed") or {}).get("simulation.error_estimate")
        return f"{text}, error_estimate {est[1]}" if est else text
    return f"{_tightened_fields(conv)} / {round(1 / factor) if factor else 0}"


def plan_text(scenario: Scenario, factor: float = FACTOR) -> str:
    """What a check of ``scenario`` will tighten, in words, before it runs (a run's header):
    :func:`settings_text` of the settings :func:`tightened` changes."""
    tight = tightened(scenario, factor)
    stepping = scenario.simulation.stepping
    return settings_text({"stepping": stepping, "factor": factor,
                          "changed": changes(scenario, tight)})  # fmt: skip


def step_text(scn: Scenario, metrics: dict[str, Any] | None = None) -> str:
    """The step scheme of a scenario in words (a run's header, ``comparison.md``): under
    error control the tolerance and the step range, which is not a fixed step; with a run's
    ``metrics``, also the mean step it took (simulated time / accepted steps)."""
    sim = scn.simulation
    if sim.stepping == "error":
        tol = sim.tolerance
        tick = scn.tick_s
        text = (f"error-controlled steps of {tick:g}-{scn.coarse_ticks * tick:g} s "
                f"(rtol {tol.rtol:g}, atol {tol.atol_m:g} m, {tol.atol_m_s:g} m/s, "
                f"{tol.atol_N:g} N)")  # fmt: skip
        if scn.event_ticks > 1:
            text += f", contact events within {scn.event_ticks * tick:g} s"

    elif scn.coarse_ticks == 1:
        text = f"fixed steps of {sim.dt_s:g} s"
    else:
        text = (f"steps of {scn.coarse_ticks * sim.dt_s:g} s by the step rules, {sim.dt_s:g} s "
                "at contact events")  # fmt: skip
    steps, t = (metrics or {}).get("steps"), (metrics or {}).get("simulated_s")
    if scn.coarse_ticks > 1 and isinstance(steps, int) and steps > 0 and isinstance(t, int | float):
        text += f", mean step {t / steps:.3g} s over {steps} steps"
    return text


def verdict(conv: dict[str, Any]) -> str:
    """One line: within tolerance (and the worst index), or NOT within and which are not."""
    status = conv.get("status", "ok")
    if status == "interrupted":
        return "convergence check interrupted: no verdict"
    if status != "ok":
        return f"NOT within tolerance: the tightened run {status}: {conv.get('error', '')}"
    indices = conv.get("indices") or {}
    worst = conv.get("worst_index")
    label = V.index(worst).label if worst else "-"
    ratio = conv.get("worst_ratio")
    at = f"{ratio:.2g}" if isinstance(ratio, int | float) else "an unknown multiple"
    if conv.get("within"):
        return (f"within tolerance: every index (the worst, {label}, at {at} of its "
                "tolerance)")  # fmt: skip
    out = [k for k, e in indices.items() if not e.get("within")]
    names = ", ".join(V.index(k).label for k in out)
    return (f"NOT within tolerance: {len(out)} of {len(indices)} indices differ from the "
            f"tightened run by more than their tolerance ({names}; the worst, {label}, at "
            f"{at} x its tolerance): this run's numerics are too coarse for them, tighten "
            f"{_advice(conv)}")  # fmt: skip


def _advice(conv: dict[str, Any]) -> str:
    """What to tighten, by name: under error control the tolerance or the shortest step
    (the check tightened both, so either may be what the run lacks)."""
    if conv.get("stepping") != "error":
        return _tightened_fields(conv)
    if "changed" in conv and "simulation.dt_s" not in conv["changed"]:
        return "simulation.tolerance"  # a check from before dt_s was divided too
    text = (
        "simulation.tolerance or the shortest step (simulation.dt_s, whose tenth it is, "
        "or simulation.min_step_s when set)"
    )
    if "simulation.error_estimate" in (conv.get("changed") or {}):
        text += (", or drop the extrapolation (simulation.error_estimate: doubling; "
                 "Richardson's error floor does not shrink with the tolerance)")  # fmt: skip
    return text


def format_check(conv: dict[str, Any], title: str = "convergence check") -> str:
    """The check as the run summary prints it: a heading (``title``: ...), one line per
    index (value, the tightened run's, the relative difference, the tolerance, within or
    not) and the verdict."""
    cpu = conv.get("cpu_s")
    cost = f", {cpu:.1f} s CPU" if isinstance(cpu, int | float) else ""
    lines = [f"{title}: the run again at {settings_text(conv)} (stepping "
             f"{conv.get('stepping')}{cost})"]  # fmt: skip
    rows = []
    for key, e in (conv.get("indices") or {}).items():
        ix = V.index(key)
        d = e.get("relative_difference")
        unit, (run, tight) = ix.row([e.get("value"), e.get("tightened")])
        rows.append((ix.label + (f" {ix.symbol}" if ix.symbol else ""), run, tight, unit,
                     f"{100 * d:+.3f} %" if d is not None else "-",
                     f"{100 * e['tolerance']:g} %",
                     "ok" if e.get("within") else "NOT within"))  # fmt: skip
    if rows:
        head = ("index", "run", "tightened", "unit", "difference", "tolerance", "")
        w = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
        for r in [head, tuple("-" * n for n in w[:-1]) + ("",), *rows]:
            cells = [f"{r[0]:<{w[0]}}", f"{r[1]:>{w[1]}}", f"{r[2]:>{w[2]}}", f"{r[3]:<{w[3]}}",
                     f"{r[4]:>{w[4]}}", f"{r[5]:>{w[5]}}", r[6]]  # fmt: skip
            lines.append("  " + "  ".join(cells).rstrip())
    lines.append("  " + verdict(conv))
    return "\n".join(lines)
