"""Bad input, hostile input and faults (issue 14): every one gets a short, clear answer.

The table below holds the kinds of bad input tried, across the issue's classes: each is run
through the command line (in this process, in a fresh folder) and must exit 2 with a short
message that names the field or the file and what is allowed, without a traceback, and
leave no file or folder behind. Property tests feed random values, YAML shapes and names to
``hexapod validate``; fault tests interrupt, fill the disk, race two runs and call a Ray
address that does not answer.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
import unicodedata
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from hexapod import safeyaml
from hexapod.cli import main
from hexapod.runner import FolderTaken, claim_folder
from hexapod.scenario import NAME_PATTERN, Scenario, load_scenario, name_problem, slug
from hexapod.studies import backend as bk
from hexapod.studies import sweep as sw

ROOT = Path(__file__).resolve().parents[1]
HEXAPOD = [sys.executable, "-m", "hexapod"]
SHORT = ["--set", "simulation.duration_s=0.05", "--set", "simulation.dt_s=1e-5"]
QUIET = ["--quiet", "--no-record"]
MAX_MESSAGE = 3000  # characters of stderr: a message, not a dump
MAX_LINES = 25


def _alias_bomb(levels=9):
    lines = ["a0: &a0 [" + ", ".join(["x"] * 9) + "]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return "\n".join(lines) + f"\nlocomotion: {{phases: *a{levels - 1}}}\n"


def _deep(levels=5000):
    return "robot: " + "[" * levels + "]" * levels + "\n"


def _many_aliases(n=200):
    return "x: &x 1\nlocomotion:\n  phases: [" + ", ".join(["*x"] * n) + "]\n"


def _sweep(**sections):
    return yaml.safe_dump({"name": "s", "set": {"simulation.duration_s": 0.1}, **sections})


def _optimization(**sections):
    spec = {"name": "o", "set": {"simulation.duration_s": 0.1},
            "variables": {"locomotion.duty_factor": [0.5, 0.8]},
            "objective": "energy_per_distance_J_m",
            "algorithm": {"method": "differential_evolution", "seed": 0}, **sections}  # fmt: skip
    return yaml.safe_dump(spec)


GRID = {"grid": {"ankle.stiffness_Nm_rad": [1, 2]}}
# (id, files to create {name: text or bytes}, argv, needles: the field / file and what is
# allowed, each a substring the message must hold)
CASES = [
    # 1. non-finite and absurd numbers
    ("nan_gains", {}, ["run", "--set", "control.kp=[.nan,.nan,.nan]"],
     ["control.kp[0]", "finite", "allowed: 0 <= x <= 1e+07"]),
    ("inf_duration", {}, ["run", "--set", "simulation.duration_s=1e400"],
     ["simulation.duration_s", "finite", "0 < x <= 3600"]),
    ("huge_exponent", {}, ["run", "--set", "ground.exponent_z=1e308"],
     ["ground.exponent_z", "less than or equal to 10"]),
    ("billion_legs", {}, ["run", "--set", "robot.legs=1000000000"],
     ["robot.legs", "less than or equal to 64"]),
    ("inf_mass", {}, ["run", "--set", "robot.body_mass_kg=.inf"],
     ["robot.body_mass_kg", "finite", "0 < x <= 100000"]),
    ("minus_inf_offset", {}, ["run", "--set", "robot.foot_offset_m=-.inf"],
     ["robot.foot_offset_m", "finite", "-10 <= x <= 10"]),
    ("negative_speed", {}, ["run", "--set", "locomotion.speed_m_s=-1"],
     ["locomotion.speed_m_s", "greater than 0"]),
    ("zero_dt", {}, ["run", "--set", "simulation.dt_s=0"],
     ["simulation.dt_s", "greater than or equal to"]),
    ("huge_rate", {}, ["run", "--set", "output.rate_hz=1e300"],
     ["output.rate_hz", "less than or equal to"]),
    ("memory_cost", {}, ["run", "--set", "simulation.duration_s=3600"],
     ["output.rate_hz", "GiB", "at most 2 GiB"]),
    ("step_cost", {}, ["run", "--set", "simulation.dt_s=1e-8", "--set",
                       "simulation.stepping=fixed", "--set", "simulation.duration_s=100"],
     ["simulation.duration_s", "steps", "at most"]),
    ("odd_legs", {}, ["run", "--set", "robot.legs=7"], ["robot.legs", "even"]),
    ("legs_text", {}, ["run", "--set", "robot.legs=six"], ["robot.legs", "integer", "4 <= x"]),
    ("duty_factor", {}, ["run", "--set", "locomotion.duty_factor=1.5"],
     ["locomotion.duty_factor", "less than 1"]),
    ("short_gains", {}, ["run", "--set", "control.kd=[1, 2]"],
     ["control.kd", "must be a list of 3 numbers"]),
    ("negative_seed", {}, ["run", "--set", "simulation.seed=-1"],
     ["simulation.seed", "greater than or equal to 0"]),
    ("float_cycles", {}, ["run", "--set", "simulation.skip_cycles=1.5"],
     ["simulation.skip_cycles", "integer", "0 <= x <= 1000"]),
    ("spring_rest", {}, ["run", "--set", "ankle.spring_rest_rad=10"],
     ["ankle.spring_rest_rad", "less than or equal to 3.2"]),
    ("nan_sensor", {}, ["run", "--set", "control.force_sensor.time_constant_s=.nan"],
     ["control.force_sensor.time_constant_s", "finite", "0 <= x <= 0.1"]),
    ("foot_angle", {}, ["run", "--set", "locomotion.foot_angle_rad=2"],
     ["locomotion.foot_angle_rad", "less than 1.57"]),
    ("zero_soil", {}, ["run", "--set", "ground.stiffness_z_N_m=0"],
     ["ground.stiffness_z_N_m", "greater than 0"]),
    ("phase_count", {}, ["run", "--set", "locomotion.phases=[0.1]"],
     ["locomotion.phases", "6 values, one per leg"]),
    ("scene_rate", {}, ["run", "--set", "output.scene_rate_hz=7"],
     ["output.scene_rate_hz", "must divide output.rate_hz"]),
    ("tiny_duration", {}, ["run", "--set", "simulation.duration_s=1e-9"],
     ["simulation.duration_s", "at least one timestep"]),
    ("huge_torque", {}, ["run", "--set", "control.torque_max_Nm=1e300"],
     ["control.torque_max_Nm", "less than or equal to 1000000"]),
    ("control_law", {}, ["run", "--set", "control.law=foo"],
     ["control.law", "built-ins: 'cascade', 'pd'"]),
    ("ground_law_missing_file", {}, ["run", "--set", "ground.law=nothere.py:f"],
     ["ground.law", "no such file", "built-ins: 'paper'"]),
    ("old_control_mode", {}, ["run", "--set", "control.mode=pd"],
     ["control.mode", "renamed to control.law (mode: pd -> law: pd)"]),
    ("law_params_nan", {}, ["run", "--set", "control.law_params={a: .nan}"],
     ["control.law_params.a", "finite"]),
    ("ankle_mode", {}, ["run", "--set", "ankle.mode=spring"],
     ["ankle.mode", "'motor' or 'passive'"]),
    ("gait", {}, ["run", "--set", "locomotion.gait=tripod"], ["locomotion.gait", "'wave'"]),
    ("out_of_reach", {}, ["run", "--set", "locomotion.body_height_m=0.99"],
     ["locomotion", "out of reach"]),
    # 2. unbounded input
    ("alias_bomb", {"s.yaml": _alias_bomb()}, ["validate", "s.yaml"], ["s.yaml", "alias"]),
    ("many_aliases", {"s.yaml": _many_aliases()}, ["validate", "s.yaml"],
     ["s.yaml", "more than 100 alias"]),
    ("big_file", {"s.yaml": "name: " + "x" * (2 << 20) + "\n"}, ["validate", "s.yaml"],
     ["s.yaml", "larger than 1048576 bytes"]),
    ("deep_nesting", {"s.yaml": _deep()}, ["validate", "s.yaml"],
     ["s.yaml", "nested deeper than 32 levels"]),
    ("long_value", {}, ["run", "--set", "name=" + "x" * 50_000],
     ["--set", "longer than 10000 characters"]),
    ("long_name", {}, ["run", "--set", "name=" + "x" * 5000], ["name", "at most 64 characters"]),
    ("long_text_value", {}, ["run", "--set", "ankle.mode=" + "y" * 9000],
     ["ankle.mode", "'motor' or 'passive'"]),
    # 3. output paths and files
    ("out_is_file", {"f": "x"}, ["run", *SHORT, "--out", "f"], ["--out f", "is a file"]),
    ("out_below_file", {"f": "x"}, ["run", *SHORT, "--out", "f/run"],
     ["f is a file", "cannot be below it"]),
    ("model_out_folder", {"d/keep": "x"}, ["model", "--out", "d"], ["--out d", "is a folder"]),
    ("schema_out_folder", {"d/keep": "x"}, ["schema", "--out", "d"], ["d is a folder"]),
    ("model_out_below_file", {"f": "x"}, ["model", "--out", "f/m.xml"], ["f is a file"]),
    ("out_long_name", {}, ["run", *SHORT, "--out", "z" * 300], ["longer than 255 bytes"]),
    ("out_holds_a_run", {"r/scenario.yaml": "name: x\n"}, ["run", *SHORT, "--out", "r"],
     ["--out r/", "already holds a run"]),
    ("sweep_out_file", {"s.yaml": _sweep(**GRID), "f": "x"}, ["sweep", "s.yaml", "--out", "f"],
     ["--out f", "is a file"]),
    ("compare_out_file", {"f": "x"}, ["compare", "--paper", "--out", "f"],
     ["--out f", "is a file"]),
    ("study_out_file", {"f": "x"}, ["study", "paper", "--out", "f"], ["--out f", "is a file"]),
    ("bench_out_file", {"f": "x"}, ["bench", "--out", "f"], ["--out f", "is a file"]),
    ("view_long_path", {}, ["view", "v" * 300], ["no run folder", "hexapod run"]),
    ("validate_folder", {"d/keep": "x"}, ["validate", "d"], ["d", "a folder, not a scenario file"]),
    ("set_scalar_for_list", {}, ["run", "--set", "control.kp=7000"],
     ["control.kp: must be a list of 3 numbers (got 7000)"]),
    ("binary_garbage", {"s.yaml": b"\x00\xff\xfe\x89PNG"}, ["validate", "s.yaml"],
     ["s.yaml", "binary data, not a text file"]),
    ("not_utf8", {"s.yaml": "name: caf\xe9\n".encode("latin-1")}, ["validate", "s.yaml"],
     ["s.yaml", "not UTF-8 text"]),
    ("bad_yaml", {"s.yaml": "robot: {legs: [\n"}, ["validate", "s.yaml"],
     ["s.yaml", "not valid YAML", "line"]),
    # 4. names and base files
    ("name_traversal", {"s.yaml": "name: ../../x\n"}, ["validate", "s.yaml"],
     ["name", "must be a slug", "letters, digits"]),
    ("name_absolute", {"s.yaml": "name: /tmp/x\n"}, ["run", "s.yaml", *SHORT], ["name", "slug"]),
    ("name_markup", {"s.yaml": "name: 'a --> <mujoco><option timestep=\"0.5\"/></mujoco> <!--'\n"},
     ["model", "s.yaml", "--out", "m.xml"], ["name", "slug"]),
    ("set_name_traversal", {}, ["run", *SHORT, "--set", "name=../x"], ["name", "slug"]),
    ("base_foreign_file", {"s.yaml": "base: /etc/shadow\n"}, ["validate", "s.yaml"],
     ["base", "must name a scenario file (.yaml or .yml)"]),
    ("base_missing", {"s.yaml": "base: ../nothere.yml\n"}, ["validate", "s.yaml"],
     ["base", "no such scenario file"]),
    ("base_not_text", {"s.yaml": "base: 5\n"}, ["validate", "s.yaml"],
     ["base", "must be the path of another scenario file"]),
    ("base_not_a_mapping", {"s.yaml": "base: secret.yaml\n", "secret.yaml": "- token-0123456789\n"},
     ["validate", "s.yaml"], ["secret.yaml", "a scenario must be a mapping"]),
    ("base_circular", {"s.yaml": "base: t.yaml\n", "t.yaml": "base: s.yaml\n"},
     ["validate", "s.yaml"], ["base", "circular base"]),
    ("sweep_name", {"s.yaml": _sweep(**GRID).replace("name: s", "name: ../../x")},
     ["sweep", "s.yaml"], ["name", "must be a slug"]),
    ("sweep_base_foreign", {"s.yaml": _sweep(base="/etc/passwd", **GRID)}, ["sweep", "s.yaml"],
     ["base", "scenario file (.yaml or .yml)"]),
    # 6. control paths and options
    ("validate_all_files", {"a.yaml": "robot: {legs: 3}\n", "c.yaml": "name: ok\n"},
     ["validate", "a.yaml", "b.yaml", "c.yaml"], ["a.yaml", "robot.legs", "b.yaml", "no such"]),
    ("sweep_workers", {"s.yaml": _sweep(**GRID)}, ["sweep", "s.yaml", "--workers", "0"],
     ["--workers", "1..1024"]),
    ("sweep_timeout", {"s.yaml": _sweep(**GRID)},
     ["sweep", "s.yaml", "--backend", "ray", "--connect-timeout", "nan"],
     ["--connect-timeout", "(0, 3600]"]),
    ("sweep_address_local", {"s.yaml": _sweep(**GRID)}, ["sweep", "s.yaml", "--address", "x:1"],
     ["--address", "ray backend"]),
    ("compare_workers", {}, ["compare", "--paper", "--workers", "0"], ["--workers", "1..1024"]),
    ("compare_one", {"a.yaml": "name: a\n"}, ["compare", "a.yaml"], ["two or more"]),
    # 7. the regression gate
    ("empty_baseline", {"b.json": "{}"}, ["run", *SHORT, "--expect", "b.json"],
     ["--expect b.json", "no numeric index"]),
    ("nan_rtol", {}, ["run", *SHORT, "--rtol", "nan"], ["--rtol", "finite number >= 0"]),
    ("negative_rtol", {}, ["run", *SHORT, "--rtol", "-1"], ["--rtol", ">= 0"]),
    ("tolerances_list", {"b.json": '{"tolerances": [1], "distance_m": 1}'},
     ["run", *SHORT, "--expect", "b.json"], ["'tolerances' must be an object"]),
    ("tolerance_negative", {"b.json": '{"tolerances": {"distance_m": -1}, "distance_m": 1}'},
     ["run", *SHORT, "--expect", "b.json"], ["tolerances.distance_m", "finite rtol >= 0"]),
    ("baseline_not_json", {"b.json": "{nope"}, ["run", *SHORT, "--expect", "b.json"],
     ["b.json", "not valid JSON"]),
    ("baseline_list", {"b.json": "[1, 2]"}, ["run", *SHORT, "--expect", "b.json"],
     ["b.json", "JSON object of metrics"]),
    ("baseline_missing", {}, ["run", *SHORT, "--expect", "b.json"], ["b.json", "cannot read"]),
    # 8. messages that help
    ("typo_key", {}, ["run", "--set", "simulation.duraton_s=3"],
     ["simulation.duraton_s", "allowed: duration_s, stepping, dt_s", "did you mean 'duration_s'?"]),
    ("typo_section", {"s.yaml": "simulaton: {duration_s: 1}\n"}, ["validate", "s.yaml"],
     ["simulaton", "allowed: name, robot", "did you mean 'simulation'?"]),
    ("typo_command", {}, ["rnu"],
     ["unknown command 'rnu'", "allowed: run,", "did you mean 'run'?"]),
    ("sweep_typo_section", {"s.yaml": _sweep(gird={"ankle.mode": ["motor"]}, **GRID)},
     ["sweep", "s.yaml"], ["gird", "allowed:", "did you mean 'grid'?"]),
    ("sweep_typo_path", {"s.yaml": _sweep(grid={"simulation.duraton_s": [1, 2]})},
     ["sweep", "s.yaml"], ["simulation.duraton_s", "did you mean 'simulation.duration_s'?"]),
    ("override_form", {}, ["run", "--set", "duration"], ["duration", "section.key=value"]),
    ("override_empty_key", {}, ["run", "--set", "robot..legs=4"], ["section.key=value"]),
    ("section_scalar", {"s.yaml": "robot: 5\n"}, ["validate", "s.yaml"],
     ["robot", "must be a section (a mapping) of legs,"]),
    # sweep files
    ("sweep_too_many_runs", {"s.yaml": _sweep(grid={f"robot.{k}": [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
                                                    for k in ("thigh_mass_kg", "shank_mass_kg",
                                                              "foot_mass_kg", "body_mass_kg",
                                                              "gravity_m_s2", "stroke_pitch_m")})},
     ["sweep", "s.yaml"], ["grid", "1e+06 runs", "at most 100000"]),
    ("sweep_linspace_num", {"s.yaml": _sweep(grid={"ankle.stiffness_Nm_rad":
                                                   {"linspace": [0, 1, 1000000000]}})},
     ["sweep", "s.yaml"], ["linspace[2]", "num must be in 1..100000"]),
    ("sweep_samples", {"s.yaml": _sweep(random={"samples": 10**9, "seed": 0, "parameters": {
        "ankle.stiffness_Nm_rad": {"uniform": [1, 2]}}})},
     ["sweep", "s.yaml"], ["random.samples", "must be in 1..100000"]),
    ("sweep_absurd_value", {"s.yaml": _sweep(grid={"robot.legs": [6, 1000000000]})},
     ["sweep", "s.yaml"], ["robot.legs", "less than or equal to 64"]),
    ("sweep_not_mapping", {"s.yaml": "- 1\n- 2\n"}, ["sweep", "s.yaml"],
     ["a sweep file is a mapping"]),
    ("sweep_bomb", {"s.yaml": _alias_bomb()}, ["sweep", "s.yaml"], ["s.yaml", "alias"]),
    ("sweep_missing", {}, ["sweep", "s.yaml"], ["s.yaml", "cannot read"]),
    # optimisation files
    ("optimize_name", {"o.yaml": _optimization(name="../../x")}, ["optimize", "o.yaml"],
     ["name", "must be a slug"]),
    ("optimize_base_foreign", {"o.yaml": _optimization(base="/etc/shadow")},
     ["optimize", "o.yaml"], ["base", "scenario file (.yaml or .yml)"]),
    ("optimize_typo_section", {"o.yaml": _optimization(variabels={})}, ["optimize", "o.yaml"],
     ["variabels", "allowed:", "did you mean 'variables'?"]),
    ("optimize_out_file", {"o.yaml": _optimization(), "f": "x"},
     ["optimize", "o.yaml", "--out", "f"], ["--out f", "is a file"]),
    ("optimize_workers", {"o.yaml": _optimization()}, ["optimize", "o.yaml", "--workers", "0"],
     ["--workers", "1..1024"]),
    ("optimize_bomb", {"o.yaml": _alias_bomb()}, ["optimize", "o.yaml"], ["o.yaml", "alias"]),
]  # fmt: skip


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _cli_in(folder: Path, argv: list[str], capsys) -> tuple[int, str]:
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
    finally:
        os.chdir(cwd)
    cap = capsys.readouterr()
    return code, cap.err


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_a_short_clear_error(case, tmp_path, capsys):
    name, files, argv, needles = case
    for rel, content in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    before = _tree(tmp_path)
    code, err = _cli_in(tmp_path, argv, capsys)
    assert code == 2, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, f"{needle!r} not in: {err}"
    assert len(err) <= MAX_MESSAGE and err.count("\n") <= MAX_LINES, err[:500]
    assert _tree(tmp_path) == before  # no output folder or file left behind
    if name == "base_not_a_mapping":
        assert "token-0123456789" not in err  # a base's content is never echoed
    if name == "base_foreign_file":
        assert "root:" not in err


def test_there_are_at_least_60_kinds():
    assert len(CASES) >= 60
    assert len({c[0] for c in CASES}) == len(CASES)


# -- the schema states the limits ------------------------------------------------------


def test_schema_states_every_bound():
    from hexapod.scenario import json_schema

    schema = json_schema()
    defs = schema["$defs"]
    sim = defs["Simulation"]["properties"]
    assert sim["duration_s"]["exclusiveMinimum"] == 0 and sim["duration_s"]["maximum"] == 3600
    assert defs["Robot"]["properties"]["legs"]["maximum"] == 64
    gains = defs["Control"]["properties"]["kp"]["prefixItems"]
    assert all(g["minimum"] == 0 and g["maximum"] == 1e7 for g in gains)
    assert schema["properties"]["name"]["pattern"] == NAME_PATTERN
    assert "2 GiB" in schema["description"] and "2e+09 base steps" in schema["description"]
    # every number of every section has a lower and an upper bound
    for section, d in defs.items():
        for field, p in d["properties"].items():
            kinds = [p] + p.get("anyOf", []) + p.get("prefixItems", [])
            for k in kinds:
                if k.get("type") in ("number", "integer"):
                    lo = "minimum" in k or "exclusiveMinimum" in k
                    hi = "maximum" in k or "exclusiveMaximum" in k
                    if field != "phases":  # phases: [0, 1), checked with robot.legs
                        assert lo and hi, f"{section}.{field}"


def test_columns_per_leg_matches_the_kernel():
    from hexapod.plant.kernel import GLOBAL_COLUMNS, LEG_COLUMNS
    from hexapod.scenario import COLUMNS_PER_LEG
    from hexapod.sim import timeseries_columns

    assert COLUMNS_PER_LEG == len(LEG_COLUMNS)
    assert len(timeseries_columns(6)) == COLUMNS_PER_LEG * 6 + 1 + len(GLOBAL_COLUMNS)


def test_the_unknown_command_message_knows_every_command():
    from hexapod.cli import COMMANDS, _parser

    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == set(COMMANDS)


def test_version():
    out = subprocess.run([*HEXAPOD, "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "hexapod 0.1.0"


def test_the_model_comment_cannot_be_closed_by_a_name():
    from hexapod.plant.model import build_mjcf, xml_comment

    hostile = 'x --> <mujoco model="evil"><option timestep="0.5"/></mujoco> <!-- -'
    text = xml_comment(hostile)
    assert text.count("--") == 2 and text.startswith("<!--") and text.rstrip().endswith("-->")
    assert "<mujoco" not in text
    import xml.etree.ElementTree as ET

    ET.fromstring(f"<r>{text}</r>")  # well-formed
    xml = build_mjcf(Scenario(name="a--b.c"))
    import mujoco

    model = mujoco.MjModel.from_xml_string(xml)
    assert model.njnt == 30 and model.opt.timestep == 2.5e-6


# -- property tests -------------------------------------------------------------------

LEAVES = [
    f"{section}.{field}"
    for section, model in Scenario.model_fields.items()
    if isinstance(model.annotation, type) and issubclass(model.annotation, BaseModel)
    for field in model.annotation.model_fields
]
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**30), 10**30),
    st.text(max_size=30),
    st.booleans(),
    st.none(),
    st.lists(st.floats(-1e6, 1e6), max_size=8),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
)
SHAPES = st.recursive(
    st.one_of(st.none(), st.booleans(), st.floats(), st.integers(), st.text(max_size=10)),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(
            st.sampled_from([*Scenario.model_fields, "base", "x", "kp"]), inner, max_size=4
        ),
    ),
    max_leaves=20,
)
PROPS = settings(max_examples=60, deadline=None,
                 suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip


def _validate_text(tmp_path, capsys, text: str, fname="p.yaml") -> tuple[int, str]:
    f = tmp_path / fname
    f.write_text(text)
    code, err = _cli_in(tmp_path, ["validate", fname], capsys)
    assert code in (0, 2) and "Traceback" not in err
    assert len(err) <= MAX_MESSAGE
    return code, err


@PROPS
@given(leaf=st.sampled_from(LEAVES), value=VALUES)
def test_random_values_are_accepted_or_refused_by_name(tmp_path, capsys, leaf, value):
    section, field = leaf.split(".")
    text = yaml.safe_dump({section: {field: value}})
    code, err = _validate_text(tmp_path, capsys, text)
    if code == 2:
        assert leaf in err or section in err or "locomotion" in err or "output.rate_hz" in err


@PROPS
@given(tree=SHAPES)
def test_random_yaml_shapes_never_crash(tmp_path, capsys, tree):
    _validate_text(tmp_path, capsys, yaml.safe_dump(tree))


@PROPS
@given(name=st.text(max_size=80))
def test_random_names_never_leave_the_output_root(tmp_path, capsys, name):
    code, err = _validate_text(tmp_path, capsys, yaml.safe_dump({"name": name}))
    if code == 0:
        scn = load_scenario(tmp_path / "p.yaml")
        root = (tmp_path / "runs").resolve()
        assert (root / f"{scn.name}-20260101-000000").resolve().parent == root
        assert scn.name == unicodedata.normalize("NFC", name)  # the composed form
        assert len(f"{scn.name}-20260101-000000-99".encode()) <= 255  # one folder name
    else:
        assert "name" in err


@PROPS
@given(stem=st.text(min_size=1, max_size=80))
def test_file_names_are_slugged(stem):
    name = slug(stem)
    assert name_problem(name) is None and len(name) <= 64
    assert Scenario(name=name).name == name
    assert Path("runs", name).resolve().parent == Path("runs").resolve()


@PROPS
@given(text=st.text(max_size=200))
def test_the_safe_loader_only_raises_its_own_error(text):
    try:
        safeyaml.load_text(text)
    except safeyaml.YamlLimitError as err:
        assert len(str(err)) < 300


# -- results.jsonl with bad lines -------------------------------------------------------


class _FakeBackend:
    """Rows without a simulation: metrics derived from the job, so a resume is checkable."""

    name = "fake"

    def __init__(self):
        self.ran: list[int] = []

    def run(self, jobs):
        for job in jobs:
            self.ran.append(job["index"])
            k3 = job["scenario"]["ankle"]["stiffness_Nm_rad"]
            yield {"index": job["index"], "key": job["key"], "status": "ok", "error": "",
                   "metrics": {"energy_per_distance_J_m": 2.0 * k3}, "wall_s": 0.0}  # fmt: skip


BAD_TAILS = [
    "[1, 2, 3]",
    '{"key": "x"}',
    '{"status": "ok"}',
    "7",
    '{"key": 1, "status": "ok"}',
    '"text"',
    '{"key": "a", "st',
]


@pytest.mark.parametrize("tail", BAD_TAILS)
def test_resume_ignores_lines_that_are_not_result_rows(tmp_path, tail):
    spec = sw.sweep_from_dict({"grid": {"ankle.stiffness_Nm_rad": [1.0, 2.0, 3.0]}})
    first = _FakeBackend()
    sw.run_sweep(spec, tmp_path, first, progress=False)
    log = tmp_path / "results.jsonl"
    lines = log.read_text().splitlines()
    log.write_text("\n".join([lines[0], tail, lines[2], tail]) + "\n")  # run 1 lost
    again = _FakeBackend()
    res = sw.run_sweep(spec, tmp_path, again, progress=False)
    assert again.ran == [1]
    assert [r["energy_per_distance_J_m"] for r in res.rows] == [2.0, 4.0, 6.0]


def test_two_sweeps_cannot_write_one_folder(tmp_path):
    spec = sw.sweep_from_dict({"grid": {"ankle.stiffness_Nm_rad": [1.0]}})
    with (tmp_path / "results.jsonl").open("a") as held:
        sw._lock(held)
        with pytest.raises(sw.SweepBusy, match="another sweep is writing"):
            sw.run_sweep(spec, tmp_path, _FakeBackend(), progress=False)


# -- folders ----------------------------------------------------------------------------


def test_a_folder_is_claimed_once(tmp_path):
    out, fh = claim_folder(tmp_path / "r")
    fh.close()
    with pytest.raises(FolderTaken, match="already holds a run"):
        claim_folder(tmp_path / "r")
    fresh = [claim_folder(tmp_path / "d", "fresh") for _ in range(3)]
    for _, f in fresh:
        f.close()
    assert [p.name for p, _ in fresh] == ["d", "d-2", "d-3"]


def test_compare_gives_each_run_its_own_folder(tmp_path, monkeypatch):
    from hexapod.studies import backend
    from hexapod.studies import compare as comparison

    made = []

    class Inline:  # the backend's contract, in this process: rows of fake runs
        def run(self, jobs):
            for job in jobs:
                made.append(job["out"])
                Path(job["out"]).mkdir()
                yield {"index": job["index"], "key": job["key"], "status": "diverged",
                       "metrics": {"status": "diverged"}, "error": "x", "attempts": 1}  # fmt: skip

    monkeypatch.setattr(backend, "make_backend", lambda *a, **k: Inline())
    monkeypatch.setattr(comparison, "_figures", lambda cmp, scns: [])
    a = Scenario(name="a")
    res = comparison.compare([a, a, Scenario(name="a-2")], tmp_path / "c", workers=1)
    assert [Path(p).name for p in made] == ["a", "a-2", "a-2-2"] and res.names == [
        "a",
        "a-2",
        "a-2-2",
    ]
    assert [o.status for o in res.outcomes] == ["diverged"] * 3
    with pytest.raises(FolderTaken):
        comparison.compare([a, a], tmp_path / "c", workers=1)


# -- faults (subprocesses) ---------------------------------------------------------------


def _popen(args, cwd):
    return subprocess.Popen([*HEXAPOD, *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip


def _csv_whole_rows(path: Path) -> int:
    lines = path.read_text().split("\n")
    assert lines[-1] == ""  # ends with a newline: no torn row
    widths = {line.count(",") for line in lines[:-1]}
    assert len(widths) == 1
    return len(lines) - 2


def _series_rows(folder: Path) -> int:
    """The samples of a run folder's time series: a Parquet file must read whole (an
    interrupted or stopped run closes it), a CSV must hold whole rows only; 0 if none."""
    from hexapod.observers.outputs import read_timeseries

    if (folder / "timeseries.parquet").exists():
        return read_timeseries(folder / "timeseries.parquet")[1].shape[0]
    if (folder / "timeseries.csv").exists():
        return _csv_whole_rows(folder / "timeseries.csv")
    return 0


@pytest.mark.parametrize("sig,delay", [(signal.SIGINT, 0.4), (signal.SIGTERM, 1.2),
                                       (signal.SIGINT, 2.5)])  # fmt: skip
def test_interrupt_at_startup_or_in_the_run(tmp_path, sig, delay):
    p = _popen(["run", "--set", "simulation.duration_s=1.0", "--quiet", "--out", "r"], tmp_path)
    time.sleep(delay)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert "Traceback" not in err and "Exception" not in err
    # 0: the run ended before the signal came. -2 (killed by SIGINT, which a shell reports as
    # 130 too) is seen about once in 40 interrupts, after the orderly message and outputs
    code = 130 if p.returncode == -signal.SIGINT else p.returncode
    assert code in (130, 0), err
    out = tmp_path / "r"
    if code == 130:
        assert err.strip().splitlines()[-1].startswith("hexapod: error: interrupted")
    if out.exists():  # the run had started: what is there is consistent
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["status"] == ("interrupted" if code == 130 else "ok")
        assert 0 <= metrics["simulated_s"] <= 1.0
        load_scenario(out / "scenario.yaml")
        _series_rows(out)


def test_two_runs_racing_for_one_folder(tmp_path):
    args = ["run", *SHORT, *QUIET, "--out", "r"]
    procs = [_popen(args, tmp_path) for _ in range(2)]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    codes = sorted(c for c, _ in results)
    assert codes == [0, 2], results
    loser = next(e for c, e in results if c == 2)
    assert "already holds a run" in loser and "Traceback" not in loser
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    assert _series_rows(tmp_path / "r") == 50


def test_runs_started_together_without_out_get_their_own_folders(tmp_path):
    procs = [_popen(["run", *SHORT, *QUIET], tmp_path) for _ in range(2)]
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    folders = sorted((tmp_path / "runs").iterdir())
    assert len(folders) == 2
    for f in folders:
        assert _series_rows(f) == 50


def _tmpfs(path: Path, size: str) -> bool:
    path.mkdir()
    if os.geteuid() != 0:
        return False
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                       capture_output=True)  # fmt: skip
    return r.returncode == 0


@pytest.mark.parametrize("filler_mib", [7.4, 15.7])  # the disk fills in the run / at once
def test_a_full_disk_is_exit_4_with_whole_outputs(tmp_path, filler_mib):
    from mcap.reader import make_reader
    from rerun.chunk import RrdReader

    disk = tmp_path / "disk"
    if not _tmpfs(disk, "16m"):
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    p = None
    try:
        (disk / "filler").write_bytes(b"\0" * int(filler_mib * 2**20))
        # 3 s: the recordings' blocks of 1000 samples fill the disk in the run
        p = _popen(["run", "--set", "simulation.duration_s=3", "--quiet", "--out",
                    str(disk / "r")], tmp_path)  # fmt: skip
        _, err = p.communicate(timeout=120)
        assert p.returncode == 4, err
        assert "Traceback" not in err
        last = err.strip().splitlines()[-1]
        assert last.startswith("hexapod: error: I/O error while writing the outputs")
        assert "the disk is nearly full" in last and "timeseries.parquet holds whole rows" in last
        out = disk / "r"
        assert json.loads((out / "metrics.json").read_text())["status"] == "io_error"
        rows = _series_rows(out)
        if filler_mib < 10:  # stopped in the run: some rows, recordings closed whole
            assert 0 < rows < 3000
            assert "run.rrd and run.mcap were closed whole and open" in last
            assert json.loads((out / "metrics.json").read_text())["recordings_whole"] is True
            assert sum(c.num_rows for c in RrdReader(out / "run.rrd").stream()) > 0
            with (out / "run.mcap").open("rb") as fh:
                assert sum(1 for _ in make_reader(fh).iter_messages()) > 0
        else:  # refused before the first sample
            assert rows == 0
    finally:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_a_read_only_out_is_refused_before_the_run(tmp_path):
    disk = tmp_path / "ro"
    if not _tmpfs(disk, "1m"):
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
        p = _popen(["run", *SHORT, *QUIET, "--out", str(disk / "r")], tmp_path)
        _, err = p.communicate(timeout=120)
        assert p.returncode == 2 and "not writable" in err and "Traceback" not in err
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_ray_address_is_a_short_error(tmp_path):
    pytest.importorskip("ray")  # without Ray the message is how to install it (test_sweep)
    f = tmp_path / "s.yaml"
    f.write_text(_sweep(**GRID))
    addr = f"127.0.0.1:{_free_port()}"
    out = subprocess.run([*HEXAPOD, "sweep", str(f), "--backend", "ray", "--address", addr,
                          "--connect-timeout", "1"], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)  # fmt: skip
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert f"cannot reach a Ray cluster at {addr}" in out.stderr
    assert not (tmp_path / "runs").exists()


def test_an_address_that_does_not_answer_times_out():
    # a listening socket whose backlog is full: a connect to it gets no answer at all
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen(0)
        port = srv.getsockname()[1]
        fillers = []
        for _ in range(4):
            c = socket.socket()
            c.setblocking(False)
            c.connect_ex(("127.0.0.1", port))
            fillers.append(c)
        time.sleep(0.1)
        try:
            with pytest.raises(bk.BackendError, match=r"no answer within 0.3 s"):
                bk._probe(f"127.0.0.1:{port}", 0.3)
        finally:
            for c in fillers:
                c.close()
    with pytest.raises(bk.BackendError, match="must be 'auto', host:port"):
        bk._probe("ray://", 0.3)


def test_validate_into_a_closed_pipe(tmp_path):
    files = [str(p) for p in sorted((ROOT / "scenarios").glob("*.yaml"))] * 20
    p = subprocess.Popen([*HEXAPOD, "validate", *files], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)  # fmt: skip
    p.stdout.readline()
    p.stdout.close()  # like `| head -1`
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) in (0, 141)
    assert "Traceback" not in err and "BrokenPipe" not in err


def test_mujoco_log_goes_to_the_run_folder_never_the_working_folder(tmp_path, monkeypatch):
    """MuJoCo writes its warnings to MUJOCO_LOG.TXT in the working folder by default."""
    from hexapod.runner import run_to_dir
    from hexapod.sim import SimulationDiverged, simulate

    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    # diverges at once, MuJoCo warns
    stiff = ["robot.body_stiffness_x_N_m=1e12", "simulation.dt_s=1e-4",
             "simulation.duration_s=0.2"]  # fmt: skip
    outcome = run_to_dir(load_scenario(None, stiff), tmp_path / "r", record=False)
    assert outcome.status == "diverged"
    log = (tmp_path / "r" / "MUJOCO_LOG.TXT").read_text()
    assert "WARNING" in log and "unstable" in log
    with pytest.raises(SimulationDiverged):  # the API: no log file at all
        simulate(load_scenario(None, stiff))
    assert list(work.iterdir()) == []
    assert (tmp_path / "r" / "MUJOCO_LOG.TXT").read_text() == log  # the run's log closed
