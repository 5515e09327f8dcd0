"""Laws by name (hexapod.laws): built-in and user laws, compiled and Python paths, examples."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hexapod import vocabulary as V
from hexapod.scenario import ScenarioError, load_scenario, scenario_from_dict
from hexapod.sim import simulate
from hexapod.studies.bench import user_law_scenario
from tests.conftest import scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "laws"
TIMING = V.MACHINE_DEPENDENT


def _builtins_as_user_laws(*overrides):
    """The scenario, and the same with the built-in laws named as user laws (callbacks)."""
    s0 = scenario(*overrides)
    return s0, user_law_scenario(s0)


def _metrics(res):
    return {k: v for k, v in res.metrics.items() if k not in TIMING}


@pytest.mark.parametrize(
    "case",
    [(), ("control.law=pd",), ("ankle.mode=passive",), ("control.force_sensor.time_constant_s=0",)],
    ids=["cascade", "pd", "passive ankle", "ideal sensor"],
)
def test_builtin_laws_through_the_callback_path_give_the_same_walk_bit_for_bit(case):
    builtin, user = _builtins_as_user_laws("simulation.duration_s=0.4", *case)
    a, b = simulate(builtin), simulate(user)
    np.testing.assert_array_equal(a.data, b.data)
    assert _metrics(a) == _metrics(b)


@pytest.mark.parametrize("case", [(), ("control.law=pd", "ankle.mode=passive")],
                         ids=["cascade", "pd + passive ankle"])  # fmt: skip
def test_user_laws_as_python_functions_equal_the_compiled_path(case):
    """The Python loop calls the laws' plain Python functions: same walk to 1e-12."""
    base = ("simulation.duration_s=0.012", "simulation.skip_cycles=0", *case)
    _, user = _builtins_as_user_laws(*base)
    compiled = simulate(user)
    tree = user.to_dict()
    tree["simulation"]["loop"] = "python"
    python = simulate(scenario_from_dict(tree))
    np.testing.assert_allclose(python.data, compiled.data, rtol=1e-12, atol=1e-12)
    assert python.metrics["steps"] == compiled.metrics["steps"]


def test_the_examples_run_their_own_laws_compiled_and_in_python():
    paper = simulate(scenario("simulation.duration_s=0.3", "simulation.skip_cycles=0"))
    for name in ("hunt_crossley", "impedance"):
        over = ["simulation.duration_s=0.3", "simulation.skip_cycles=0"]
        compiled = simulate(load_scenario(EXAMPLES / f"{name}.yaml", over))
        assert compiled.metrics["energy_per_distance_J_m"] != pytest.approx(
            paper.metrics["energy_per_distance_J_m"], rel=1e-6
        )  # a different law: a different walk
        short = ["simulation.duration_s=0.01", "simulation.skip_cycles=0"]
        a = simulate(load_scenario(EXAMPLES / f"{name}.yaml", short))
        b = simulate(load_scenario(EXAMPLES / f"{name}.yaml", [*short, "simulation.loop=python"]))
        np.testing.assert_allclose(a.data, b.data, rtol=1e-12, atol=1e-12)


def test_hunt_crossley_law_is_the_formula_of_its_docstring():
    from hexapod.laws import resolve

    law = resolve(f"{EXAMPLES / 'hunt_crossley.py'}:law", "contact").function
    k, n, lam, kx, bx = 4.8e8, 1.5, 7.2e8, 1.3e6, 2e9
    p = np.array([k, n, lam, kx, bx])
    out = np.zeros(4)
    depth, h, vz_end = 5e-5, 1e-5, -0.02
    law(0, 1, np.array([1e-6, depth, 0.0, -0.03, h]), p, out)
    fz = out[1] - out[3] * vz_end
    # the spring linearised at the step's end depth delta - h vz+, plus lambda delta^n deltadot
    expected = k * depth**n + k * n * depth ** (n - 1) * (-h * vz_end) + lam * depth**n * -vz_end
    assert fz == pytest.approx(expected, rel=1e-12)
    assert out[0] == -kx * 1e-6
    law(0, 1, np.array([0.0, -1e-6, 0.0, -0.03, h]), p, out)
    assert list(out) == [0.0, 0.0, 0.0, 0.0]  # above the ground: no force


def test_the_kernel_cache_holds_across_processes_with_a_user_law(tmp_path):
    """A second process running a user law loads the compiled loop from the cache."""
    code = textwrap.dedent(f"""
        import json
        from hexapod.scenario import load_scenario
        from hexapod.sim import simulate
        from hexapod.plant import kernel, loop
        simulate(load_scenario({str(EXAMPLES / "impedance.yaml")!r},
                               ["simulation.duration_s=0.002"]))
        fns = (loop.run_steps, kernel.step)
        print(json.dumps([sum(f.stats.cache_misses.values()) for f in fns]))
    """)  # fmt: skip
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           cwd=ROOT, check=True) for _ in range(2)]  # fmt: skip
    assert json.loads(runs[1].stdout.splitlines()[-1]) == [0, 0]


def _error(overrides, tree=None):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(tree or {}, overrides)
    return str(err.value)


def test_bad_law_references_name_the_field_and_the_choices(tmp_path):
    msg = _error(["control.law=cascde"])
    assert "control.law" in msg and "'cascade'" in msg and "'pd'" in msg
    assert "ground.law" in _error(["ground.law=no_such_module:law"])
    assert "cannot import" in _error(["ground.law=no_such_module:law"])
    assert "hexapod.laws.control_law" in _error(["control.law=os.path:join"])  # undeclared
    msg = _error(["control.law=hexapod.plant.soil:paper_soil"])  # a contact law as control
    assert "a contact law" in msg
    msg = _error([], {"ground": {"law": "hexapod.plant.soil:paper_soil",
                                 "law_params": {"Kx": 1.0}}})  # fmt: skip
    assert "ground.law_params" in msg and "missing" in msg and "Kz" in msg
    msg = _error([], {"control": {"law_params": {"kp": 1.0}}})
    assert "control.law_params" in msg and "built-in" in msg
    bad = tmp_path / "bad.py"
    bad.write_text(
        "from hexapod.laws import control_law\n\n@control_law()\n"
        "def law(leg, joint, x, p, out):\n    out[0] = {}['a']\n"
    )
    scn = scenario_from_dict({"control": {"law": f"{bad}:law"}}, ["simulation.duration_s=0.01"])
    refused = r"(?s)does not compile with numba.*simulation\.loop: python"
    with pytest.raises(ValueError, match=refused):
        simulate(scn)


_UNCOMPILABLE = (
    "from hexapod import laws as L\n\n\n@L.contact_law()\n"
    "def law(leg, point, x, p, out):\n"
    "    out[L.GO_AX] = 0.0\n"
    "    out[L.GO_AZ] = x[L.GI_DEPTH].magnitude\n"
)


def test_a_law_numba_refuses_is_reported_with_its_line_and_construct(tmp_path):
    bad = tmp_path / "soil_typo.py"
    bad.write_text(_UNCOMPILABLE)
    scn = scenario_from_dict({"ground": {"law": f"{bad}:law"}}, ["simulation.duration_s=0.01"])
    with pytest.raises(ValueError) as err:
        simulate(scn)
    msg = str(err.value)
    assert msg.startswith(f"ground.law: {bad}:law does not compile with numba"), msg
    assert f"{bad}, line 7: Unknown attribute 'magnitude' of type float64" in msg
    assert "out[L.GO_AZ] = x[L.GI_DEPTH].magnitude" in msg  # the offending source line
    assert "Failed in nopython" not in msg and "During:" not in msg and "callback" not in msg
    assert msg.count("\n") == 2  # compact: the reason, the source line, the advice


def test_validate_compiles_user_laws_as_the_run_does(tmp_path, capsys):
    from hexapod.cli import main

    (tmp_path / "soil_typo.py").write_text(_UNCOMPILABLE)
    bad = tmp_path / "bad.yaml"
    bad.write_text("ground:\n  law: soil_typo.py:law\n")
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "ground.law:" in err and "soil_typo.py, line 7: Unknown attribute 'magnitude'" in err
    good = tmp_path / "good.yaml"
    good.write_text(f"base: {EXAMPLES / 'hunt_crossley.yaml'}\n")
    assert main(["validate", str(good)]) == 0
    out = capsys.readouterr().out
    assert f"ground.law {EXAMPLES / 'hunt_crossley.py'}:law: compiles with numba (" in out
    python = tmp_path / "python.yaml"
    python.write_text("ground:\n  law: soil_typo.py:law\nsimulation:\n  loop: python\n")
    assert main(["validate", str(python)]) == 0  # not compiled: the python loop runs it
    assert "not compiled (simulation.loop: python" in capsys.readouterr().out


def test_cli_runs_a_user_law_and_rejects_a_bad_one(tmp_path):
    hexapod = [sys.executable, "-m", "hexapod.cli"]
    ok = subprocess.run([*hexapod, "run", str(EXAMPLES / "hunt_crossley.yaml"), "--no-record",
                         "--quiet", "--set", "simulation.duration_s=0.05", "--out",
                         str(tmp_path / "hc")], capture_output=True, text=True)  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    written = (tmp_path / "hc" / "scenario.yaml").read_text()
    assert "hunt_crossley.py:law" in written and "stiffness: 480000000.0" in written
    bad = subprocess.run([*hexapod, "run", "--set", "control.law=nope"], capture_output=True,
                         text=True)  # fmt: skip
    assert bad.returncode == 2 and "control.law" in bad.stderr and "Traceback" not in bad.stderr


def test_a_slow_first_call_with_a_user_law_says_it_compiles(monkeypatch, capsys):
    """The first run of a kind of user law compiles the kernel (about a minute): stderr
    says so once the call is slow; a fast (cached) call and the built-in laws say nothing."""
    import time

    from hexapod.sim import Simulation

    user = Simulation(load_scenario(EXAMPLES / "impedance.yaml", ["simulation.duration_s=0.01"]))
    monkeypatch.setattr(Simulation, "COMPILE_NOTICE_S", 0.01)
    with user._compile_notice(None):
        time.sleep(1.0)  # a compile
    err = capsys.readouterr().err
    assert "compiling the step loop for a user law (control.law " in err
    assert "impedance.py:law" in err and "once for each kind of law" in err
    monkeypatch.setattr(Simulation, "COMPILE_NOTICE_S", 30.0)
    with user._compile_notice(None):
        pass  # loaded from the cache
    builtin = Simulation(scenario("simulation.duration_s=0.01"))
    monkeypatch.setattr(Simulation, "COMPILE_NOTICE_S", 0.01)
    with builtin._compile_notice(None):
        time.sleep(0.3)
    assert capsys.readouterr().err == ""
