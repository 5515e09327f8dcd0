"""Optimisation of gaits and controllers: an optimisation file -> evolutionary search.

An optimisation YAML names a base scenario, decision variables by dotted path, an objective
and constraints on the indices of ``metrics.json`` (flattened as in sweep tables:
``torque_rms_Nm.hip``, ``duty_factor_measured.L3``), and the algorithm::

    name: min_energy_gait
    base: ../scenarios/paper_motor_ankle.yaml     # relative to this file; default: the paper
    set:                                          # fixed changes to the base
      simulation.duration_s: 2.0
    variables:
      locomotion.duty_factor: [0.5, 0.8]          # continuous, [low, high]
      locomotion.step_length_m: {bounds: [0.6, 1.2]}
      robot.legs: {bounds: [4, 8], integer: true} # whole numbers in [low, high]
      locomotion.gait: {choice: [wave, equal_phase_half_cycle]}
    objective: energy_per_distance_J_m            # or a weighted sum {index: weight, ...}
    constraints:
      - hip_error_rms_z_m <= 0.01
      - saturated_fraction.hip <= 0.01
    algorithm:
      method: differential_evolution
      seed: 0                                     # required: a rerun is the same search
      popsize: 5                                  # scipy's multiplier of the variable count
      maxiter: 20
    confirm:                                      # the best re-run at a fixed fine step
      dt_s: 2.5e-6                                # default: the scenario's simulation.dt_s
    check_convergence: 0.1                        # convergence check of 10 % of the points

The search is scipy's ``differential_evolution`` (Storn & Price; population-based, the
nearest well-kept relative of the genetic algorithms Silva, Machado et al. tuned this model
with), its population evaluated one generation at a time on the sweep backends (local
process pool or Ray, :mod:`hexapod.studies.sweep`). Constraints go to scipy as one
``NonlinearConstraint`` and are handled the way it does (Lampinen's feasibility rules: a
feasible point beats an infeasible one, infeasible points compare by violation), each
normalised by its limit. A plan out of reach is infeasible without being simulated; a run
that diverges, or whose indices are not finite, is infeasible too: recorded, never fatal.

Every evaluation is keyed by the hash of its fully resolved scenario and appended to
``evaluations.jsonl`` (the sweeps' resumable log), so a rerun with ``--resume`` replays the
seeded search from the log and computes only what it lacks. Outputs: ``best.yaml``,
``evaluations.parquet``, ``convergence.png``, ``variables.png`` (a panel per variable),
``report.md`` and ``optimization.json``; the best and the base scenario are re-run at a
fixed fine step and their indices printed next to the optimiser's.

The best point's convergence is always checked (:mod:`hexapod.convergence`: its scenario
run again at tighter numerics, one more evaluation with role "check", each index compared
with the search's); ``check_convergence`` (a fraction in [0, 1], default 0) also checks
that fraction of the search's points, each point in or out by a hash of the seed and its
scenario (so a rerun checks the same ones): they run with ``simulation.check_convergence``
on and the table gets their ``convergence.within`` and ``convergence.worst_ratio``. The
objective and constraints read the run's own indices, never the check's.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import re
import time
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from hexapod import vocabulary as V
from hexapod.observers.figures import styled as _styled
from hexapod.scenario import (
    NAME_MAX,
    NAME_RULE,
    NOT_ECHOED,
    SCENARIO_SUFFIXES,
    Scenario,
    field_label,
    format_problems,
    name_problem,
    plan_problems,
    slug,
    unknown_key_message,
)
from hexapod.scenario import _problems as scenario_problems
from hexapod.scenario import get_path as _get_path
from hexapod.studies.sweep import (
    ResultLog,
    SweepError,
    _no_field,
    _number,
    _set_path,
    arrow_table,
    check_fraction,
    read_log,
    read_yaml,
    resolve_base,
    scenario_key,
    tree_key,
)

_SECTIONS = {"name", "description", "base", "set", "variables", "objective", "constraints",
             "algorithm", "confirm", "check_convergence"}  # fmt: skip
#: Settings of scipy.optimize.differential_evolution an optimisation file may give.
DE_SETTINGS = {
    "popsize": ("int", 15, 1),
    "maxiter": ("int", 100, 0),
    "tol": ("float", 0.01, 0.0),
    "atol": ("float", 0.0, 0.0),
    "recombination": ("float", 0.7, 0.0),
    "mutation": ("mutation", (0.5, 1.0), None),
    "strategy": ("str", "best1bin", None),
    "init": ("str", "latinhypercube", None),
    "polish": ("bool", False, None),
}
STRATEGIES = ("best1bin", "best1exp", "rand1bin", "rand1exp", "rand2bin", "rand2exp",
              "randtobest1bin", "randtobest1exp", "currenttobest1bin", "currenttobest1exp",
              "best2exp", "best2bin")  # fmt: skip
INITS = ("latinhypercube", "sobol", "halton", "random")
#: The violation given to every constraint component of an evaluation that did not yield
#: finite indices (plan out of reach, diverged, worker died): worse than any run that ran.
FAILED_VIOLATION = 1e9
_CONSTRAINT = re.compile(r"^\s*(?P<index>[A-Za-z_][\w.]*)\s*(?P<op><=|>=)\s*(?P<limit>\S+)\s*$")
#: Table columns before the variables and the indices.
EVAL_FIELDS = ("index", "key", "status", "feasible", "objective", "violation", "error",
               "attempts", "wall_s")  # fmt: skip


class OptimizationError(SweepError):
    """An optimisation file problem: ``problems`` = [(path, value, what is allowed)]."""

    def __init__(self, problems: list[tuple[str, Any, str]], source: str | None = None):
        super().__init__(problems, source)
        self.args = (f"invalid optimisation{f' {source}' if source else ''}:\n"
                     + format_problems(problems),)  # fmt: skip


@dataclass(frozen=True)
class Variable:
    """A decision variable: ``float`` in [low, high], ``int`` (whole numbers in [low, high]),
    or ``choice`` (an index into ``choices``, searched as a whole number)."""

    path: str
    kind: str
    low: float
    high: float
    choices: tuple = ()

    @property
    def integer(self) -> bool:
        return self.kind != "float"

    def value(self, x: float) -> Any:
        if self.kind == "float":
            return float(x)
        i = int(np.clip(round(float(x)), self.low, self.high))
        return self.choices[i] if self.kind == "choice" else i

    def coordinate(self, value: Any) -> float | None:
        """The search coordinate of a scenario value (None: outside the search space)."""
        if self.kind == "choice":
            return float(self.choices.index(value)) if value in self.choices else None
        if not isinstance(value, int | float) or not self.low <= value <= self.high:
            return None
        if self.kind == "int" and value != int(value):
            return None
        return float(value)


@dataclass(frozen=True)
class Constraint:
    index: str
    op: str  # "<=" or ">="
    limit: float

    @property
    def text(self) -> str:
        return f"{self.index} {self.op} {self.limit:g}"

    def violation(self, value: float) -> float:
        """Normalised violation: <= 0 satisfied; > 0 by that fraction of |limit| (or of 1
        for a zero limit)."""
        if not math.isfinite(value):
            return FAILED_VIOLATION
        scale = abs(self.limit) or 1.0
        d = value - self.limit if self.op == "<=" else self.limit - value
        return d / scale


@dataclass
class Optimization:
    name: str
    source: str
    base: Path | None
    fixed: dict[str, Any]
    variables: list[Variable]
    objective: dict[str, float]
    constraints: list[Constraint]
    seed: int
    settings: dict[str, Any]
    confirm_dt_s: float | None  # None: no fine-step re-run
    base_tree: dict[str, Any] = field(default_factory=dict)
    metric_names: list[str] = field(default_factory=list)
    check_fraction: float = 0.0  # check_convergence: the fraction of the points checked

    @property
    def parameters(self) -> list[str]:
        return [v.path for v in self.variables]

    @property
    def bounds(self) -> list[tuple[float, float]]:
        return [(v.low, v.high) for v in self.variables]

    def params(self, x) -> dict[str, Any]:
        return {v.path: v.value(xi) for v, xi in zip(self.variables, x, strict=True)}

    def tree(self, params: dict[str, Any]) -> dict[str, Any]:
        tree = json.loads(json.dumps(self.base_tree))
        tree["name"] = self.name
        for p, v in params.items():
            _set_path(tree, p, v)
        return tree

    def base_params(self) -> dict[str, Any]:
        return {p: _get_path(self.base_tree, p) for p in self.parameters}

    def x0(self) -> list[float] | None:
        """The base scenario's values as a search point, if it lies in the search space."""
        xs = [v.coordinate(val) for v, val in zip(self.variables, self.base_params().values(),
                                                  strict=True)]  # fmt: skip
        return None if any(x is None for x in xs) else xs

    def objective_value(self, metrics: dict[str, float]) -> float:
        total = 0.0
        for k, w in self.objective.items():
            v = metrics.get(k, math.nan)
            total += w * v if w else 0.0
        return total if math.isfinite(total) else math.inf

    @property
    def objective_text(self) -> str:
        if len(self.objective) == 1 and next(iter(self.objective.values())) == 1.0:
            return next(iter(self.objective))
        return " + ".join(f"{w:g} * {k}" for k, w in self.objective.items())


def metric_names(legs: int = 6) -> list[str]:
    """The flattened index names of ``metrics.json`` (:func:`hexapod.vocabulary.flatten`:
    per-leg lists as ``name.L<leg>``), read from the metrics function itself on an empty
    accumulator (no simulation)."""
    from hexapod.observers.metrics import compute_metrics
    from hexapod.plant import kernel
    from hexapod.runner import flatten

    scn = Scenario.model_validate({"robot": {"legs": legs}})
    acc = np.zeros((legs, kernel.NACC))
    m = compute_metrics(scn, acc, steps=1, fine_steps=0, ticks=1, wall_s=1.0, window=(0, 1),
                        window_ticks=1, body_x=(0.0, 1.0))  # fmt: skip
    return [k for k in flatten(m) if k not in V.MACHINE_DEPENDENT]


# -- reading an optimisation file ---------------------------------------------------------


def load_optimization(path: str | Path, check_convergence: float | None = None) -> Optimization:
    """Read and check an optimisation file; every problem is reported at once.
    ``check_convergence``: the fraction of points checked, instead of the file's (the
    command's ``--check-convergence``)."""
    path = Path(path)
    data = read_yaml(path, OptimizationError)
    name = slug(path.stem)[: NAME_MAX - 5]
    return optimization_from_dict(data, path.parent, str(path), default_name=name,
                                  check_convergence=check_convergence)  # fmt: skip


def _variable(path: str, spec: Any, problems: list) -> Variable | None:
    where = f"variables.{path}"
    if isinstance(spec, dict) and set(spec) == {"choice"}:
        choices = spec["choice"]
        if not isinstance(choices, list) or len(choices) < 2:
            problems.append((where, spec, "choice takes a list of two or more values"))
            return None
        return Variable(path, "choice", 0, len(choices) - 1, tuple(choices))
    integer = False
    if isinstance(spec, dict):
        unknown = set(spec) - {"bounds", "integer"}
        if unknown or "bounds" not in spec:
            problems.append((where, spec, "must be [low, high], {bounds: [low, high], "
                             "integer: true|false} or {choice: [...]}"))  # fmt: skip
            return None
        integer = spec.get("integer", False)
        if not isinstance(integer, bool):
            problems.append((f"{where}.integer", integer, "must be true or false"))
            return None
        spec = spec["bounds"]
    if not (isinstance(spec, list) and len(spec) == 2):
        problems.append((where, spec, "bounds must be [low, high]"))
        return None
    lo = _number(spec[0], f"{where}[0]", problems, integer=integer)
    hi = _number(spec[1], f"{where}[1]", problems, integer=integer)
    if lo is None or hi is None:
        return None
    if not lo < hi:
        problems.append((where, spec, "needs low < high"))
        return None
    return Variable(path, "int" if integer else "float", lo, hi)


def optimization_from_dict(data, folder: Path = Path("."), source: str = "(optimisation)",
                           default_name: str = "optimization",
                           check_convergence: float | None = None) -> Optimization:  # fmt: skip
    problems: list[tuple[str, Any, str]] = []
    if not isinstance(data, dict):
        raise OptimizationError([("(top level)", data, "an optimisation file is a mapping")],
                                source)  # fmt: skip
    what = ("the fraction of the search's points whose convergence is checked, a number in "
            "[0, 1] (each point in or out by a hash of the seed and its scenario; 1: every "
            "point; the best point is checked whatever it is)")  # fmt: skip
    if check_convergence is not None:
        fraction = check_fraction(check_convergence, "--check-convergence", problems, what)
    else:
        fraction = check_fraction(data.get("check_convergence", 0), "check_convergence",
                                  problems, what)  # fmt: skip
    for key in data:
        if key not in _SECTIONS:
            problems.append((str(key), NOT_ECHOED,
                             unknown_key_message(str(key), sorted(_SECTIONS))))  # fmt: skip
    name = data.get("name", default_name)
    # the name names the output folder and the runs (<name>-best): a slug
    if isinstance(name, str):
        name = unicodedata.normalize("NFC", name)
    if problem := (name_problem(name, NAME_MAX - 5) if isinstance(name, str)
                   else "must be a slug: " + NAME_RULE):  # fmt: skip
        problems.append(("name", name, problem))
        name = default_name
    base = data.get("base")
    if base is not None and (not isinstance(base, str)
                             or Path(base).suffix.lower() not in SCENARIO_SUFFIXES):  # fmt: skip
        problems.append(("base", base, "must be the path of a scenario file (.yaml or .yml)"))
        base = None
    base_path = (folder / base) if base is not None else None
    fixed = data.get("set") or {}
    if not isinstance(fixed, dict):
        problems.append(("set", fixed, "must map dotted paths to values"))
        fixed = {}
    try:
        base_tree, set_problems = resolve_base(base_path, fixed, source)
    except SweepError as err:
        raise OptimizationError(err.problems, source) from None  # base problems: named
    problems += set_problems
    # variables
    variables: list[Variable] = []
    spec = data.get("variables")
    if not isinstance(spec, dict) or not spec:
        problems.append(("variables", spec, "must map one or more dotted paths to bounds"))
        spec = {}
    for p, s in spec.items():
        var = _variable(str(p), s, problems)
        if var is None:
            continue
        try:
            current = _get_path(base_tree, var.path)
        except (KeyError, IndexError, TypeError):
            problems.append((f"variables.{p}", s, _no_field(var.path, base_tree)))
            continue
        if var.kind != "choice" and not isinstance(current, int | float):
            problems.append((f"variables.{p}", s, f"the field holds {current!r}, not a "
                             "number: give {choice: [...]}"))  # fmt: skip
            continue
        variables.append(var)
    # every variable at its bounds (or choices) must make a valid scenario on its own
    for var in variables:
        points = var.choices if var.kind == "choice" else (var.value(var.low),
                                                           var.value(var.high))  # fmt: skip
        for value in points:
            tree = json.loads(json.dumps(base_tree))
            _set_path(tree, var.path, value)
            try:
                Scenario.model_validate(tree)
            except ValidationError as err:
                detail = "; ".join(f"{q}: {m}" for q, _, m in scenario_problems(err))
                problems.append((f"variables.{var.path}", value,
                                 f"not a valid scenario value: {detail}"))  # fmt: skip
    # objective and constraints, named by the indices of metrics.json
    legs = base_tree.get("robot", {}).get("legs", 6)
    names = metric_names(int(legs) if isinstance(legs, int) else 6)
    per_leg = re.compile(r"^(duty_factor_measured|touchdowns)\.\d+$")
    collapsed = list(dict.fromkeys(per_leg.sub(r"\1.<leg>", k) for k in names))

    def allowed(name: str) -> str:
        close = difflib.get_close_matches(name, names, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        return f"{hint}the indices of metrics.json: {', '.join(collapsed)}"

    objective: dict[str, float] = {}
    obj = data.get("objective")
    if isinstance(obj, str):
        obj = {obj: 1.0}
    if not isinstance(obj, dict) or not obj:
        problems.append(("objective", obj, "must be an index name or {index: weight, ...}"))
        obj = {}
    for k, w in obj.items():
        if k not in names:
            problems.append((f"objective.{k}", k, f"unknown index; {allowed(str(k))}"))
            continue
        weight = _number(w, f"objective.{k}", problems)
        if weight is not None:
            objective[str(k)] = weight
    constraints: list[Constraint] = []
    cons = data.get("constraints") or []
    if not isinstance(cons, list):
        problems.append(("constraints", cons, "must be a list like ['hip_error_rms_z_m <= 0.01']"))
        cons = []
    for i, text in enumerate(cons):
        m = _CONSTRAINT.match(text) if isinstance(text, str) else None
        if m is None:
            problems.append((f"constraints[{i}]", text, "must read 'INDEX <= LIMIT' or "
                             "'INDEX >= LIMIT'"))  # fmt: skip
            continue
        if m["index"] not in names:
            problems.append((f"constraints[{i}]", text, f"unknown index {m['index']!r}; "
                             f"{allowed(m['index'])}"))  # fmt: skip
            continue
        limit = _number(m["limit"], f"constraints[{i}]", problems)
        if limit is not None:
            constraints.append(Constraint(m["index"], m["op"], limit))
    # algorithm
    algo = data.get("algorithm")
    seed, settings = None, {}
    if not isinstance(algo, dict):
        problems.append(("algorithm", algo, "needs method: differential_evolution and a seed"))
        algo = {}
    for k in algo:
        if k not in {"method", "seed", *DE_SETTINGS}:
            problems.append((f"algorithm.{k}", algo[k], "unknown setting; allowed: "
                             f"{sorted({'method', 'seed', *DE_SETTINGS})}"))  # fmt: skip
    if algo.get("method", "differential_evolution") != "differential_evolution":
        problems.append(("algorithm.method", algo.get("method"),
                         "allowed: differential_evolution"))  # fmt: skip
    if "seed" not in algo:
        if isinstance(data.get("algorithm"), dict):
            problems.append(("algorithm.seed", None, "a seed is required (a rerun is then "
                             "the same search)"))  # fmt: skip
    else:
        seed = _number(algo["seed"], "algorithm.seed", problems, integer=True)
        if seed is not None and seed < 0:
            problems.append(("algorithm.seed", seed, "must be >= 0"))
    for k, (kind, default, low) in DE_SETTINGS.items():
        v = algo.get(k, default)
        where = f"algorithm.{k}"
        if kind in ("int", "float"):
            v = _number(v, where, problems, integer=kind == "int")
            if v is not None and v < low:
                problems.append((where, v, f"must be >= {low}"))
        elif kind == "mutation":
            if isinstance(v, list | tuple) and len(v) == 2:
                v = (_number(v[0], f"{where}[0]", problems), _number(v[1], f"{where}[1]",
                                                                     problems))  # fmt: skip
                if None not in v and not 0 <= v[0] <= v[1] < 2:
                    problems.append((where, list(v), "dithering needs 0 <= low <= high < 2"))
            else:
                v = _number(v, where, problems)
                if v is not None and not 0 <= v < 2:
                    problems.append((where, v, "must lie in [0, 2)"))
        elif kind == "bool":
            if not isinstance(v, bool):
                problems.append((where, v, "must be true or false"))
        elif kind == "str":
            options = STRATEGIES if k == "strategy" else INITS
            if v not in options:
                problems.append((where, v, f"allowed: {', '.join(options)}"))
        settings[k] = v
    if settings.get("recombination") is not None and settings["recombination"] > 1:
        problems.append(("algorithm.recombination", settings["recombination"],
                         "must lie in [0, 1]"))  # fmt: skip
    # the fine-step confirmation
    confirm = data.get("confirm", {})
    confirm_dt = None
    if confirm is False:
        pass
    elif confirm is None or isinstance(confirm, dict):
        confirm = confirm or {}
        unknown = set(confirm) - {"dt_s"}
        if unknown:
            problems.append(("confirm", confirm, "allowed: {dt_s: STEP} or false"))
        confirm_dt = _number(confirm.get("dt_s", base_tree["simulation"]["dt_s"]),
                             "confirm.dt_s", problems)  # fmt: skip
        if confirm_dt is not None and not 1e-8 <= confirm_dt <= 1e-3:
            problems.append(("confirm.dt_s", confirm_dt, "must lie in [1e-8, 1e-3] s"))
    else:
        problems.append(("confirm", confirm, "allowed: {dt_s: STEP} or false"))
    if problems:
        raise OptimizationError(problems, source)
    return Optimization(name, source, base_path, dict(fixed), variables, objective,
                        constraints, seed, settings, confirm_dt, base_tree, names,
                        fraction)  # fmt: skip


# -- evaluating points ----------------------------------------------------------------------


@dataclass
class Point:
    """A search point made a scenario: its key and, if it cannot run, why."""

    params: dict[str, Any]
    key: str
    scenario: Scenario | None
    status: str = ""  # "", or "invalid" / "unreachable": recorded without simulation
    error: str = ""


def make_point(opt: Optimization, params: dict[str, Any], tree: dict | None = None,
               search: bool = True) -> Point:  # fmt: skip
    """The point of ``params`` (its scenario ``tree``, default ``opt.tree(params)``); a
    ``search`` point in the checked fraction (:func:`checked`) runs with its convergence
    check (``simulation.check_convergence`` on, unless that would make it invalid)."""
    tree = tree if tree is not None else opt.tree(params)
    try:
        scn = Scenario.model_validate(tree)
    except ValidationError as err:  # a combination the scenario refuses
        detail = "; ".join(f"{q}: {m}" for q, _, m in scenario_problems(err))
        return Point(params, tree_key(tree), None, "invalid", detail)
    key = scenario_key(scn)
    problems = plan_problems(scn)
    if problems:
        return Point(params, key, scn, "unreachable", problems[0][2])
    if search and not scn.simulation.check_convergence and checked(opt, key):
        flagged = scn.to_dict()
        flagged["simulation"]["check_convergence"] = True
        try:
            scn = Scenario.model_validate(flagged)
            key = scenario_key(scn)
        except ValidationError:  # the check cannot run here (dt_s / 10 too short): unchecked
            pass
    return Point(params, key, scn)


def checked(opt: Optimization, key: str) -> bool:
    """Whether the search point of scenario ``key`` is in the checked fraction: a hash of the
    seed and the key, read as a number in [0, 1), below ``opt.check_fraction``."""
    if opt.check_fraction <= 0:
        return False
    digest = hashlib.sha256(f"{opt.seed}:{key}".encode()).hexdigest()
    return int(digest[:15], 16) / 16**15 < opt.check_fraction


class Evaluator:
    """Evaluates batches of points on a backend through the log; remembers every row."""

    def __init__(self, opt: Optimization, backend, log: ResultLog, bar=None):
        self.opt = opt
        self.backend = backend
        self.log = log
        self.rows = log.read()  # key -> row: the log of earlier runs
        self.order: list[str] = []  # keys in the order the search first asked for them
        self.asked: set[str] = set()
        self.roles: dict[str, str] = {}  # key -> what this run asked it for
        self.sources: dict[str, str] = {}  # key -> "computed" now, "log" or "refused"
        self._points: dict[bytes, Point] = {}
        self.computed = 0
        self.reused = 0
        self.bar = bar
        self.best = math.inf
        self._next = len(self.rows)
        self.infeasible = 0

    def _summary(self, row: dict[str, Any]) -> dict[str, Any]:
        """Objective, constraint components (normalised) and feasibility of a logged row."""
        ok = row["status"] == "ok"
        metrics = row.get("metrics", {})
        obj = self.opt.objective_value(metrics) if ok else math.inf
        if ok and math.isfinite(obj):
            comps = [c.violation(metrics.get(c.index, math.nan)) for c in self.opt.constraints]
        else:
            comps = [FAILED_VIOLATION] * len(self.opt.constraints)
        ran = 0.0 if ok and math.isfinite(obj) else FAILED_VIOLATION
        violation = sum(max(c, 0.0) for c in [ran, *comps])
        return {"objective": obj, "components": [ran, *comps],
                "feasible": violation == 0.0, "violation": violation}  # fmt: skip

    def evaluate(self, points: list[Point], role: str = "search") -> list[dict[str, Any]]:
        """Rows of ``points``: from memory or the log, else computed now (in one batch)."""
        todo = []
        for p in points:
            if p.key in self.asked:
                continue
            self.asked.add(p.key)
            self.order.append(p.key)
            self.roles[p.key] = role
            if p.key in self.rows:
                self.reused += 1
                self.sources[p.key] = "log"
                if role == "search":
                    self._progress(self.rows[p.key])
                continue
            index = self._next
            self._next += 1
            if p.status:  # refused without simulating
                row = {"index": index, "key": p.key, "status": p.status, "error": p.error,
                       "attempts": 0, "wall_s": 0.0, "metrics": {}}  # fmt: skip
                self.sources[p.key] = "refused"
                self._record(row, p, role)
                continue
            self.sources[p.key] = "computed"
            todo.append({"index": index, "key": p.key, "scenario": p.scenario.to_dict(),
                         "keep": None, "_point": p})  # fmt: skip
        by_key = {j["key"]: j.pop("_point") for j in todo}
        if todo:
            for row in self.backend.run(todo):
                self._record(row, by_key[row["key"]], role)
                self.computed += 1
        return [self.rows[p.key] for p in points]

    def _record(self, row: dict[str, Any], point: Point, role: str) -> None:
        row["params"] = point.params
        row["role"] = role
        self.log.append(row)
        self.rows[row["key"]] = row
        if role == "search":
            self._progress(row)

    def _progress(self, row: dict[str, Any]) -> None:
        s = self._summary(row)
        if s["feasible"]:
            self.best = min(self.best, s["objective"])
        self.infeasible += not s["feasible"]
        if self.bar is not None:
            self.bar.update(best=f"{self.best:.5g}", infeasible=self.infeasible)

    def columns(self, X: np.ndarray) -> list[dict[str, Any]]:
        """Rows of the search points ``X`` (N, S) (scipy's vectorized layout) or (N,)."""
        X = np.atleast_2d(np.asarray(X, dtype=float).T)  # (S, N)
        points = []
        for x in X:  # scipy asks for the constraints, then the objective, of the same points
            key = x.tobytes()
            if key not in self._points:
                self._points[key] = make_point(self.opt, self.opt.params(x))
            points.append(self._points[key])
        return [self._summary(r) for r in self.evaluate(points)]


# -- the search ---------------------------------------------------------------------------


@dataclass
class OptimizationResult:
    out: Path
    evaluations: list[dict[str, Any]]  # table rows, in the order the search asked for them
    best: dict[str, Any] | None
    base: dict[str, Any] | None
    confirm: dict[str, dict[str, Any]]  # "best"/"base" -> fine-step row
    computed: int
    reused: int
    generations: int
    message: str
    wall_s: float
    interrupted: bool = False
    check: dict[str, Any] | None = None  # the best point's convergence check
    counts: dict[str, int] = field(default_factory=dict)  # :func:`evaluation_counts`


def run_optimization(
    opt: Optimization, out: Path, backend, progress: bool = True, overwrite: bool = False
) -> OptimizationResult:
    """Run the search, confirm, write outputs into ``out``: a folder of an earlier call
    resumes (the evaluations of ``out/evaluations.jsonl`` are read, not computed again; the
    seeded search replays them) unless ``overwrite``, which computes every evaluation
    afresh."""
    from scipy.optimize import NonlinearConstraint, differential_evolution

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if overwrite:
        (out / "evaluations.jsonl").unlink(missing_ok=True)
    t0 = time.perf_counter()
    st = opt.settings
    n = len(opt.variables)
    from hexapod.progress import Bar

    budget = max(5, st["popsize"] * n) * (st["maxiter"] + 1)  # scipy: >= 5 members
    bar = Bar(budget, "eval", f"{opt.name} ({backend.name})", progress)
    log = ResultLog(out / "evaluations.jsonl")
    ev = Evaluator(opt, backend, log, bar)
    probed = []

    def objective(X):
        return np.array([s["objective"] for s in ev.columns(X)])

    def constraint(X):
        if np.ndim(X) == 1 and not probed:  # scipy's probe for the number of components
            probed.append(True)
            return np.zeros(1 + len(opt.constraints))
        probed.append(True)
        comps = np.array([s["components"] for s in ev.columns(X)]).T  # (M, S)
        return comps[:, 0] if np.ndim(X) == 1 else comps

    generations = [0]

    def callback(intermediate_result):
        generations[0] += 1

    x0 = opt.x0()
    message, interrupted = "", False
    try:
        with backend, log:
            try:
                res = differential_evolution(
                    objective, opt.bounds, rng=opt.seed, popsize=st["popsize"],
                    maxiter=st["maxiter"], tol=st["tol"], atol=st["atol"],
                    mutation=st["mutation"], recombination=st["recombination"],
                    strategy=st["strategy"], init=st["init"], polish=st["polish"],
                    integrality=[v.integer for v in opt.variables], x0=x0,
                    constraints=[NonlinearConstraint(constraint, -np.inf, 0.0)],
                    vectorized=True, updating="deferred", callback=callback,
                )  # fmt: skip
                message = str(res.message)
            except KeyboardInterrupt:
                interrupted = True
                message = "interrupted"
            if bar is not None:
                bar.close()
                bar = None
            confirm: dict[str, dict[str, Any]] = {}
            best = _best(ev)
            base_point = make_point(opt, opt.base_params())
            if not interrupted:
                ev.evaluate([base_point], role="base")
                if best is not None and opt.confirm_dt_s is not None:
                    pairs = [("best", best["params"])]
                    if ev.rows[base_point.key]["status"] == "ok":
                        pairs.append(("base", base_point.params))
                    fine = [make_point(opt, params, _fine_tree(opt, params), search=False)
                            for _, params in pairs]  # fmt: skip
                    try:
                        rows = ev.evaluate(fine, role="confirm")
                        confirm = {name: r for (name, _), r in zip(pairs, rows, strict=True)}
                    except KeyboardInterrupt:
                        interrupted = True
            check = None
            if best is not None and not interrupted:
                try:
                    check = check_best(opt, ev, best)
                except KeyboardInterrupt:
                    interrupted = True
    finally:
        if bar is not None:
            bar.close()
    rows = _table(opt, ev)
    base_row = ev.rows.get(base_point.key)
    base = _row(opt, ev, base_row) if base_row is not None else None
    result = OptimizationResult(out, rows, best, base, confirm, ev.computed, ev.reused,
                                generations[0], message, time.perf_counter() - t0,
                                interrupted, check, evaluation_counts(ev))  # fmt: skip
    write_outputs(opt, result)
    return result


def _fine_tree(opt: Optimization, params: dict[str, Any]) -> dict[str, Any]:
    tree = opt.tree(params)
    tree["simulation"]["dt_s"] = opt.confirm_dt_s
    tree["simulation"]["stepping"] = "fixed"
    tree["simulation"]["check_convergence"] = False
    # read by error control only (a fixed step refuses it); event_precision_s likewise
    tree["simulation"]["min_step_s"] = None
    tree["simulation"]["event_precision_s"] = None
    return tree


def check_best(opt: Optimization, ev: Evaluator, best: dict[str, Any]) -> dict[str, Any]:
    """The convergence check of the best point: its scenario run again with tighter numerics
    (:func:`hexapod.convergence.tightened`, one evaluation of role "check", logged and
    resumed like the others), each index of the search's row against it
    (:func:`hexapod.convergence.difference`). The dict of metrics.json's ``convergence``,
    with ``key``, the tightened run's key."""
    from hexapod import convergence

    scn = Scenario.model_validate(opt.tree(best["params"]))
    head: dict[str, Any] = {"factor": convergence.FACTOR, "stepping": scn.simulation.stepping}
    try:
        tight = convergence.tightened(scn)
    except ValueError as err:
        return {**head, **convergence.diverged(str(err), status="invalid")}
    head["changed"] = convergence.changes(scn, tight)
    point = make_point(opt, best["params"], tight.to_dict(), search=False)
    head["key"] = point.key
    row = ev.evaluate([point], role="check")[0]
    if row["status"] != "ok":
        return {**head, **convergence.diverged(row.get("error") or "", status=row["status"])}
    metrics = ev.rows[best["key"]].get("metrics", {})
    return {**head, "status": "ok", **convergence.difference(metrics, row["metrics"]),
            "steps": row["metrics"].get("steps")}  # fmt: skip


def _row(opt: Optimization, ev: Evaluator, logged: dict[str, Any]) -> dict[str, Any]:
    s = ev._summary(logged)
    row = {"index": logged["index"], "key": logged["key"], "status": logged["status"],
           "feasible": s["feasible"], "objective": s["objective"], "violation": s["violation"],
           "error": logged.get("error", ""), "attempts": logged.get("attempts", 1),
           "wall_s": logged.get("wall_s", math.nan)}  # fmt: skip
    for p in opt.parameters:
        row[p] = logged["params"][p]
    for k, v in logged.get("metrics", {}).items():
        if k not in V.MACHINE_DEPENDENT:
            row[k] = v
    row["params"] = logged["params"]
    return row


def _evaluated(ev: Evaluator) -> list[str]:
    """Keys of the search points and the base, in the order this run asked for them (an
    interruption leaves some without a row); the fine-step re-runs and the best point's
    convergence check left out."""
    return [k for k in ev.order if k in ev.rows and ev.roles[k] not in ("confirm", "check")]


def evaluation_counts(ev: Evaluator) -> dict[str, int]:
    """What the evaluations of this run were, in parts that add up: ``evaluations`` (the
    search's points and the base, the table's rows) = ``computed`` (simulated now) +
    ``from_log`` (read from evaluations.jsonl) + ``refused`` (not simulated: ``unreachable``
    plans and ``invalid`` scenarios); ``infeasible`` of them (the refused included:
    ``over_constraint``, simulated over a constraint, and ``failed``, simulated but diverged
    or failed); the re-runs outside the table, ``rechecks`` = ``fine_step`` (re-runs at the
    fixed fine step) + ``convergence_check`` (the best point's), of them
    ``rechecks_computed`` simulated now (the rest from the log)."""
    table = _evaluated(ev)
    counts = dict.fromkeys(("evaluations", "computed", "from_log", "refused", "unreachable",
                            "invalid", "infeasible", "over_constraint", "failed", "rechecks",
                            "fine_step", "convergence_check", "rechecks_computed"), 0)  # fmt: skip
    counts["evaluations"] = len(table)
    for key in table:
        row = ev.rows[key]
        if row["status"] in ("unreachable", "invalid"):  # (this run's or the log's)
            counts["refused"] += 1
            counts[row["status"]] += 1
        else:
            counts["computed" if ev.sources.get(key) == "computed" else "from_log"] += 1
        s = ev._summary(row)
        if not s["feasible"]:
            counts["infeasible"] += 1
            if row["status"] not in ("unreachable", "invalid"):
                counts["over_constraint" if row["status"] == "ok" else "failed"] += 1
    for key in ev.order:
        role = ev.roles[key]
        if key in ev.rows and role in ("confirm", "check"):
            counts["rechecks"] += 1
            counts["fine_step" if role == "confirm" else "convergence_check"] += 1
            counts["rechecks_computed"] += ev.sources.get(key) == "computed"
    return counts


def format_counts(res: OptimizationResult) -> str:
    """The evaluations of :func:`evaluation_counts` in words, parts that add up to the whole
    (the command's summary line and report.md)."""
    c = res.counts
    refused = [f"{c[k]} {k}" for k in ("unreachable", "invalid") if c[k]]
    text = (f"{c['evaluations']} evaluations = {c['computed']} computed now + {c['from_log']} "
            f"from the log + {c['refused']} refused before simulating"
            + (f" ({', '.join(refused)})" if refused else ""))  # fmt: skip
    simulated = c["infeasible"] - c["refused"]
    text += (f"; {c['infeasible']} infeasible ({c['refused']} refused, {simulated} simulated: "
             f"{c['over_constraint']} over a constraint, {c['failed']} failed)")  # fmt: skip
    if c["rechecks"]:
        runs = "re-run" if c["rechecks"] == 1 else "re-runs"
        text += (f"; besides, {c['rechecks']} {runs} ({c['fine_step']} at the fixed fine "
                 f"step, {c['convergence_check']} convergence check of the best point; "
                 f"{c['rechecks_computed']} computed now, "
                 f"{c['rechecks'] - c['rechecks_computed']} from the log)")  # fmt: skip
    return text


def _table(opt: Optimization, ev: Evaluator) -> list[dict[str, Any]]:
    """One row per distinct point, numbered in the order the search asked for it."""
    return [{**_row(opt, ev, ev.rows[key]), "index": i} for i, key in enumerate(_evaluated(ev))]


def _best(ev: Evaluator) -> dict[str, Any] | None:
    """The feasible search point of least objective (the first of equals)."""
    best = None
    for i, key in enumerate(_evaluated(ev)):
        s = ev._summary(ev.rows[key])
        if ev.roles[key] == "search" and s["feasible"]:
            if best is None or s["objective"] < best["objective"]:
                best = {**_row(ev.opt, ev, ev.rows[key]), "index": i}
    return best


# -- outputs ------------------------------------------------------------------------------


def write_outputs(opt: Optimization, res: OptimizationResult) -> None:
    import pyarrow.parquet as pq

    out = res.out
    table_rows = [{k: v for k, v in r.items() if k != "params"} for r in res.evaluations]
    for r in table_rows:
        for p in opt.parameters:
            if isinstance(r[p], list | dict):
                r[p] = json.dumps(r[p])
    if table_rows:
        pq.write_table(arrow_table(table_rows, [*EVAL_FIELDS, *opt.parameters]),
                       out / "evaluations.parquet")  # fmt: skip
    if res.best is not None:
        scn = Scenario.model_validate({**opt.tree(res.best["params"]), "name": f"{opt.name}-best"})
        (out / "best.yaml").write_text(
            f"# best feasible scenario of {opt.source}: {opt.objective_text} = "
            f"{res.best['objective']:.6g}\n" + scn.resolved().to_yaml()
        )  # fmt: skip
    figures = plot_optimization(opt, res) if res.evaluations else []
    summary = {
        "name": opt.name, "source": opt.source, "objective": opt.objective_text,
        "constraints": [c.text for c in opt.constraints], "variables": opt.parameters,
        "seed": opt.seed, "settings": {k: list(v) if isinstance(v, tuple) else v
                                       for k, v in opt.settings.items()},
        "evaluations": len(res.evaluations), "computed_now": res.computed,
        "from_log": res.reused, "counts": res.counts, "generations": res.generations,
        "message": res.message,
        "wall_s": res.wall_s, "interrupted": res.interrupted,
        "best": _brief(opt, res.best), "base": _brief(opt, res.base),
        "confirm": {k: _brief(opt, v) for k, v in res.confirm.items()},
        "check_convergence": opt.check_fraction, "check": res.check,
        "checked": _checked_counts(res),
    }  # fmt: skip
    (out / "optimization.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    (out / "report.md").write_text(render_report(opt, res, figures))


def _checked_counts(res: OptimizationResult) -> dict[str, int]:
    """How many search evaluations had their convergence checked (``check_convergence``),
    and how many of those were within tolerance."""
    within = [r.get(V.CONVERGENCE_COLUMNS[0]) for r in res.evaluations]
    return {"evaluations": sum(isinstance(w, bool) for w in within),
            "within": sum(w is True for w in within)}  # fmt: skip


def _brief(opt: Optimization, row: dict[str, Any] | None) -> dict[str, Any] | None:
    if row is None:
        return None
    metrics = row.get("metrics") or {k: row.get(k) for k in _indices(opt)}
    return {"key": row["key"], "status": row["status"], "params": row["params"],
            "objective": opt.objective_value(metrics) if row["status"] == "ok" else None,
            "indices": {k: metrics.get(k) for k in _indices(opt)}}  # fmt: skip


def _indices(opt: Optimization) -> list[str]:
    names = [*opt.objective]
    names += [c.index for c in opt.constraints if c.index not in names]
    return names


def binding(opt: Optimization, metrics: dict[str, float], rtol: float = 0.02) -> list[str]:
    """The constraints a point meets within ``rtol`` of their limit."""
    return [c.text for c in opt.constraints
            if abs(c.violation(metrics.get(c.index, math.nan))) <= rtol]  # fmt: skip


def _objective_axis(opt: Optimization) -> tuple[str, float]:
    """The objective's axis label and display scale: an index of the vocabulary alone is
    labelled and scaled as the reports show it, a weighted sum by its formula (SI)."""
    if len(opt.objective) == 1 and next(iter(opt.objective.values())) == 1.0:
        key = next(iter(opt.objective))
        if V.known(key):
            return V.index(key).heading, V.index(key).scale
    return f"{opt.objective_text} (SI units)", 1.0


@_styled
def plot_optimization(opt: Optimization, res: OptimizationResult) -> list[str]:
    """convergence.png and variables.png (+ .svg): the objective against the evaluation
    and against each variable (axes labelled with the field's name and unit)."""
    from hexapod.observers.figures import LIMIT_COLOR, pyplot, save_figure

    plt = pyplot()
    rows = res.evaluations
    feas = [r for r in rows if r["feasible"]]
    ran = [r for r in rows if not r["feasible"] and math.isfinite(r["objective"])]
    failed = [r for r in rows if not math.isfinite(r["objective"])]
    label, scale = _objective_axis(opt)

    def obj(rs):
        return [scale * r["objective"] for r in rs]

    def limits(ax):
        if feas:
            lo = scale * min(r["objective"] for r in feas)
            hi = scale * np.percentile([r["objective"] for r in feas + ran], 90)
            if hi > lo:
                ax.set_ylim(lo - 0.05 * (hi - lo), hi + 0.1 * (hi - lo))

    # convergence: best feasible objective against evaluations
    fig, ax = plt.subplots(figsize=(7.5, 4), layout="constrained")
    ax.plot([r["index"] for r in feas], obj(feas), ".", color="0.55", ms=4,
            label="feasible evaluation")  # fmt: skip
    if ran:
        ax.plot([r["index"] for r in ran], obj(ran), "x", color=LIMIT_COLOR, ms=4,
                label="violates a constraint")  # fmt: skip
    best, xs, ys = math.inf, [], []
    for r in rows:
        if r["feasible"] and r["objective"] < best:
            best = r["objective"]
        if math.isfinite(best):
            xs.append(r["index"])
            ys.append(scale * best)
    ax.step(xs, ys, where="post", color="#0072B2", lw=2, label="best feasible so far")
    if res.base is not None and res.base["feasible"]:
        ax.axhline(scale * res.base["objective"], color="k", ls="--", lw=1,
                   label="base scenario")  # fmt: skip
    limits(ax)
    ax.set_xlabel("evaluation (in the order run)")
    ax.set_ylabel(label)
    ax.set_title(f"{opt.name}: {len(rows)} evaluations, {len(failed)} not run or failed "
                 "(off the axes)")  # fmt: skip
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    save_figure(fig, res.out / "convergence.png")
    # one panel per variable: the objective against it
    n = len(opt.variables)
    cols = 2 if n == 4 else min(n, 3)
    nrows = math.ceil(n / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.4 * cols + 1.2, 3.2 * nrows + 0.9),
                             squeeze=False, sharey=True, layout="constrained")  # fmt: skip
    sc = None
    for ax, var in zip(axes.flat, opt.variables, strict=False):

        def coord(r, var=var):
            v = r["params"][var.path]
            return var.choices.index(v) if var.kind == "choice" else v

        if feas:
            sc = ax.scatter([coord(r) for r in feas], obj(feas), c=[r["index"] for r in feas],
                            cmap="viridis", s=10,
                            label="feasible (colour: evaluation)")  # fmt: skip
        if ran:
            ax.scatter([coord(r) for r in ran], obj(ran), marker="x", color=LIMIT_COLOR, s=12,
                       label="violates a constraint")  # fmt: skip
        if res.best is not None:
            ax.plot([coord(res.best)], [scale * res.best["objective"]], "*", color="#E69F00",
                    ms=14, mec="k", label="best")  # fmt: skip
        if res.base is not None and res.base["feasible"]:
            ax.plot([coord(res.base)], [scale * res.base["objective"]], "s", color="none",
                    mec="k", ms=8, label="base scenario")  # fmt: skip
        if var.kind == "choice":
            ax.set_xticks(range(len(var.choices)), [str(c) for c in var.choices], fontsize=7)
        ax.set_xlabel(field_label(var.path))
    for ax in axes[:, 0]:
        ax.set_ylabel(label)
    limits(axes.flat[0])
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    if sc is not None:
        fig.colorbar(sc, ax=axes.ravel().tolist(), label="evaluation", shrink=0.8)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels))
    fig.suptitle(f"{opt.name}: {label} against each variable")
    save_figure(fig, res.out / "variables.png")
    return ["convergence.png", "variables.png"]


def format_result(opt: Optimization, res: OptimizationResult) -> str:
    """The best point and its indices: the search's, the fixed fine step's, the base's."""
    best = res.best
    if best is None:
        return "no feasible point found"
    lines = [f"best {opt.objective_text} = {best['objective']:.6g} at "
             + ", ".join(f"{k}={_fmt(v)}" for k, v in best["params"].items())]  # fmt: skip
    fine = res.confirm.get("best", {}).get("metrics", {})
    fine_base = res.confirm.get("base", {}).get("metrics", {})
    base = res.base or {}
    names = _indices(opt)
    w = max(len(n) for n in [*names, "index"])
    step = f"fixed {opt.confirm_dt_s:g} s" if opt.confirm_dt_s else "fine step"
    lines.append(f"  {'index':<{w}}  {'best':>12}  {'best, ' + step:>22}  {'base':>12}  "
                 f"{'base, ' + step:>22}")  # fmt: skip
    for n in names:
        cells = [best.get(n), fine.get(n), base.get(n), fine_base.get(n)]
        txt = [f"{c:.6g}" if isinstance(c, float) else "-" for c in cells]
        lines.append(f"  {n:<{w}}  {txt[0]:>12}  {txt[1]:>22}  {txt[2]:>12}  {txt[3]:>22}")
    bind = binding(opt, best)
    lines.append("binding constraints: " + (", ".join(bind) if bind else "none"))
    if res.check is not None:
        from hexapod.convergence import format_check

        lines.append(format_check(res.check, "convergence check of the best point"))
    counts = _checked_counts(res)
    if counts["evaluations"]:
        lines.append(f"convergence checks of the search (check_convergence "
                     f"{opt.check_fraction:g}): {counts['evaluations']} evaluations, "
                     f"{counts['within']} within tolerance")  # fmt: skip
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.5g}"
    return "" if v is None else str(v)


def render_report(opt: Optimization, res: OptimizationResult, figures: list[str]) -> str:
    rows = res.evaluations
    logged = read_log(res.out / "evaluations.jsonl").values()
    sims = [r["wall_s"] for r in logged if r.get("attempts", 1) and math.isfinite(r["wall_s"])]
    counts: dict[str, int] = {}
    for r in rows:
        k = "feasible" if r["feasible"] else (r["status"] if r["status"] != "ok"
                                              else "over a constraint")  # fmt: skip
        counts[k] = counts.get(k, 0) + 1
    lines = [f"# Optimisation `{opt.name}`", "",
             f"From `{opt.source}`: minimise **{opt.objective_text}** over "
             f"{', '.join(f'`{p}`' for p in opt.parameters)}"
             + (f", subject to {', '.join(f'`{c.text}`' for c in opt.constraints)}"
                if opt.constraints else "") + ".", "",
             f"scipy `differential_evolution`, seed {opt.seed}, "
             + ", ".join(f"{k} {v}" for k, v in opt.settings.items()) + ".", "",
             f"{format_counts(res)} ({', '.join(f'{v} {k}' for k, v in counts.items())} in "
             f"all); {res.generations} generations; "
             f"{res.wall_s:.1f} s wall in this run. scipy: {res.message}", "",
             f"The log holds {len(sims)} simulations ({sum(sims):.0f} s of wall time in "
             "the workers, summed over all runs of this search).", ""]  # fmt: skip
    if res.interrupted:
        lines += ["**Interrupted**: run the same command with `--resume` to go on.", ""]
    best, base = res.best, res.base
    if best is None:
        lines += ["No feasible point was found.", ""]
    else:
        lines += ["## Best feasible point", "",
                  "| variable | bounds | base | best |", "|---|---|---|---|"]  # fmt: skip
        for v in opt.variables:
            bounds = (" / ".join(map(str, v.choices)) if v.kind == "choice"
                      else f"[{v.low:g}, {v.high:g}]")  # fmt: skip
            b = base["params"][v.path] if base else ""
            lines.append(f"| `{v.path}` | {bounds} | {_fmt(b)} | {_fmt(best['params'][v.path])} |")
        fine = res.confirm
        head = ["index", "base", "best"]
        if "base" in fine:
            head.append(f"base, fixed {opt.confirm_dt_s:g} s")
        if "best" in fine:
            head += [f"best, fixed {opt.confirm_dt_s:g} s", "best: fine vs search"]
        lines += ["", "Indices of the search (adaptive step) and of the re-runs at a fixed "
                  "fine step, which show whether a gain is a numerical artefact:", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]  # fmt: skip
        names = [*_indices(opt), "mean_forward_speed_m_s", "mean_abs_power_W"]
        for k in dict.fromkeys(names):
            cells = [f"`{k}`", _fmt(base.get(k)) if base else "", _fmt(best.get(k))]
            if "base" in fine:
                cells.append(_fmt(fine["base"].get("metrics", {}).get(k)))
            if "best" in fine:
                f = fine["best"].get("metrics", {}).get(k)
                cells.append(_fmt(f))
                b = best.get(k)
                if isinstance(f, float) and b:
                    cells.append(f"{(f / b - 1) * 100:+.2f} %")
                else:
                    cells.append("equal" if f == b else "")
            lines.append("| " + " | ".join(cells) + " |")
        if base is not None and base["feasible"]:
            saved = 1 - best["objective"] / base["objective"] if base["objective"] else math.nan
            lines += ["", f"Against the base scenario: {opt.objective_text} "
                      f"{base['objective']:.5g} -> {best['objective']:.5g} "
                      f"({saved * 100:.1f} % less)."]  # fmt: skip
            if "best" in fine and "base" in fine and fine["base"]["status"] == "ok":
                fb = opt.objective_value(fine["base"]["metrics"])
                fo = opt.objective_value(fine["best"]["metrics"])
                lines.append(f"At the fixed fine step: {fb:.5g} -> {fo:.5g} "
                             f"({(1 - fo / fb) * 100:.1f} % less).")  # fmt: skip
        elif base is not None:
            lines += ["", f"The base scenario is not feasible ({base['status']}"
                      f"{', violation ' + format(base['violation'], '.3g') if base['status'] == 'ok' else ''})."]  # noqa: E501  # fmt: skip
        edge = [
            v.path
            for v in opt.variables
            if v.kind != "choice"
            and min(abs(best["params"][v.path] - v.low), abs(best["params"][v.path] - v.high))
            <= 0.02 * (v.high - v.low)
        ]
        if edge:
            lines += [
                "",
                "At (within 2 % of) a bound of its range: "
                + ", ".join(f"`{e}`" for e in edge)
                + " (the range limits the search).",
            ]
        bind = binding(opt, best)
        lines += ["", "Binding constraints at the best point (within 2 % of their limit): "
                  + (", ".join(f"`{b}`" for b in bind) if bind else "none") + "."]  # fmt: skip
        if opt.constraints:
            margins = [f"`{c.text}`: {_fmt(best.get(c.index))} ("
                       + (f"{-c.violation(best.get(c.index, math.nan)) * 100:.0f} % of the "
                          "limit to spare)" if c.limit else "at the limit)")
                       for c in opt.constraints]  # fmt: skip
            lines += ["", "Margins: " + "; ".join(margins) + "."]
        lines.append("")
        if "best" in fine and fine["best"]["status"] == "ok":
            fm = fine["best"]["metrics"]
            broken = [c.text for c in opt.constraints if c.violation(fm.get(c.index, math.nan)) > 0]
            if broken:
                lines += [f"At the fixed fine step the best point violates: "
                          f"{', '.join(f'`{b}`' for b in broken)}.", ""]  # fmt: skip
        elif "best" in fine:
            lines += [f"The fine-step re-run of the best point: {fine['best']['status']} "
                      f"{fine['best'].get('error', '')}", ""]  # fmt: skip
    lines += _check_report(opt, res)
    for f in figures:
        lines += [f"![{f}]({f})", ""]
    lines += ["Files: `best.yaml` (the best scenario, fully resolved), `evaluations.parquet` "
              "(every evaluation: variables, indices, feasibility), `evaluations.jsonl` (the "
              "log a rerun with `--resume` reads), `optimization.json`.", ""]  # fmt: skip
    return "\n".join(lines)


def _check_report(opt: Optimization, res: OptimizationResult) -> list[str]:
    """report.md's convergence section: the best point's check, index by index, and the
    checks of the search's points (``check_convergence``)."""
    from hexapod.convergence import settings_text, verdict

    lines: list[str] = []
    check = res.check
    if check is not None:
        lines += ["## Convergence check of the best point", "",
                  f"The best point run again at {settings_text(check)} (stepping "
                  f"{check.get('stepping')}), each index against the search's run: "
                  f"{verdict(check)}.", ""]  # fmt: skip
        if check.get("indices"):
            lines += ["| index | search | tightened | difference | tolerance | within |",
                      "|---|---|---|---|---|---|"]  # fmt: skip
            for k, e in check["indices"].items():
                ix = V.index(k)
                d = e.get("relative_difference")
                unit, (run, tight) = ix.row([e.get("value"), e.get("tightened")])
                unit = f" {unit}" if unit else ""
                lines.append(f"| {ix.label} | {run}{unit} | {tight}{unit} | "
                             f"{'-' if d is None else format(100 * d, '+.3f') + ' %'} | "
                             f"{100 * e['tolerance']:g} % | "
                             f"{'yes' if e.get('within') else '**no**'} |")  # fmt: skip
            lines.append("")
    counts = _checked_counts(res)
    if opt.check_fraction or counts["evaluations"]:
        bad = [r for r in res.evaluations if r.get(V.CONVERGENCE_COLUMNS[0]) is False]
        lines += [f"Convergence checks of the search (`check_convergence: "
                  f"{opt.check_fraction:g}`): {counts['evaluations']} evaluations checked, "
                  f"{counts['within']} within tolerance"
                  + (": not within: " + ", ".join(f"evaluation {r['index']}" for r in bad)
                     if bad else "") + " (columns `convergence.within`, "
                  "`convergence.worst_ratio` of `evaluations.parquet`).", ""]  # fmt: skip
    return lines
