"""hexapod: the walking-robot model of Silva, Machado & Jesus (2006) on MuJoCo.

Blocks (the paper's Fig. 5): :mod:`hexapod.planner` (gaits, paths, inverse kinematics) ->
``hexapod_controllers`` (cascade PD + force loop, saturation) -> :mod:`hexapod.plant`
(MuJoCo model, soil contact) -> :mod:`hexapod.observers` (metrics, recordings).

Quick use::

    import hexapod
    scenario = hexapod.load_scenario("scenarios/paper_passive_ankle.yaml")
    result = hexapod.simulate(scenario)
    print(result.metrics["energy_per_distance_J_m"])

Heavy modules (MuJoCo, numba kernels) are imported on first use, so ``import hexapod``
and the command line start quickly.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
from pathlib import Path

__version__ = "0.1.0"


def _kernel_digest() -> str:
    """A digest of the compiled code's sources (16 hex digits).

    numba invalidates a cached function only when its own file changes, not when a kernel
    it calls (in another module) does; keying the caches by every kernel source makes a
    stale compiled kernel impossible. The sources: every file of the package and of
    ``hexapod_controllers`` that holds compiled code, and the vocabulary, whose column
    layout the kernel's offsets are compiled from.
    """
    here = Path(__file__).resolve().parent
    sources = sorted(here.rglob("*.py"))
    spec = importlib.util.find_spec("hexapod_controllers")  # located, not imported
    if spec is not None and spec.origin:
        sources += sorted(Path(spec.origin).resolve().parent.glob("*.py"))
    digest = hashlib.sha256()
    for src in sources:
        text = src.read_bytes()
        if b"njit" in text or b"intrinsic" in text or src.name == "vocabulary.py":
            digest.update(text)
    return digest.hexdigest()[:16]


def _numba_cache_dir() -> str:
    """The compiled code's cache folder, keyed by :func:`_kernel_digest`: beside the package
    when writable, else under ``$XDG_CACHE_HOME/hexapod`` (``~/.cache/hexapod``)."""
    here = Path(__file__).resolve().parent
    base = here / "__pycache__"
    if not os.access(here, os.W_OK):
        xdg = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        base = Path(xdg) / "hexapod"
    return str(base / f"numba-{_kernel_digest()}")


os.environ.setdefault("NUMBA_CACHE_DIR", _numba_cache_dir())
__all__ = ["BackendError", "Comparison", "FolderTaken", "LocalBackend", "RayBackend", "Scenario",
           "ScenarioError", "SimResult", "compare", "load_optimization", "load_scenario",
           "load_sweep", "run_optimization", "run_sweep", "simulate"]  # fmt: skip


def __getattr__(name):
    if name in ("Scenario", "ScenarioError", "load_scenario"):
        from hexapod import scenario

        return getattr(scenario, name)
    if name in ("compare", "Comparison"):
        from hexapod.studies import compare

        return getattr(compare, name)
    if name in ("simulate", "SimResult", "Simulation", "SimulationDiverged"):
        from hexapod import sim

        return getattr(sim, name)
    if name in ("load_sweep", "run_sweep"):
        from hexapod.studies import sweep

        return getattr(sweep, name)
    if name == "FolderTaken":
        from hexapod.runner import FolderTaken

        return FolderTaken
    if name in ("LocalBackend", "RayBackend", "make_backend", "BackendError"):
        from hexapod.studies import backend

        return getattr(backend, name)
    if name in ("load_optimization", "run_optimization"):
        from hexapod.studies import optimize

        return getattr(optimize, name)
    raise AttributeError(f"module 'hexapod' has no attribute {name!r}")
