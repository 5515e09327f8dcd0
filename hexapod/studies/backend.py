"""The run backend every study shares (``sweep``, ``compare``, ``study``, ``bench``,
``optimize``): jobs in, result rows out, in the order they finish.

A job is a dict with at least ``index`` and ``key`` (and, for :func:`execute`, the
``scenario`` tree); a row is the dict the job function returns, with ``attempts`` added.

- :class:`LocalBackend`: a pool of spawned worker processes; a worker that dies costs only
  its job, which is retried once on a new worker, then recorded as ``died``.
- :class:`RayBackend`: the same jobs as Ray tasks, on a local Ray or a cluster.

:func:`execute` is the plain job: simulate one scenario (or run it into a folder, with every
output, when the job names one in ``keep``), with its convergence check when the scenario
asks for one (``simulation.check_convergence``), and return its flattened metrics; it never
raises.
"""

from __future__ import annotations

import math
import os
import re
import signal
import threading
import time
import traceback
from collections import deque
from pathlib import Path
from typing import Any

from hexapod.scenario import Scenario

# -- executing one run (in a worker process) ---------------------------------------------


def execute(job: dict[str, Any]) -> dict[str, Any]:
    """Run one job ({key, index, scenario, keep}) -> row dict; never raises."""
    from hexapod.runner import flatten

    t0 = time.perf_counter()
    row: dict[str, Any] = {"index": job["index"], "key": job["key"], "error": ""}
    try:
        scn = Scenario.model_validate(job["scenario"])
        if job.get("keep") and job.get("ship"):  # Ray: the folder comes back in the row
            outcome, row["files"] = run_shipped(scn, Path(job["keep"]).name)
            status, metrics, error = outcome.status, outcome.metrics, outcome.error or ""
        elif job.get("keep"):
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
            if status == "ok" and scn.simulation.check_convergence:
                from hexapod import convergence

                metrics["convergence"] = convergence.check(scn, metrics)
        row.update(status=status, error=error, metrics=flatten(metrics, convergence=True))
    except Exception as err:
        row.update(status="error", error=f"{type(err).__name__}: {err}",
                   traceback=traceback.format_exc(limit=5), metrics={})  # fmt: skip
    row["wall_s"] = time.perf_counter() - t0
    return row


def run_shipped(scn: Scenario, name: str):
    """Run ``scn`` with every output into a temporary folder of this machine (a Ray node
    need not share the caller's file system), read its files and remove the folder: the
    run's outcome and its files (relative name -> bytes), for the caller to :func:`land`."""
    import shutil
    import tempfile

    from hexapod.runner import run_to_dir

    scratch = Path(tempfile.mkdtemp(prefix="hexapod-run-"))
    try:
        outcome = run_to_dir(scn, scratch / name, record=True)
        files = {p.relative_to(outcome.out).as_posix(): p.read_bytes()
                 for p in sorted(outcome.out.rglob("*")) if p.is_file()}  # fmt: skip
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return outcome, files


def land(folder: Path, files: dict[str, bytes]) -> None:
    """Write the files of a run shipped back by :func:`run_shipped` into ``folder`` (an
    earlier attempt's folder replaced)."""
    import shutil

    if folder.exists():
        shutil.rmtree(folder)
    for name, data in files.items():
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts:
            raise ValueError(f"a shipped file's name leaves its folder: {name!r}")
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


# -- backends -----------------------------------------------------------------------------


def _on_term(signum, frame):
    raise KeyboardInterrupt


#: What a worker sends first, once it has started (imported the caller's ``__main__``).
READY = "ready"

#: Why workers die before they start, in the usual case.
_SPAWN_HINT = (
    "the worker processes exited while starting (exit code {code}), before taking a job. "
    "They are spawned: each imports the calling script, so a script that runs hexapod at "
    'its top level must do so under `if __name__ == "__main__":` (a script read from '
    "standard input cannot be imported: save it to a file). The workers' own error is "
    "printed above."
)


def _worker_main(conn, execute_fn):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop ...
    signal.signal(signal.SIGTERM, _on_term)  # ... with SIGTERM: a run in hand ends cleanly
    try:
        conn.send(READY)
        while True:
            job = conn.recv()
            if job is None:
                return
            conn.send(execute_fn(job))
    except (KeyboardInterrupt, EOFError, OSError):
        return


#: Seconds an interrupted worker has to end its run cleanly (the run stops at its next
#: sample slice and closes its files) before it is killed.
STOP_GRACE_S = 30.0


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
        self._started = False  # a worker has started (sent READY): a later death is a run's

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
        return {"proc": proc, "conn": parent, "job": None, "ready": False}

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

    @staticmethod
    def _interrupt(busy) -> None:
        for s in busy:
            try:
                os.kill(s["proc"].pid, signal.SIGTERM)
                s["conn"].send(None)  # read once the interrupted run has returned
            except (OSError, ProcessLookupError):
                pass
        deadline = time.monotonic() + STOP_GRACE_S
        for s in busy:
            s["proc"].join(max(0.0, deadline - time.monotonic()))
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
                    if row == READY:
                        s["ready"] = self._started = True
                        continue
                    if row is None and not s["ready"] and not self._started:
                        # no worker has ever started: every new one would die as well
                        s["proc"].join(1)
                        s["job"] = None  # (not a run in hand to interrupt)
                        raise BackendError(_SPAWN_HINT.format(code=s["proc"].exitcode))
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
            # workers stopped mid-job (an interruption): SIGTERM ends each run in hand as
            # an interrupted run with its outputs closed (hexapod.sim), then the worker
            # exits; one that does not within STOP_GRACE_S is killed. They are not reused.
            busy = [s for s in slots if s["job"]]
            self._interrupt(busy)
            if self._persistent:
                slots[:] = [s for s in slots if not s["job"]]
            else:
                self._stop([s for s in slots if not s["job"]])


def _call(fn, job):
    """A Ray task: ``fn(job)`` (fn is shipped by value, so tests can pass their own); the row
    records the Ray node that ran it (``node``, in results.jsonl only)."""
    import ray

    row = fn(job)
    row["node"] = ray.get_runtime_context().get_node_id()
    return row


class BackendError(RuntimeError):
    """A backend cannot start: Ray missing, a cluster that does not answer, local workers
    that die while starting (a script without its ``__main__`` guard)."""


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


def make_backend(name: str, workers: int | None, address: str | None, execute_fn=execute,
                 connect_timeout: float = RAY_CONNECT_TIMEOUT_S):  # fmt: skip
    if name == "local":
        if address:
            raise ValueError("--address is for the ray backend")
        return LocalBackend(workers, execute_fn)
    if name == "ray":
        return RayBackend(workers, address, execute_fn, connect_timeout=connect_timeout)
    raise ValueError(f"unknown backend {name!r}; allowed: local, ray")
