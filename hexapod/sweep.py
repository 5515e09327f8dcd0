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

Value specs: a list; ``{linspace: [start, stop, num]}``; ``{geomspace: [start, stop, num]}``
(log-spaced); for ``random``: ``{uniform: [lo, hi]}``, ``{loguniform: [lo, hi]}``,
``{choice: [...]}``. The runs are grid x zip x random samples (each section optional).

Each run is keyed by a hash of its fully resolved scenario: results already in the output
folder's ``results.jsonl`` (appended as runs finish) are not computed again, so running the
same command after an interruption resumes. ``results.csv`` and ``results.parquet`` (one row
per run: index, key, the varied values, status, error, attempts, wall time, every metric)
and the plots are written at the end, and after an interruption from the rows so far.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import os
import re
import signal
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hexapod.safeyaml import YamlLimitError, read_yaml_file
from hexapod.scenario import (
    NAME_MAX,
    NAME_PATTERN,
    NOT_ECHOED,
    SCENARIO_SUFFIXES,
    Scenario,
    ScenarioError,
    format_problems,
    read_scenario_tree,
    scenario_from_dict,
    slug,
    unknown_key_message,
)
from hexapod.scenario import set_path as _set_path

#: Row fields before the varied values and the metrics.
RUN_FIELDS = ("index", "key", "status", "error", "attempts", "wall_s")
#: Metrics plotted against each varied parameter.
PLOTTED = (
    ("energy_per_distance_J_m", "E_av [J/m]"),
    ("mean_abs_power_W", "mean power [W]"),
    ("hip_error_rms_x_m", "hip error RMS x [m]"),
    ("hip_error_rms_z_m", "hip error RMS z [m]"),
    ("torque_rms_Nm.hip", "hip torque RMS [Nm]"),
    ("torque_rms_Nm.knee", "knee torque RMS [Nm]"),
    ("torque_peak_Nm.hip", "hip torque peak [Nm]"),
    ("max_penetration_m", "max penetration [m]"),
)
#: Metrics that depend on the machine: not part of the comparison between backends.
MACHINE_DEPENDENT = {"wall_s", "real_time_factor", "us_per_step"}
_SECTIONS = {"name", "base", "set", "grid", "zip", "random", "description"}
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
    """One run of a sweep: its varied values and its resolved scenario."""

    index: int
    params: dict[str, Any]
    scenario: Scenario
    key: str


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
    except YamlLimitError as err:
        raise error([("file", str(path), str(err))]) from None


def load_sweep(path: str | Path) -> Sweep:
    """Read and expand a sweep file; every problem is reported at once (SweepError)."""
    path = Path(path)
    data = read_yaml(path)
    name = slug(path.stem)[:SWEEP_NAME_MAX]
    return sweep_from_dict(data, path.parent, str(path), default_name=name)


def sweep_from_dict(data, folder: Path = Path("."), source: str = "(sweep)",
                    default_name: str = "sweep") -> Sweep:  # fmt: skip
    problems: list[tuple[str, Any, str]] = []
    if not isinstance(data, dict):
        raise SweepError([("(top level)", data, "a sweep file is a mapping")], source)
    for key in data:
        if key not in _SECTIONS:
            problems.append(
                (str(key), NOT_ECHOED, unknown_key_message(str(key), sorted(_SECTIONS)))
            )
    name = data.get("name", default_name)
    if not (isinstance(name, str) and len(name) <= SWEEP_NAME_MAX
            and re.match(NAME_PATTERN, name)):  # fmt: skip
        problems.append(("name", name, "must be a slug: letters, digits, '_', '.', '-', "
                         f"starting with a letter or digit, at most {SWEEP_NAME_MAX} "
                         "characters (the runs are named <name>-<index>)"))  # fmt: skip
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
            dists = {str(p): _axis_values(s, f"random.parameters.{p}", problems, True)
                     for p, s in rnd["parameters"].items()}  # fmt: skip
            random = {"samples": samples, "seed": seed, "parameters": dists}
    seen = [*grid, *zipped, *((random or {}).get("parameters", {}))]
    dup = {p for p in seen if seen.count(p) > 1}
    if dup:
        problems.append(("parameters", sorted(dup), "a path may be varied in one section only"))
    if not seen:
        problems.append(("grid", None, "a sweep varies at least one parameter"))
    sweep = Sweep(name, base_path, dict(fixed), grid, zipped, random, source)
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
    tree = read_scenario_tree(base) if base is not None else {}
    if base is not None:
        tree.setdefault("name", base.stem)
    try:
        resolved = scenario_from_dict(tree, [], str(base or "(default)")).to_dict()
    except ScenarioError as err:
        raise SweepError(err.problems, source) from None
    problems = []
    for p, v in fixed.items():
        try:
            _set_path(resolved, str(p), v)
        except KeyError:
            problems.append((f"set.{p}", v, _no_field(str(p), resolved)))
    return resolved, problems


def expand(sweep: Sweep) -> list[Run]:
    """The sweep's runs, each validated as a scenario (all problems reported at once)."""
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
            scn = scenario_from_dict(tree, [], f"{sweep.source} run {index}", check_plan=True)
        except ScenarioError as err:
            problems += [(f"run {index} {params}: {q}", val, msg) for q, val, msg in err.problems]
            continue
        runs.append(Run(index, params, scn, scenario_key(scn)))
    if problems:
        raise SweepError(problems[:20], sweep.source)
    return runs


def _no_field(path: str, tree: dict) -> str:
    """'no such scenario field', with the nearest dotted path of the scenario (difflib)."""
    paths: list[str] = []

    def walk(node, prefix):
        for k, v in node.items():
            paths.append(prefix + k)
            if isinstance(v, dict):
                walk(v, f"{prefix}{k}.")

    walk(tree, "")
    msg = "no such scenario field (see `hexapod schema`)"
    near = difflib.get_close_matches(path, paths, n=1, cutoff=0.6)
    return msg + (f"; did you mean {near[0]!r}?" if near else "")


# -- executing one run (in a worker process) ---------------------------------------------


def execute(job: dict[str, Any]) -> dict[str, Any]:
    """Run one job ({key, index, scenario, keep}) -> row dict; never raises."""
    from hexapod.runner import flatten

    t0 = time.perf_counter()
    row: dict[str, Any] = {"index": job["index"], "key": job["key"], "error": ""}
    try:
        scn = Scenario.model_validate(job["scenario"])
        if job.get("keep"):
            import shutil

            from hexapod.runner import run_to_dir

            keep = Path(job["keep"])
            if keep.exists():  # this sweep's own folder of an earlier, failed attempt
                shutil.rmtree(keep)
            outcome = run_to_dir(scn, keep, record=True)
            status, metrics, error = outcome.status, outcome.metrics, outcome.error or ""
        else:
            from hexapod.sim import SimulationDiverged, simulate

            try:
                metrics, status, error = simulate(scn).metrics, "ok", ""
            except SimulationDiverged as err:
                metrics, status, error = {}, "diverged", str(err)
        row.update(status=status, error=error, metrics=flatten(metrics))
    except Exception as err:
        row.update(status="error", error=f"{type(err).__name__}: {err}",
                   traceback=traceback.format_exc(limit=5), metrics={})  # fmt: skip
    row["wall_s"] = time.perf_counter() - t0
    return row


# -- backends -----------------------------------------------------------------------------


def _worker_main(conn, execute_fn):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        conn.send(execute_fn(job))


class LocalBackend:
    """A pool of worker processes (spawned, long-lived). A worker that dies costs only the
    job it was running: that job is retried once on a new worker, then recorded as failed.

    Each :meth:`run` starts its own workers and stops them at its end; inside ``with
    backend:`` the workers live on between runs (an optimisation hands over one generation
    at a time)."""

    name = "local"

    def __init__(self, workers: int | None = None, execute_fn=execute, retries: int = 1):
        self.workers = workers or os.cpu_count() or 1
        self.execute_fn = execute_fn
        self.retries = retries
        self._slots: list[dict[str, Any]] = []
        self._persistent = False

    def __enter__(self):
        self._persistent = True
        return self

    def __exit__(self, *exc):
        self._persistent = False
        self._stop(self._slots)
        self._slots = []

    def _start(self) -> dict[str, Any]:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker_main, args=(child, self.execute_fn), daemon=True)
        proc.start()
        child.close()
        return {"proc": proc, "conn": parent, "job": None}

    @staticmethod
    def _stop(slots) -> None:
        for s in slots:
            try:
                s["conn"].send(None)
            except (OSError, BrokenPipeError):
                pass
        for s in slots:
            s["proc"].join(2)
            if s["proc"].is_alive():
                s["proc"].kill()
                s["proc"].join()

    def run(self, jobs):
        from multiprocessing.connection import wait

        queue = deque((job, 1) for job in jobs)
        slots = self._slots if self._persistent else []
        try:
            while len(slots) < min(self.workers, len(queue)):
                slots.append(self._start())
            while queue or any(s["job"] for s in slots):
                for s in slots:
                    if s["job"] is None and queue:
                        s["job"] = queue.popleft()
                        s["conn"].send(s["job"][0])
                busy = [s for s in slots if s["job"]]
                ready = wait([s["conn"] for s in busy] + [s["proc"].sentinel for s in busy])
                for i, s in enumerate(slots):
                    if not s["job"] or (s["conn"] not in ready and s["proc"].sentinel not in ready):
                        continue
                    job, attempt = s["job"]
                    try:
                        row = s["conn"].recv()
                    except (EOFError, OSError):
                        row = None
                    if row is not None:
                        row["attempts"] = attempt
                        s["job"] = None
                        yield row
                        continue
                    s["proc"].join(1)
                    code = s["proc"].exitcode
                    s["conn"].close()
                    slots[i] = self._start()
                    if attempt <= self.retries:
                        queue.appendleft((job, attempt + 1))
                    else:
                        yield {"index": job["index"], "key": job["key"], "status": "died",
                               "error": f"worker process died (exit code {code}) on each of "
                               f"{attempt} attempts", "attempts": attempt, "metrics": {},
                               "wall_s": math.nan}  # fmt: skip
        finally:
            if self._persistent:  # workers stopped mid-job (an interruption) are not reused
                busy = [s for s in slots if s["job"]]
                for s in busy:
                    s["proc"].kill()
                    s["proc"].join()
                slots[:] = [s for s in slots if not s["job"]]
            else:
                self._stop(slots)


def _call(fn, job):
    """A Ray task: ``fn(job)`` (fn is shipped by value, so tests can pass their own); the row
    records the Ray node that ran it (``node``, in results.jsonl only)."""
    import ray

    row = fn(job)
    row["node"] = ray.get_runtime_context().get_node_id()
    return row


class BackendError(RuntimeError):
    """A backend cannot start: Ray missing, a cluster that does not answer."""


#: Seconds to wait for a Ray cluster given by --address to answer (``--connect-timeout``).
RAY_CONNECT_TIMEOUT_S = 10.0


def _probe(address: str, timeout: float) -> None:
    """Fail fast (BackendError) when nothing answers at a Ray address ``[ray://]host:port``."""
    import socket

    m = re.match(r"^(?:ray://)?\[?(?P<host>[^\]/]+?)\]?(?::(?P<port>\d+))?/?$", address)
    if m is None:
        raise BackendError(f"--address {address!r}: must be 'auto', host:port or ray://host:port")
    default = 10001 if address.startswith("ray://") else 6379
    port = int(m["port"] or default)
    try:
        with socket.create_connection((m["host"], port), timeout=timeout):
            pass
    except OSError as err:
        reason = "no answer" if isinstance(err, TimeoutError) else (err.strerror or str(err))
        raise BackendError(
            f"cannot reach a Ray cluster at {address} ({reason} within {timeout:g} s): start "
            "one with `ray start --head` there, or check the address and --connect-timeout"
        ) from None


class _DropMessage:
    """A logging filter dropping the records whose message starts with ``prefix``."""

    def __init__(self, prefix: str):
        self.prefix = prefix

    def filter(self, record) -> bool:
        return not str(record.getMessage()).startswith(self.prefix)


class RayBackend:
    """The same jobs as Ray tasks: on an existing cluster (``address``: "auto" or a URL) or on
    a local Ray started here with ``workers`` CPUs and no dashboard. A task whose worker
    dies is retried once by Ray, then recorded as failed. A cluster that does not answer
    within ``connect_timeout`` seconds is a :class:`BackendError`."""

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None,
                 execute_fn=execute, retries: int = 1,
                 connect_timeout: float = RAY_CONNECT_TIMEOUT_S):  # fmt: skip
        try:
            import ray
        except ImportError:
            raise BackendError(
                "the ray backend needs Ray: pip install 'hexapod[ray]' (or pip install ray)"
            ) from None
        self.ray = ray
        self.workers = workers
        self.address = address
        self.execute_fn = execute_fn
        self.retries = retries
        self.connect_timeout = connect_timeout
        self._started = False

    def connect(self) -> None:
        """Join the cluster (or start a local Ray); BackendError with a reason if it fails."""
        ray = self.ray
        if ray.is_initialized():
            return
        kwargs: dict[str, Any] = {"log_to_driver": False, "configure_logging": False}
        if self.address:
            if self.address != "auto":
                _probe(self.address, self.connect_timeout)
            kwargs["address"] = self.address
        else:
            kwargs.update(num_cpus=self.workers or os.cpu_count() or 1,
                          include_dashboard=False)  # fmt: skip
        where = f"the Ray cluster at {self.address}" if self.address else "a local Ray"
        on_term = signal.getsignal(signal.SIGTERM)
        try:
            if self.address:
                self._init_within(kwargs, self.connect_timeout)
            else:
                ray.init(**kwargs)
        except (KeyboardInterrupt, BackendError):
            raise
        except Exception as err:
            first = (str(err).strip().splitlines() or [type(err).__name__])[0][:300]
            raise BackendError(f"cannot start {where}: {first}") from None
        finally:  # ray.init replaces the SIGTERM handler (exit 15): ours ends runs cleanly
            if threading.current_thread() is threading.main_thread() and on_term is not None:
                signal.signal(signal.SIGTERM, on_term)
        self._started = True

    def _init_within(self, kwargs: dict[str, Any], timeout: float) -> None:
        """``ray.init`` on a cluster, given up after ``timeout`` s (a port that answers but
        is no Ray, a cluster that hangs): Ray's own retries last about 20 s and cannot be
        interrupted, so it runs in a helper thread while this one waits (and sees signals)."""
        import logging

        box: dict[str, BaseException] = {}
        quiet = _DropMessage("SIGTERM handler is not set")  # ours stays in place

        def init():
            worker_log = logging.getLogger("ray._private.worker")
            worker_log.addFilter(quiet)
            try:
                self.ray.init(**kwargs)
            except BaseException as err:
                box["error"] = err
            finally:
                worker_log.removeFilter(quiet)

        thread = threading.Thread(target=init, name="ray-connect", daemon=True)
        thread.start()
        thread.join(timeout)
        if thread.is_alive():
            raise BackendError(
                f"the Ray cluster at {self.address} did not answer within {timeout:g} s: is it "
                "a Ray head (`ray start --head`) and its GCS port? (--connect-timeout)"
            )
        if "error" in box:
            raise box["error"]

    def close(self) -> None:
        if self._started:
            self.ray.shutdown()
            self._started = False

    def __enter__(self):
        self._held = self._init()
        return self

    def __exit__(self, *exc):
        if getattr(self, "_held", False):
            self.close()
        self._held = False

    def _init(self) -> bool:
        """Start or join Ray unless it is up already (:meth:`connect`); True if started
        here."""
        if self.ray.is_initialized():
            return False
        self.connect()
        return True

    def run(self, jobs):
        ray = self.ray
        started = self._init()
        try:
            task = ray.remote(num_cpus=1, max_retries=self.retries)(_call)
            pending = {task.remote(self.execute_fn, job): job for job in jobs}
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                ref = done[0]
                job = pending.pop(ref)
                try:
                    row = ray.get(ref)
                    row["attempts"] = row.get("attempts", 1)
                except (ray.exceptions.WorkerCrashedError, ray.exceptions.RayTaskError,
                        ray.exceptions.RaySystemError) as err:  # fmt: skip
                    row = {"index": job["index"], "key": job["key"], "status": "died",
                           "error": f"Ray task failed ({self.retries + 1} attempts): "
                           f"{type(err).__name__}: {str(err).strip().splitlines()[0][:300]}",
                           "attempts": self.retries + 1,
                           "metrics": {}, "wall_s": math.nan}  # fmt: skip
                yield row
        finally:
            if started:
                self.close()


# -- the sweep ----------------------------------------------------------------------------


@dataclass
class SweepResult:
    out: Path
    rows: list[dict[str, Any]]
    computed: int
    skipped: int
    interrupted: bool = False

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] != "ok"]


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
              retry_failed: bool = False, progress: bool = True) -> SweepResult:  # fmt: skip
    """Run the sweep's missing runs on ``backend`` and write the tables and plots."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "results.jsonl"
    log = log_path.open("a")
    try:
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
                        "for it to end, or choose another --out") from None  # fmt: skip


def _run_locked(sweep, out, backend, log, keep_runs, retry_failed, progress) -> SweepResult:
    _lock(log)
    log_path = Path(log.name)
    (out / "sweep.json").write_text(json.dumps({
        "name": sweep.name, "source": sweep.source, "parameters": sweep.parameters,
        "runs": [{"index": r.index, "key": r.key, "params": r.params} for r in sweep.runs],
    }, indent=2) + "\n")  # fmt: skip
    result_log = ResultLog(log_path)  # appends through its own handle; `log` holds the lock
    done = result_log.read()
    todo = [r for r in sweep.runs
            if r.key not in done or (retry_failed and done[r.key]["status"] != "ok")]  # fmt: skip
    skipped = len(sweep.runs) - len(todo)
    jobs = [{"index": r.index, "key": r.key, "scenario": r.scenario.to_dict(),
             "keep": str(out / "runs" / f"{r.index:04d}-{r.key}") if keep_runs else None}
            for r in todo]  # fmt: skip
    by_key = {r.key: r for r in sweep.runs}
    bar = None
    if progress and jobs:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), unit="run", desc=f"{sweep.name} ({backend.name})",
                   dynamic_ncols=True)  # fmt: skip
    computed, failed, interrupted = 0, 0, False
    try:
        with result_log:
            for row in backend.run(jobs):
                row["params"] = by_key[row["key"]].params
                result_log.append(row)
                computed += 1
                failed += row["status"] != "ok"
                if bar is not None:
                    bar.set_postfix(failed=failed)
                    bar.update()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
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
        if k not in MACHINE_DEPENDENT and (_is_number(v) or v is None):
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
    return pa.table({c: pa.array(v, from_pandas=True) for c, v in data.items()})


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


def plot_results(rows: list[dict[str, Any]], out: Path, sweep: Sweep) -> list[Path]:
    """One PNG per varied parameter (each plotted metric against it, one line per value of a
    second grid axis), and a heatmap figure for a two-axis grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    metrics = [(k, label) for k, label in PLOTTED if any(k in r for r in rows)]
    numeric = [p for p in sweep.parameters
               if all(isinstance(r[p], int | float) for r in rows)]  # fmt: skip
    cols = 4
    nrows = math.ceil(len(metrics) / cols)
    for p in numeric:
        fig, axes = plt.subplots(nrows, cols, figsize=(3.2 * cols, 2.6 * nrows), squeeze=False)
        others = [q for q in sweep.grid if q != p and q in numeric]
        group = others[0] if len(sweep.grid) == 2 and p in sweep.grid and others else None
        values = sorted({r[group] for r in rows}) if group else [None]
        positive = all(r[p] > 0 for r in rows)
        spread = max(r[p] for r in rows) / min(r[p] for r in rows) if positive else 0
        for ax, (k, label) in zip(axes.flat, metrics, strict=False):
            for g in values:
                sel = sorted((r for r in rows if group is None or r[group] == g),
                             key=lambda r: r[p])  # fmt: skip
                xs = [r[p] for r in sel]
                ys = [r.get(k, math.nan) for r in sel]
                kind = "-o" if p in sweep.grid or p in sweep.zipped else "o"
                ax.plot(xs, ys, kind, ms=3, label=f"{group} = {g:g}" if group else None)
            ax.set_xlabel(p)
            ax.set_ylabel(label)
            if spread > 100:
                ax.set_xscale("log")
            ax.grid(alpha=0.3)
        if group:
            axes.flat[0].legend(fontsize=7)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.axis("off")
        fig.suptitle(f"{sweep.name}: indices against {p}")
        fig.tight_layout()
        path = out / f"plot_{_safe(p)}.png"
        fig.savefig(path, dpi=70)
        plt.close(fig)
        written.append(path)
    if len(sweep.grid) == 2 and not sweep.zipped and not sweep.random:
        px, py = list(sweep.grid)
        xs, ys = sweep.grid[px], sweep.grid[py]
        fig, axes = plt.subplots(nrows, cols, figsize=(3.4 * cols, 2.8 * nrows), squeeze=False)
        lookup = {(json.dumps(r[px]), json.dumps(r[py])): r for r in rows}
        for ax, (k, label) in zip(axes.flat, metrics, strict=False):
            z = np.full((len(ys), len(xs)), np.nan)
            for i, yv in enumerate(ys):
                for j, xv in enumerate(xs):
                    r = lookup.get((json.dumps(xv), json.dumps(yv)))
                    if r is not None:
                        z[i, j] = r.get(k, np.nan)
            im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=6, rotation=45)
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=6)
            ax.set_xlabel(px, fontsize=7)
            ax.set_ylabel(py, fontsize=7)
            ax.set_title(label, fontsize=8)
            fig.colorbar(im, ax=ax)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.axis("off")
        fig.suptitle(f"{sweep.name}: heatmaps (failed runs blank)")
        fig.tight_layout()
        path = out / "heatmap.png"
        fig.savefig(path, dpi=70)
        plt.close(fig)
        written.append(path)
    return written


def _safe(path: str) -> str:
    return re.sub(r"[^\w.-]+", "_", path)


def make_backend(name: str, workers: int | None, address: str | None, execute_fn=execute,
                 connect_timeout: float = RAY_CONNECT_TIMEOUT_S):  # fmt: skip
    if name == "local":
        if address:
            raise ValueError("--address is for the ray backend")
        return LocalBackend(workers, execute_fn)
    if name == "ray":
        return RayBackend(workers, address, execute_fn, connect_timeout=connect_timeout)
    raise ValueError(f"unknown backend {name!r}; allowed: local, ray")
