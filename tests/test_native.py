"""The native object (hexapod.native): the numba dispatchers' results bit for bit, and a
default run with no numba in the process."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from hexapod import native
from hexapod.scenario import scenario_from_dict
from hexapod.sim import Simulation


def _run(tree: dict, use_native: bool, monkeypatch):
    monkeypatch.setenv("HEXAPOD_NATIVE", "1" if use_native else "0")
    sim = Simulation(scenario_from_dict(tree))
    par, loop_fn = sim._params_and_loop()
    is_native = getattr(loop_fn, "__self__", None) is not None
    assert is_native == use_native
    return sim.run()


@pytest.mark.parametrize(
    "tree",
    [
        {"simulation": {"duration_s": 0.6}},
        {"simulation": {"duration_s": 0.5}, "ankle": {"mode": "passive"}},
        {"simulation": {"duration_s": 0.5, "stepping": "rules"}, "robot": {"legs": 4}},
    ],
    ids=["default", "passive ankle", "four legs, step rules"],
)
def test_native_equals_numba_bit_for_bit(tree, monkeypatch):
    a = _run(tree, True, monkeypatch)
    b = _run(tree, False, monkeypatch)
    assert a.data.shape == b.data.shape and a.data.shape[0] > 0
    assert np.array_equal(a.data, b.data, equal_nan=True)
    for key in ("energy_per_distance_J_m", "steps", "max_penetration_m", "step_evaluations"):
        assert a.metrics[key] == b.metrics[key], key


def test_planner_native_equals_numba(monkeypatch):
    sim = Simulation(scenario_from_dict({"robot": {"legs": 8}}))
    times = np.linspace(0.0, 3.0, 301)
    monkeypatch.setenv("HEXAPOD_NATIVE", "1")
    a, a0 = sim.plan.over(times), sim.plan.at(0.37)
    monkeypatch.setenv("HEXAPOD_NATIVE", "0")
    b, b0 = sim.plan.over(times), sim.plan.at(0.37)
    assert a.shape == (301, 8, b.shape[2])
    assert np.array_equal(a, b) and np.array_equal(a0, b0)


def test_arguments_of_another_structure_are_refused():
    found = native.get()
    assert found is not None
    n = 6
    good = (np.zeros(n), np.zeros(n), np.zeros(11), np.zeros((n, 16)))
    with pytest.raises(native.NativeError, match="float64 array"):
        found.call("plan_legs", 0.0, np.zeros(n, dtype=np.int64), *good[1:])
    with pytest.raises(native.NativeError, match="C-contiguous"):
        found.call("plan_legs", 0.0, np.zeros(2 * n)[::2], *good[1:])
    with pytest.raises(native.NativeError, match="takes 5 arguments"):
        found.call("plan_legs", 0.0, *good[:3])


def test_the_object_records_what_it_needs():
    obj, meta_path = native.cache_paths()
    native.get()
    meta = json.loads(meta_path.read_text())
    assert obj.is_file() and meta["entries"] == list(native.ENTRIES)
    # the MuJoCo calls are resolved by name, so the object holds no process address
    assert {"mj_step1", "mj_step2"} <= set(meta["undefined"])


def test_a_default_run_imports_no_numba(tmp_path):
    code = (
        "import sys\n"
        "from hexapod.cli import main\n"
        "try:\n"
        f"    main(['run', '--no-record', '--out', {str(tmp_path / 'r')!r}, "
        "'--set', 'simulation.duration_s=0.3'])\n"
        "except SystemExit as e:\n"
        "    assert not e.code, e.code\n"
        "print('numba imported:', 'numba' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "numba imported: False" in out.stdout
    assert (tmp_path / "r" / "metrics.json").is_file()


def test_a_missing_object_is_announced_before_it_is_built(tmp_path, monkeypatch, capsys):
    """The first run says that it compiles, where it caches, before the compile starts."""
    from hexapod import native_build

    obj, meta = tmp_path / "numba-x" / "native-k.o", tmp_path / "numba-x" / "native-k.json"
    monkeypatch.setattr(native, "cache_paths", lambda: (obj, meta))
    monkeypatch.setattr(native, "_state", {"native": None, "tried": False, "building": False})
    order = []

    def fake_build(say):
        say(obj.parent)
        order.append(capsys.readouterr().err)  # what was printed before the compile
        raise native.NativeError("stop here")

    monkeypatch.setattr(native_build, "build", fake_build)
    with pytest.raises(native.NativeError, match="stop here"):
        native.get()
    assert "compiling the step loop once" in order[0] and str(obj.parent) in order[0]
    assert "hexapod compile" in order[0]


def test_processes_started_together_compile_once(tmp_path, monkeypatch, capsys):
    """A second process finding the build lock held waits, then loads the other's object
    instead of compiling again (a sweep's workers on a fresh install)."""
    import threading

    from hexapod import native_build

    obj, meta = tmp_path / "numba-x" / "native-k.o", tmp_path / "numba-x" / "native-k.json"
    monkeypatch.setattr(native, "cache_paths", lambda: (obj, meta))
    monkeypatch.setattr(native, "_state", {"native": None, "tried": False, "building": False})
    builds, loaded = [], []
    monkeypatch.setattr(native_build, "build", lambda say: builds.append(1))
    monkeypatch.setattr(native, "Native", lambda path, m: loaded.append((path, m)) or "obj")
    holding, release = threading.Event(), threading.Event()

    def other_process():  # holds the lock, writes the object, lets go
        with native._build_lock(obj.parent):
            holding.set()
            release.wait(10)
            obj.write_bytes(b"o")
            meta.write_text(json.dumps({"entries": list(native.ENTRIES)}))

    t = threading.Thread(target=other_process)
    t.start()
    holding.wait(10)
    threading.Timer(0.3, release.set).start()
    assert native.get() == "obj"
    t.join()
    assert builds == [] and loaded[0][0] == obj
    assert "waiting for another process compiling the step loop" in capsys.readouterr().err


def test_hexapod_compile_reports_the_object(capsys):
    from hexapod.cli import main

    native.get()  # built (or loaded) already
    assert main(["compile"]) == 0
    out = capsys.readouterr().out
    obj, _ = native.cache_paths()
    assert out.startswith("compiled already: ") and str(obj) in out
