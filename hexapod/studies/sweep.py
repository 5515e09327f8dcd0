"""Parameter sweeps: a sweep file -> runs -> results table, locally or on a Ray cluster.

A sweep YAML names a base scenario and the values to vary by dotted path (list elements
as ``control.kp[0]``)::

    name: passive_ankle_k3_b3
    base: ../scenarios/paper_passive_ankle.yaml   # relative to this file; default: the paper
    set:                                          # fixed changes to the base
      simulation.duration_s: 4
    grid:                                         # every combination (cartesian product)
      ankle.stiffness_Nm_rad: [0, 0.1, 1, 1000]
      ankle.damping_Nms_rad: {geomspace: [0.5, 10, 3]}
    zip:                                          # varied together (equal lengths)
      locomotion.speed_m_s: [0.5, 1.0]
      locomotion.step_length_m: [0.5, 1.0]
    random:                                       # draws with a seed
      samples: 8
      seed: 0
      parameters:
        control.kp[0]: {uniform: [6000, 10000]}
    check_convergence: 0.1                        # the convergence check of 10 % of the runs

Value specs: a list; ``{linspace: [start, stop, num]}``; ``{geomspace: [start, stop, num]}``
(log-spaced); for ``random``: ``{uniform: [lo, hi]}``, ``{loguniform: [lo, hi]}``,
``{choice: [...]}``. The runs are grid x zip x random samples (each section optional).

``check_convergence`` (a fraction in [0, 1], default 0): that fraction of the runs that can
be simulated, rounded up, is chosen with a generator seeded by ``random.seed`` (0 without a
random section) and run with ``simulation.check_convergence`` on (:mod:`hexapod.convergence`:
each is run again with tighter numerics); the tables get ``convergence.within`` and
``convergence.worst_ratio`` for them. The flag is part of a checked run's scenario, so of its
key: a resumed sweep with another fraction computes the runs newly checked or unchecked.

Each run is keyed by a hash of its fully resolved scenario: results already in the output
folder's ``results.jsonl`` (appended as runs finish) are not computed again, so running the
same command after an interruption resumes. ``results.csv`` and ``results.parquet`` (one row
per run: index, key, the varied values, status, error, attempts, wall time, every metric)
and the plots are written at the end, and after an interruption from the rows so far.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hexapod import vocabulary as V
from hexapod.observers.figures import axis_scale, legend_outside, pyplot, save_figure, wrap_label
from hexapod.observers.figures import styled as _styled
from hexapod.safeyaml import DuplicateKeyError, YamlLimitError, read_yaml_file
from hexapod.scenario import (
    NAME_MAX,
    NAME_RULE,
    NOT_ECHOED,
    SCENARIO_SUFFIXES,
    Scenario,
    ScenarioError,
    field_info,
    field_label,
    format_problems,
    load_scenario,
    name_problem,
    no_field_message,
    plan_problems,
    scenario_from_dict,
    slug,
    unknown_key_message,
)
from hexapod.scenario import get_path as _get_path
from hexapod.scenario import set_path as _set_path

#: Row fields before the varied values and the metrics.
RUN_FIELDS = ("index", "key", "status", "error", "attempts", "wall_s")
RUN_FIELD_UNITS = {
    "index": ("", "the run's index in the sweep"),
    "key": ("", "the hash of the run's resolved scenario"),
    "status": ("", "ok, diverged, failed, ..."),
    "attempts": ("", "attempts made (a lost worker is retried)"),
    "wall_s": ("s", "wall time of the run"),
}
_SECTIONS = {"name", "base", "set", "grid", "zip", "random", "description", "check_convergence"}
#: The stream of the generator that picks the checked runs (apart from the random draws, so
#: a fraction does not move them).
CHECK_STREAM = 0x636865636B
#: At most this many runs in one sweep (checked before any run is expanded).
MAX_RUNS = 100_000
#: A sweep's name, with "-<index>" appended, names its runs (at most NAME_MAX characters).
SWEEP_NAME_MAX = NAME_MAX - 7


class SweepError(ScenarioError):
    """A sweep file problem: ``problems`` = [(path, value, what is allowed)]."""

    def __init__(self, problems: list[tuple[str, Any, str]], source: str | None = None):
        super().__init__(problems, source)
        head = f"invalid sweep{f' {source}' if source else ''}:\n"
        self.args = (head + format_problems(problems),)


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its varied values and its resolved scenario; ``unreachable``:
    why its planned poses are out of the legs' reach ("" if they are not): such a run is
    recorded as "unreachable", not simulated."""

    index: int
    params: dict[str, Any]
    scenario: Scenario
    key: str
    unreachable: str = ""

    @property
    def checked(self) -> bool:
        """Whether the run gets the convergence check (``simulation.check_convergence``)."""
        return self.scenario.simulation.check_convergence


@dataclass
class Sweep:
    name: str
    base: Path | None
    fixed: dict[str, Any]
    grid: dict[str, list]
    zipped: dict[str, list]
    random: dict[str, Any] | None
    source: str = "(sweep)"
    runs: list[Run] = field(default_factory=list)
    check_fraction: float = 0.0  # check_convergence: the fraction of the runs checked

    @property
    def seed(self) -> int:
        """The sweep's seed: ``random.seed`` (0 without a random section)."""
        return int((self.random or {}).get("seed") or 0)

    @property
    def parameters(self) -> list[str]:
        rnd = list((self.random or {}).get("parameters", {}))
        return [*self.grid, *self.zipped, *rnd]


def _number(value, path, problems, integer=False):
    """A YAML value as a number: PyYAML 1.1 reads 1e-3 as a string."""
    try:
        if isinstance(value, bool):
            raise ValueError
        x = float(value)
        if not math.isfinite(x):
            raise ValueError
        if integer:
            if x != int(x):
                raise ValueError
            return int(x)
        return x
    except (TypeError, ValueError):
        kind = "a whole number" if integer else "a finite number"
        problems.append((path, value, f"must be {kind}"))
        return None


#: What ``check_convergence`` is, in a sweep (:func:`check_fraction`).
SWEEP_FRACTION = ("the fraction of the runs whose convergence is checked, a number in [0, 1] "
                  "(0.1: one run in ten, rounded up; 1: every run)")  # fmt: skip


def check_fraction(value, path, problems, what: str = SWEEP_FRACTION) -> float:
    """``check_convergence`` of a sweep or optimisation file (or its ``--check-convergence``):
    the fraction checked, a number in [0, 1]; a problem ``must be <what>`` (and 0)
    otherwise."""
    try:
        x = math.nan if isinstance(value, bool) else float(value)
    except (TypeError, ValueError):
        x = math.nan
    if not 0.0 <= x <= 1.0:  # NaN fails too
        problems.append((path, value, f"must be {what}"))
        return 0.0
    return x


def checked_positions(count: int, fraction: float, seed: int) -> set[int]:
    """Which of ``count`` runs are checked: ceil(fraction x count) of them, drawn without
    replacement by a generator seeded by ``seed`` (and :data:`CHECK_STREAM`)."""
    k = min(count, math.ceil(fraction * count - 1e-9)) if fraction > 0 else 0
    if k <= 0:
        return set()
    rng = np.random.default_rng([seed, CHECK_STREAM])
    return {int(i) for i in rng.choice(count, size=k, replace=False)}


def _axis_values(spec, path, problems, random_ok=False):
    """A value spec of the module docstring -> list of values (or a distribution)."""
    if isinstance(spec, list):
        if not spec:
            problems.append((path, spec, "an empty list varies nothing"))
        return list(spec)
    if isinstance(spec, dict) and len(spec) == 1:
        ((kind, args),) = spec.items()
        if kind in ("linspace", "geomspace"):
            if not (isinstance(args, list) and len(args) == 3):
                problems.append((path, spec, f"{kind} takes [start, stop, num]"))
                return []
            a = _number(args[0], f"{path}.{kind}[0]", problems)
            b = _number(args[1], f"{path}.{kind}[1]", problems)
            n = _number(args[2], f"{path}.{kind}[2]", problems, integer=True)
            if None in (a, b, n):
                return []
            if not 1 <= n <= MAX_RUNS:
                problems.append((f"{path}.{kind}[2]", n, f"num must be in 1..{MAX_RUNS}"))
                return []
            if kind == "geomspace" and (a <= 0 or b <= 0):
                problems.append((path, spec, "geomspace needs start and stop > 0"))
                return []
            fn = np.linspace if kind == "linspace" else np.geomspace
            return [float(x) for x in fn(a, b, n)]
        if random_ok and kind in ("uniform", "loguniform"):
            if not (isinstance(args, list) and len(args) == 2):
                problems.append((path, spec, f"{kind} takes [low, high]"))
                return None
            lo = _number(args[0], f"{path}.{kind}[0]", problems)
            hi = _number(args[1], f"{path}.{kind}[1]", problems)
            if None in (lo, hi):
                return None
            if not lo < hi or (kind == "loguniform" and lo <= 0):
                problems.append((path, spec, f"{kind} needs low < high" +
                                 (" and low > 0" if kind == "loguniform" else "")))  # fmt: skip
                return None
            return (kind, lo, hi)
        if random_ok and kind == "choice":
            if not (isinstance(args, list) and args):
                problems.append((path, spec, "choice takes a non-empty list"))
                return None
            return ("choice", list(args))
    allowed = "a list, {linspace: [start, stop, num]} or {geomspace: [start, stop, num]}"
    if random_ok:
        allowed = "{uniform: [lo, hi]}, {loguniform: [lo, hi]} or {choice: [...]}"
    problems.append((path, spec, f"must be {allowed}"))
    return None if random_ok else []


def scenario_key(scenario: Scenario) -> str:
    """Hash of the resolved scenario (name aside): the same physics, the same key."""
    return tree_key(scenario.to_dict())


def tree_key(data: dict[str, Any]) -> str:
    """Hash of a scenario mapping, its name left out."""
    data = {k: v for k, v in data.items() if k != "name"}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_yaml(path: Path, error=None) -> Any:
    """A YAML file's content, read with the limits of :mod:`hexapod.safeyaml`; an unreadable,
    oversized or malformed file raises ``error`` (a SweepError class) naming the file."""
    error = error or SweepError
    try:
        return read_yaml_file(Path(path))
    except OSError as err:
        raise error([("file", str(path), f"cannot read: {err.strerror}")]) from None
    except DuplicateKeyError as err:
        raise error([(err.path, NOT_ECHOED, err.reason)], str(path)) from None
    except YamlLimitError as err:
        raise error([("file", str(path), str(err))]) from None


def load_sweep(path: str | Path, check_convergence: float | None = None) -> Sweep:
    """Read and expand a sweep file; every problem is reported at once (SweepError).
    ``check_convergence``: the fraction of runs checked, instead of the file's (the
    command's ``--check-convergence``)."""
    path = Path(path)
    data = read_yaml(path)
    name = slug(path.stem)[:SWEEP_NAME_MAX]
    return sweep_from_dict(data, path.parent, str(path), default_name=name,
                           check_convergence=check_convergence)  # fmt: skip


def sweep_from_dict(data, folder: Path = Path("."), source: str = "(sweep)",
                    default_name: str = "sweep",
                    check_convergence: float | None = None) -> Sweep:  # fmt: skip
    problems: list[tuple[str, Any, str]] = []
    if not isinstance(data, dict):
        raise SweepError([("(top level)", data, "a sweep file is a mapping")], source)
    if check_convergence is not None:
        fraction = check_fraction(check_convergence, "--check-convergence", problems)
    else:
        fraction = check_fraction(data.get("check_convergence", 0), "check_convergence",
                                  problems)  # fmt: skip
    for key in data:
        if key not in _SECTIONS:
            problems.append(
                (str(key), NOT_ECHOED, unknown_key_message(str(key), sorted(_SECTIONS)))
            )
    name = data.get("name", default_name)
    if isinstance(name, str):
        name = unicodedata.normalize("NFC", name)
    if problem := (name_problem(name, SWEEP_NAME_MAX) if isinstance(name, str)
                   else "must be a slug: " + NAME_RULE):  # fmt: skip
        problems.append(("name", name, problem + " (the runs are named <name>-<index>)"))
        name = default_name[:SWEEP_NAME_MAX]
    base = data.get("base")
    base_path = None
    if base is not None:
        if not isinstance(base, str) or Path(base).suffix.lower() not in SCENARIO_SUFFIXES:
            problems.append(("base", base, "must be the path of a scenario file (.yaml or .yml)"))
        else:
            base_path = folder / base
    fixed = data.get("set") or {}
    if not isinstance(fixed, dict):
        problems.append(("set", fixed, "must map dotted paths to values"))
        fixed = {}
    grid, zipped = {}, {}
    for section, target in (("grid", grid), ("zip", zipped)):
        spec = data.get(section) or {}
        if not isinstance(spec, dict):
            problems.append((section, spec, "must map dotted paths to value specs"))
            continue
        for p, s in spec.items():
            target[str(p)] = _axis_values(s, f"{section}.{p}", problems)
    if zipped:
        lengths = {p: len(v) for p, v in zipped.items()}
        if len(set(lengths.values())) > 1:
            problems.append(("zip", lengths, "zipped axes must have equal lengths"))
    rnd = data.get("random")
    random = None
    if rnd is not None:
        if not isinstance(rnd, dict) or not isinstance(rnd.get("parameters"), dict):
            problems.append(("random", rnd, "needs samples, seed and parameters"))
        else:
            samples = _number(rnd.get("samples"), "random.samples", problems, integer=True)
            seed = _number(rnd.get("seed", 0), "random.seed", problems, integer=True)
            if samples is not None and not 1 <= samples <= MAX_RUNS:
                problems.append(("random.samples", samples, f"must be in 1..{MAX_RUNS}"))
            if seed is not None and seed < 0:  # numpy's generators take seeds >= 0
                problems.append(("random.seed", seed, "must be a whole number >= 0"))
            dists = {str(p): _axis_values(s, f"random.parameters.{p}", problems, True)
                     for p, s in rnd["parameters"].items()}  # fmt: skip
            random = {"samples": samples, "seed": seed, "parameters": dists}
    seen = [*grid, *zipped, *((random or {}).get("parameters", {}))]
    dup = {p for p in seen if seen.count(p) > 1}
    if dup:
        problems.append(("parameters", sorted(dup), "a path may be varied in one section only"))
    if not seen:
        problems.append(("grid", None, "a sweep varies at least one parameter"))
    sweep = Sweep(name, base_path, dict(fixed), grid, zipped, random, source,
                  check_fraction=fraction)  # fmt: skip
    if not problems:
        count = math.prod(len(v) for v in grid.values())
        count *= len(next(iter(zipped.values()))) if zipped else 1
        count *= random["samples"] if random else 1
        if count > MAX_RUNS:
            sizes = {p: len(v) for p, v in {**grid, **zipped}.items()}
            if random:
                sizes["random.samples"] = random["samples"]
            problems.append(("grid", sizes, f"{count:.3g} runs: at most {MAX_RUNS} in a sweep"))
    if problems:
        raise SweepError(problems, source)
    sweep.runs = expand(sweep)
    return sweep


def _combinations(sweep: Sweep) -> list[dict[str, Any]]:
    grid = [dict(zip(sweep.grid, values, strict=True))
            for values in itertools.product(*sweep.grid.values())]  # fmt: skip
    if sweep.zipped:
        n = len(next(iter(sweep.zipped.values())))
        zipped = [{p: v[i] for p, v in sweep.zipped.items()} for i in range(n)]
    else:
        zipped = [{}]
    draws = [{}]
    if sweep.random:
        rng = np.random.default_rng(sweep.random["seed"])
        draws = []
        for _ in range(sweep.random["samples"]):
            d = {}
            for p, dist in sweep.random["parameters"].items():
                if dist[0] == "uniform":
                    d[p] = float(rng.uniform(dist[1], dist[2]))
                elif dist[0] == "loguniform":
                    d[p] = float(math.exp(rng.uniform(math.log(dist[1]), math.log(dist[2]))))
                else:
                    d[p] = dist[1][int(rng.integers(len(dist[1])))]
            draws.append(d)
    return [{**g, **z, **r} for g in grid for z in zipped for r in draws]


def resolve_base(base: Path | None, fixed: dict[str, Any],
                 source: str) -> tuple[dict[str, Any], list[tuple[str, Any, str]]]:  # fmt: skip
    """The fully resolved base scenario (a file or the paper's default) with the ``set``
    changes applied, and the problems of those changes (``set.<path>``)."""
    try:
        scn = load_scenario(base) if base is not None else scenario_from_dict({}, [], "(default)")
        resolved = scn.to_dict()
    except ScenarioError as err:  # a mistake in the base file (or its bases): named
        named = zip(err.problems, err.sources, strict=True)
        raise SweepError([(f"base {src or base}: {p}", v, m) for (p, v, m), src in named],
                         source) from None  # fmt: skip
    problems = []
    for p, v in fixed.items():
        try:
            _set_path(resolved, str(p), v)
        except KeyError:
            problems.append((f"set.{p}", v, _no_field(str(p), resolved)))
    return resolved, problems


def expand(sweep: Sweep) -> list[Run]:
    """The sweep's runs, each validated as a scenario (all problems reported at once; a
    point whose plan is out of reach is a run marked ``unreachable``)."""
    base, problems = resolve_base(sweep.base, sweep.fixed, sweep.source)
    runs: list[Run] = []
    for index, params in enumerate(_combinations(sweep)):
        tree = json.loads(json.dumps(base))
        tree["name"] = f"{sweep.name}-{index:04d}"
        bad = False
        for p, v in params.items():
            try:
                _set_path(tree, p, v)
            except KeyError:
                problems.append((p, v, _no_field(p, base)))
                bad = True
        if bad:
            break
        try:
            scn = scenario_from_dict(tree, [], f"{sweep.source} run {index}")
        except ScenarioError as err:
            problems += [(f"run {index} {params}: {q}", val, msg) for q, val, msg in err.problems]
            continue
        # the values as the scenario took them (YAML 1.1 reads 9e3 as a string; the
        # tables need the number)
        tree = scn.to_dict()
        params = {p: _get_path(tree, p) for p in params}
        # a valid point the legs cannot reach is a result of the sweep, not a mistake in it
        reach = "; ".join(f"{q}: {msg}" for q, _, msg in plan_problems(scn))
        runs.append(Run(index, params, scn, scenario_key(scn), reach))
    if not problems and sweep.check_fraction:
        runs = _with_checks(runs, sweep, problems)
    if problems:
        raise SweepError(problems[:20], sweep.source)
    return runs


def _with_checks(runs: list[Run], sweep: Sweep, problems: list) -> list[Run]:
    """The runs with ``simulation.check_convergence`` on for the checked fraction of those
    that can be simulated (:func:`checked_positions`)."""
    simulated = [i for i, r in enumerate(runs) if not r.unreachable]
    chosen = {simulated[p] for p in checked_positions(len(simulated), sweep.check_fraction,
                                                      sweep.seed)}  # fmt: skip
    out = []
    for i, r in enumerate(runs):
        if i in chosen and not r.checked:
            tree = r.scenario.to_dict()
            tree["simulation"]["check_convergence"] = True
            try:
                scn = scenario_from_dict(tree, [], f"{sweep.source} run {r.index}")
            except ScenarioError as err:
                problems += [(f"check_convergence: run {r.index} {r.params}: {q}", val, msg)
                             for q, val, msg in err.problems]  # fmt: skip
                continue
            r = Run(r.index, r.params, scn, scenario_key(scn), r.unreachable)
        out.append(r)
    return out


def _no_field(path: str, tree: dict) -> str:
    """'no such scenario field' with the nearest dotted path, a renamed key's new name, or a
    list's length (:func:`hexapod.scenario.no_field_message`)."""
    return no_field_message(path, tree)


# -- the sweep ----------------------------------------------------------------------------


#: The statuses of a run that is done: its indices, or its point out of reach (it would be
#: out of reach again: --retry-failed does not redo it).
DONE = ("ok", "unreachable")


@dataclass
class SweepResult:
    out: Path
    rows: list[dict[str, Any]]
    computed: int
    skipped: int
    interrupted: bool = False

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The runs that did not give their indices (a point out of reach is a result: it is
        in :attr:`unreachable`, not here)."""
        return [r for r in self.rows if r["status"] not in DONE]

    @property
    def unreachable(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] == "unreachable"]

    @property
    def checked(self) -> list[dict[str, Any]]:
        """The rows with a convergence check's verdict (``convergence.within``)."""
        return [r for r in self.rows if isinstance(r.get(V.CONVERGENCE_COLUMNS[0]), bool)]


class ResultLog:
    """An append-only JSON-lines log of finished runs, one row per line with its ``key``
    (the resolved scenario's hash); each row is flushed and fsynced as it is written, so
    a crash loses at most the run in flight. Shared by sweeps and optimisations."""

    def __init__(self, path: Path):
        self.path = Path(path)
        _drop_torn_tail(self.path)
        self._file = None

    def read(self) -> dict[str, dict[str, Any]]:
        return read_log(self.path)

    def append(self, row: dict[str, Any]) -> None:
        if self._file is None:
            self._file = self.path.open("a")
        self._file.write(json.dumps(row) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_log(path: Path) -> dict[str, dict[str, Any]]:
    """Rows of results.jsonl by key (the last line of a key wins); a torn last line from
    a hard kill, and any line that is not a result row (not JSON, not an object with a
    ``key`` and a ``status``), is ignored: that run is computed again."""
    rows: dict[str, dict[str, Any]] = {}
    if path.exists():
        for line in path.read_bytes().decode("utf-8", "replace").splitlines():
            try:
                row = json.loads(line)
            except (json.JSONDecodeError, RecursionError):
                continue
            if _is_result_row(row):
                rows[row["key"]] = row
    return rows


def _is_result_row(row: Any) -> bool:
    """A line of results.jsonl that is a result row (other JSON lines are ignored)."""
    return (isinstance(row, dict) and isinstance(row.get("key"), str)
            and isinstance(row.get("status"), str)
            and isinstance(row.get("metrics", {}), dict))  # fmt: skip


def _drop_torn_tail(path: Path) -> None:
    """Cut a partial last line (a process killed mid-write) so that appends start clean."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with path.open("r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def run_sweep(sweep: Sweep, out: Path, backend, keep_runs: bool = False,
              retry_failed: bool = False, progress: bool = True,
              overwrite: bool = False) -> SweepResult:  # fmt: skip
    """Run the sweep's missing runs on ``backend`` and write the tables and plots into
    ``out``: a folder of an earlier call resumes (its finished runs are read from
    ``results.jsonl``, not computed again) unless ``overwrite``, which computes every run
    afresh."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "results.jsonl"
    log = log_path.open("a")
    try:
        if overwrite:
            _lock(log)
            log.truncate(0)
        return _run_locked(sweep, out, backend, log, keep_runs, retry_failed, progress)
    finally:
        log.close()


class SweepBusy(ValueError):
    """Another sweep is writing into the same output folder."""


def _lock(log) -> None:
    """Hold results.jsonl exclusively for this sweep (released when the file is closed)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        return
    try:
        fcntl.flock(log.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise SweepBusy(f"another sweep is writing into {Path(log.name).parent}/ now: wait "
                        "for it to end, or choose another output folder (--out; out= of "
                        "run_sweep)") from None  # fmt: skip


def _run_locked(sweep, out, backend, log, keep_runs, retry_failed, progress) -> SweepResult:
    _lock(log)
    log_path = Path(log.name)
    (out / "sweep.json").write_text(json.dumps({
        "name": sweep.name, "source": sweep.source, "parameters": sweep.parameters,
        "runs": [{"index": r.index, "key": r.key, "params": r.params} for r in sweep.runs],
    }, indent=2) + "\n")  # fmt: skip
    result_log = ResultLog(log_path)  # appends through its own handle; `log` holds the lock
    done = result_log.read()
    todo = [
        r
        for r in sweep.runs
        if r.key not in done or (retry_failed and done[r.key]["status"] not in DONE)
    ]
    skipped = len(sweep.runs) - len(todo)
    ship = keep_runs and getattr(backend, "name", "") == "ray"  # kept folders come back
    jobs = [{"index": r.index, "key": r.key, "scenario": r.scenario.to_dict(),
             "keep": str(out / "runs" / f"{r.index:04d}-{r.key}") if keep_runs else None,
             "ship": ship} for r in todo if not r.unreachable]  # fmt: skip
    unreachable = [r for r in todo if r.unreachable]
    by_key = {r.key: r for r in sweep.runs}
    from hexapod.progress import Bar

    bar = Bar(len(jobs), "run", f"{sweep.name} ({backend.name})", progress)
    computed, failed, interrupted = 0, 0, False
    try:
        with result_log:
            for r in unreachable:  # recorded as they are, never simulated
                result_log.append({"index": r.index, "key": r.key, "status": "unreachable",
                                   "error": r.unreachable, "metrics": {}, "attempts": 0,
                                   "wall_s": 0.0, "params": r.params})  # fmt: skip
                computed += 1
            for row in backend.run(jobs):
                if row.get("files") is not None:  # (not into results.jsonl)
                    from hexapod.studies.backend import land

                    land(out / "runs" / f"{row['index']:04d}-{row['key']}", row.pop("files"))
                row["params"] = by_key[row["key"]].params
                result_log.append(row)
                computed += 1
                failed += row["status"] != "ok"
                bar.update(failed=failed)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    logged = read_log(log_path)
    rows = [_table_row(r, logged[r.key], sweep) for r in sweep.runs if r.key in logged]
    write_tables(rows, out, sweep)
    return SweepResult(out, rows, computed, skipped, interrupted)


def _table_row(run: Run, logged: dict[str, Any], sweep: Sweep) -> dict[str, Any]:
    attempts, wall = logged.get("attempts", 1), logged.get("wall_s", math.nan)
    row = {"index": run.index, "key": run.key, "status": logged["status"],
           "error": str(logged.get("error") or ""),
           "attempts": attempts if isinstance(attempts, int) else 1,
           "wall_s": float(wall) if _is_number(wall) else math.nan}  # fmt: skip
    for p in sweep.parameters:
        v = run.params[p]
        row[p] = json.dumps(v) if isinstance(v, list | dict) else v
    for k, v in (logged.get("metrics") or {}).items():
        if k not in V.MACHINE_DEPENDENT and (_is_number(v) or v is None):
            row[k] = v
        elif k in V.CONVERGENCE_COLUMNS and isinstance(v, bool):  # convergence.within
            row[k] = v
    return row


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def arrow_table(rows: list[dict[str, Any]], first: list[str]):
    """Rows (dicts) as a pyarrow table: the ``first`` columns, then every other key in the
    order met; a key a row lacks is null there."""
    import pyarrow as pa

    columns = list(first)
    for r in rows:
        columns += [k for k in r if k not in columns]
    data = {c: [r.get(c) for r in rows] for c in columns}
    fields, arrays = [], []
    for c, v in data.items():
        arr = pa.array(v, from_pandas=True)
        fields.append(pa.field(c, arr.type, metadata=column_metadata(c)))
        arrays.append(arr)
    units = {f.name: f.metadata[b"unit"].decode() for f in fields if f.metadata}
    # pandas restores "PANDAS_ATTRS" as DataFrame.attrs: df.attrs["units"][column]
    meta = {b"hexapod.units": json.dumps(units).encode(),
            b"PANDAS_ATTRS": json.dumps({"units": units}).encode()}  # fmt: skip
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))


def column_metadata(column: str) -> dict[bytes, bytes] | None:
    """A results column's unit and description (parquet field metadata): an index of the
    vocabulary, a scenario field (its dotted path) or a run field."""
    if V.known(column):
        ix = V.index(column)
        return {b"unit": ix.unit.encode(), b"description": f"{ix.label}: {ix.description}".encode()}
    if column in RUN_FIELD_UNITS:
        unit, desc = RUN_FIELD_UNITS[column]
        return {b"unit": unit.encode(), b"description": desc.encode()}
    desc, unit = field_info(column)
    if desc or unit:
        return {b"unit": unit.encode(), b"description": f"scenario field: {desc}".encode()}
    return None


def write_tables(rows: list[dict[str, Any]], out: Path, sweep: Sweep) -> None:
    """results.csv, results.parquet and the plots."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    table = arrow_table(rows, [*RUN_FIELDS, *sweep.parameters])
    pacsv.write_csv(table, out / "results.csv")
    pq.write_table(table, out / "results.parquet")
    ok = [r for r in rows if r["status"] == "ok"]
    if ok:
        plot_results(ok, out, sweep)


@_styled
def plot_results(rows: list[dict[str, Any]], out: Path, sweep: Sweep) -> list[Path]:
    """One PNG per varied parameter (each plotted metric against it, one line per value of a
    second grid axis), and a heatmap figure for a two-axis grid.

    A parameter's axis is logarithmic when its values span more than two decades (symlog,
    linear near 0, when they include 0: :func:`~hexapod.observers.figures.axis_scale`). The
    heatmap's cells are the grid's points, of equal width whatever the spacing, in the
    sweep file's order and labelled with their values."""
    plt = pyplot()
    written = []
    metrics = [(k, V.index(k)) for k in V.PLOTTED if any(k in r for r in rows)]
    numeric = [p for p in sweep.parameters
               if all(isinstance(r[p], int | float) for r in rows)]  # fmt: skip
    cols = 4
    nrows = math.ceil(len(metrics) / cols)
    for p in numeric:
        fig, axes = plt.subplots(
            nrows, cols, figsize=(3.2 * cols, 2.6 * nrows), squeeze=False, layout="constrained"
        )
        others = [q for q in sweep.grid if q != p and q in numeric]
        group = others[0] if len(sweep.grid) == 2 and p in sweep.grid and others else None
        values = sorted({r[group] for r in rows}) if group else [None]
        scale, scale_kw = axis_scale([r[p] for r in rows])
        for ax, (k, ix) in zip(axes.flat, metrics, strict=False):
            for g in values:
                sel = sorted((r for r in rows if group is None or r[group] == g),
                             key=lambda r: r[p])  # fmt: skip
                xs = [r[p] for r in sel]
                ys = [ix.shown(r.get(k, math.nan)) for r in sel]
                kind = "-o" if p in sweep.grid or p in sweep.zipped else "o"
                ax.plot(xs, ys, kind, ms=3, label=f"{group} = {g:g} {field_info(group)[1]}"
                        if group and ax is axes.flat[0] else None)  # fmt: skip
            ax.set_xlabel(wrap_label(field_label(p), 44), fontsize=7)
            ax.set_ylabel(ix.heading, fontsize=8)
            ax.set_xscale(scale, **scale_kw)
            ax.grid(alpha=0.3)
        if group:  # one key for every panel, below them
            legend_outside(fig, ncols=min(4, len(values)))
        for ax in list(axes.flat)[len(metrics) :]:
            ax.axis("off")
        fig.suptitle(f"{sweep.name}: indices against {p}")
        written.append(save_figure(fig, out / f"plot_{_safe(p)}.png"))
    if len(sweep.grid) == 2 and not sweep.zipped and not sweep.random:
        px, py = list(sweep.grid)
        xs, ys = sweep.grid[px], sweep.grid[py]
        fig, axes = plt.subplots(
            nrows, cols, figsize=(3.4 * cols, 2.8 * nrows), squeeze=False, layout="constrained"
        )
        lookup = {(_cell(r[px]), _cell(r[py])): r for r in rows}
        for ax, (k, ix) in zip(axes.flat, metrics, strict=False):
            z = np.full((len(ys), len(xs)), np.nan)
            for i, yv in enumerate(ys):
                for j, xv in enumerate(xs):
                    r = lookup.get((_cell(xv), _cell(yv)))
                    if r is not None:
                        z[i, j] = ix.shown(r.get(k, np.nan))
            im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
            _cell_ticks(ax.set_xticks, xs, fontsize=6, rotation=45)
            _cell_ticks(ax.set_yticks, ys, fontsize=6)
            ax.grid(False)  # grid lines would cut the cells
            # wrapped: a one-line label longer than the panel ran into the next panel
            ax.set_xlabel(wrap_label(field_label(px), 36), fontsize=7)
            ax.set_ylabel(wrap_label(field_label(py), 28), fontsize=7)
            ax.set_title(ix.heading, fontsize=8)
            fig.colorbar(im, ax=ax)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.axis("off")
        fig.suptitle(f"{sweep.name}: heatmaps (failed runs blank)")
        written.append(save_figure(fig, out / "heatmap.png"))
    return written


#: At most about this many labelled cells along a heatmap axis.
MAX_CELL_TICKS = 12


def _cell(value):
    """A grid value as a heatmap cell's key, the same for the sweep file's value and the
    table's: numbers by value (the file's 0 or '9e3' and a row's 0.0 or 9000.0), lists
    element by element (a table holds a list as its JSON text), other text as it is."""
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except ValueError:
            return value
    if _is_number(value):
        return float(value)
    if isinstance(value, list | tuple):
        return tuple(_cell(v) for v in value)
    return value if isinstance(value, str) else json.dumps(value)


def _cell_ticks(set_ticks, values: list, **kw) -> None:
    """Label the heatmap's cells (0, 1, ...) with their values: every cell, or every k-th
    one when there are more than :data:`MAX_CELL_TICKS`."""
    step = math.ceil(len(values) / MAX_CELL_TICKS)
    at = range(0, len(values), step)
    labels = [f"{v:g}" if _is_number(v) else str(v) for v in (values[i] for i in at)]
    set_ticks(list(at), labels, **kw)


def _safe(path: str) -> str:
    return re.sub(r"[^\w.-]+", "_", path)
