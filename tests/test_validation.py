"""Bad scenarios: one test per kind of mistake, each reported with path, value, allowed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod.scenario import ScenarioError, load_scenario, scenario_from_dict


def _problems(tmp_path, text, **kw):
    f = tmp_path / "s.yaml"
    f.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(f, **kw)
    return {p: (v, m) for p, v, m in err.value.problems}


def test_unknown_key_top_level_and_nested(tmp_path):
    probs = _problems(tmp_path, "robott: {legs: 6}\nlocomotion: {dutyfactor: 0.5}\n")
    top, nested = probs["robott"][1], probs["locomotion.dutyfactor"][1]
    assert top.startswith("unknown key 'robott'; allowed: name, robot, locomotion")
    assert top.endswith("did you mean 'robot'?")
    assert "allowed: gait, phases, duty_factor," in nested
    assert nested.endswith("did you mean 'duty_factor'?")


def test_wrong_type(tmp_path):
    probs = _problems(tmp_path, "robot: {legs: six}\ncontrol: {kp: 100}\n")
    assert probs["robot.legs"][0] == "six" and "integer" in probs["robot.legs"][1]
    assert "control.kp" in probs


def test_out_of_range(tmp_path):
    probs = _problems(tmp_path, "locomotion: {duty_factor: 1.2}\nrobot: {thigh_length_m: 0}\n"
                                "simulation: {dt_s: -1e-5}\n")  # fmt: skip
    assert probs["locomotion.duty_factor"] == (1.2, "Input should be less than 1")
    assert "greater than 0" in probs["robot.thigh_length_m"][1]
    assert "greater than or equal to 0.00000001" in probs["simulation.dt_s"][1]


def test_unknown_choice_lists_the_allowed_values(tmp_path):
    probs = _problems(tmp_path, "locomotion: {gait: tripod}\n")
    assert "'wave'" in probs["locomotion.gait"][1]
    assert "'backward_equal_phase_full_cycle'" in probs["locomotion.gait"][1]


def test_tripod_is_answered_with_the_gait_that_gives_it(tmp_path):
    import re

    import numpy as np

    from hexapod.planner import gait_phases

    msg = _problems(tmp_path, "locomotion: {gait: Tripod}\n")["locomotion.gait"][1]
    assert "the tripod gait is gait: wave with locomotion.duty_factor: 0.5 (the default" in msg
    assert scenario_from_dict({}).locomotion.duty_factor == 0.5
    # the hint's groups and phases are the wave gait's at beta = 1/2
    phases = gait_phases("wave", 0.5, 6)
    assert set(np.flatnonzero(phases == 0) + 1) == {1, 4, 5}
    assert set(np.flatnonzero(phases == 0.5) + 1) == {2, 3, 6}
    given = [float(x) for x in re.search(r"locomotion.phases: \[([^]]*)\]", msg)[1].split(",")]
    assert given == list(phases)
    assert "tripod" not in _problems(tmp_path, "locomotion: {gait: gallop}\n")["locomotion.gait"][1]


def test_inconsistent_combinations(tmp_path):
    probs = _problems(tmp_path, "locomotion: {phases: [0, 0.5]}\nsimulation: {dt_s: 3e-4}\n")
    assert "one per leg" in probs["locomotion.phases"][1]
    assert "whole number of physics steps" in probs["output.rate_hz"][1]


def test_pose_out_of_reach(tmp_path):
    probs = _problems(tmp_path, "locomotion: {body_height_m: 0.99}\n", check_plan=True)
    assert "out of reach: leg" in probs["locomotion"][1]


def test_bad_base(tmp_path):
    assert "no such scenario file" in _problems(tmp_path, "base: nothere.yaml\n")["base"][1]
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    with pytest.raises(ScenarioError, match="circular"):
        load_scenario(tmp_path / "a.yaml")


def test_not_yaml_or_not_a_mapping(tmp_path):
    assert "not valid YAML" in _problems(tmp_path, "robot: {legs: [\n")["file"][1]
    assert "mapping" in _problems(tmp_path, "- 1\n- 2\n")["file"][1]


def test_base_inherits_and_overrides_section_by_section(tmp_path):
    (tmp_path / "base.yaml").write_text("name: parent\nrobot: {legs: 8, body_mass_kg: 100}\n")
    (tmp_path / "child.yaml").write_text("base: base.yaml\nrobot: {legs: 4}\n")
    scn = load_scenario(tmp_path / "child.yaml")
    assert scn.robot.legs == 4 and scn.robot.body_mass_kg == 100 and scn.name == "child"


def test_cli_validate_reports_every_file(tmp_path):
    good, bad = tmp_path / "good.yaml", tmp_path / "bad.yaml"
    good.write_text("ankle: {mode: passive}\n")
    bad.write_text("ankle: {mode: spring}\nlocomotion: {duty_factor: 2}\n")
    out = subprocess.run([sys.executable, "-m", "hexapod.cli", "validate", str(good), str(bad)],
                         capture_output=True, text=True)  # fmt: skip
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert f"{good}: ok" in out.stdout
    assert "ankle.mode" in out.stderr and "locomotion.duty_factor" in out.stderr


@settings(max_examples=100, deadline=None)
@given(
    value=st.floats(1e-3, 10.0, allow_nan=False),
    key=st.sampled_from(
        ["locomotion.step_length_m", "robot.body_mass_kg", "ankle.stiffness_Nm_rad"]
    ),
)
def test_set_overrides_parse_any_float_spelling(value, key):
    for text in (repr(value), f"{value:e}", f"{value:.17g}"):
        scn = scenario_from_dict({}, [f"{key}={text}"])
        section, name = key.split(".")
        assert getattr(getattr(scn, section), name) == pytest.approx(float(text), rel=1e-15)


# -- duplicate keys ------------------------------------------------------------------------


def test_duplicate_key_is_refused_with_its_path_and_lines(tmp_path):
    probs = _problems(tmp_path, "name: d\nsimulation:\n  duration_s: 2\n  duration_s: 3\n")
    assert list(probs) == ["simulation.duration_s"]
    assert probs["simulation.duration_s"][1] == (
        "duplicate key at line 4 (first at line 3): a key may appear once in a mapping"
    )


def test_duplicate_keys_compare_as_values_merge_keys_may_be_overridden():
    from hexapod.safeyaml import DuplicateKeyError, load_text

    with pytest.raises(DuplicateKeyError) as err:
        load_text("a:\n  - {x: 1}\n  - {x: 1, y: 2, 'y': 3}\n")
    assert (err.value.path, err.value.line, err.value.first_line) == ("a[1].y", 3, 3)
    assert "column 18 (first at column 12)" in str(err.value)
    with pytest.raises(DuplicateKeyError, match=r"^0x1: duplicate key at line 2"):
        load_text("1: a\n0x1: b\n")
    # a merge key's values are defaults: overriding one is not a duplicate
    assert load_text("b: &b {x: 1}\nd:\n  <<: *b\n  x: 2\n") == {"b": {"x": 1}, "d": {"x": 2}}
    # the same mapping reached twice through an alias is fine
    assert load_text("b: &b {x: 1}\nc: *b\n") == {"b": {"x": 1}, "c": {"x": 1}}
    # `<<` itself once: a second one was dropped silently; a list merges several
    with pytest.raises(DuplicateKeyError, match=r"^d\.<<: duplicate key"):
        load_text("a: &a {x: 1}\nb: &b {y: 2}\nd: {<<: *a, <<: *b}\n")
    assert load_text("a: &a {x: 1}\nb: &b {y: 2}\nd: {<<: [*a, *b]}\n")["d"] == {"x": 1, "y": 2}


def test_duplicate_keys_in_sweep_optimisation_and_set_values(tmp_path):
    from hexapod.studies.optimize import OptimizationError, load_optimization
    from hexapod.studies.sweep import SweepError, load_sweep

    f = tmp_path / "w.yaml"
    f.write_text("grid:\n  ankle.stiffness_Nm_rad: [0, 1]\n  ankle.stiffness_Nm_rad: [2]\n")
    for load, error in ((load_sweep, SweepError), (load_optimization, OptimizationError)):
        with pytest.raises(error) as err:
            load(f)
        assert err.value.problems[0][0] == "grid.ankle.stiffness_Nm_rad"
        assert str(f) in str(err.value) and "line 3 (first at line 2)" in str(err.value)
    with pytest.raises(ScenarioError, match="duplicate key at line 1"):
        scenario_from_dict({}, ["simulation={duration_s: 1, duration_s: 2}"])


def test_cli_duplicate_key_exit_2_names_file_key_and_line(tmp_path):
    f = tmp_path / "dup.yaml"
    f.write_text("simulation:\n  duration_s: 2\n  duration_s: 3\n")
    out = subprocess.run([sys.executable, "-m", "hexapod.cli", "validate", str(f)],
                         capture_output=True, text=True)  # fmt: skip
    assert out.returncode == 2 and "Traceback" not in out.stderr and out.stdout == ""
    assert f"invalid scenario {f}:\n  simulation.duration_s: duplicate key at line 3" in out.stderr


# -- a mistake in a base: file is reported under that file's name -------------------------


def test_problem_in_a_base_file_names_that_file(tmp_path):
    (tmp_path / "typo.yaml").write_text("simulation: {duraton_s: 2}\n")
    (tmp_path / "mid.yaml").write_text("base: typo.yaml\nlocomotion: {duty_factor: 2}\n")
    child = tmp_path / "child.yaml"
    child.write_text("base: mid.yaml\nrobot: {legs: 3}\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(child)
    typo, mid = tmp_path / "typo.yaml", tmp_path / "mid.yaml"
    by_path = {p: s for (p, _, _), s in zip(err.value.problems, err.value.sources, strict=True)}
    assert by_path == {
        "robot.legs": str(child),
        "locomotion.duty_factor": f"{mid} (base of {child})",
        "simulation.duraton_s": f"{typo} (base of {mid}, base of {child})",
    }
    text = str(err.value)
    assert f"invalid scenario {child}:\n  robot.legs: " in text
    assert f"invalid scenario {mid} (base of {child}):\n  locomotion.duty_factor: " in text
    assert f"invalid scenario {typo} (base of {mid}, base of {child}):\n  simulation." in text


def test_child_value_and_set_override_are_the_childs(tmp_path):
    (tmp_path / "b.yaml").write_text("simulation: {duration_s: 2}\n")
    child = tmp_path / "c.yaml"
    child.write_text("base: b.yaml\nlocomotion: {duty_factor: 0.6}\n")
    with pytest.raises(ScenarioError) as err:  # the value that is wrong came from --set
        load_scenario(child, ["simulation.duration_s=-1"])
    assert err.value.sources == [str(child)]
    (tmp_path / "b.yaml").write_text("simulation: {duration_s: -1}\n")
    child.write_text("base: b.yaml\nsimulation: {duration_s: -2}\n")  # the child's wins
    with pytest.raises(ScenarioError) as err:
        load_scenario(child)
    assert err.value.sources == [str(child)] and err.value.problems[0][1] == -2
    # an indexed --set value is the command's too (it was blamed on the base that set the
    # list), a wrong element of the base's list the base's
    (tmp_path / "b.yaml").write_text("control: {kp: [8000, 500, 100]}\n")
    child.write_text("base: b.yaml\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(child, ["control.kp[0]=-1"])
    assert [q for q, _, _ in err.value.problems] == ["control.kp[0]"]
    assert err.value.sources == [str(child)]
    (tmp_path / "b.yaml").write_text("control: {kp: [8000, -5, 100]}\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(child, ["control.kp[0]=7000"])
    assert [q for q, _, _ in err.value.problems] == ["control.kp[1]"]
    assert err.value.sources == [f"{tmp_path / 'b.yaml'} (base of {child})"]


def test_unreadable_base_names_the_base_a_missing_one_its_child(tmp_path):
    (tmp_path / "dup.yaml").write_text("robot:\n  legs: 4\n  legs: 6\n")
    (tmp_path / "c.yaml").write_text("base: dup.yaml\n")
    (tmp_path / "m.yaml").write_text("base: nothere.yaml\n")
    (tmp_path / "d.yaml").write_text("base: m.yaml\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(tmp_path / "c.yaml")
    assert err.value.source == f"{tmp_path / 'dup.yaml'} (base of {tmp_path / 'c.yaml'})"
    assert err.value.problems[0][0] == "robot.legs"
    with pytest.raises(ScenarioError) as err:
        load_scenario(tmp_path / "d.yaml")
    assert err.value.source == f"{tmp_path / 'm.yaml'} (base of {tmp_path / 'd.yaml'})"
    assert err.value.problems[0][2] == "no such scenario file"


def test_sweep_with_a_bad_base_names_the_base(tmp_path):
    from hexapod.studies.sweep import SweepError, load_sweep

    (tmp_path / "typo.yaml").write_text("simulation: {duraton_s: 2}\n")
    f = tmp_path / "s.yaml"
    f.write_text("base: typo.yaml\ngrid:\n  ankle.stiffness_Nm_rad: [0, 1]\n")
    with pytest.raises(SweepError) as err:
        load_sweep(f)
    assert err.value.problems[0][0] == f"base {tmp_path / 'typo.yaml'}: simulation.duraton_s"


def test_cli_validate_names_the_base_file_with_the_mistake(tmp_path):
    (tmp_path / "typo.yaml").write_text("simulation: {duraton_s: 2}\n")
    (tmp_path / "child.yaml").write_text("base: typo.yaml\n")
    out = subprocess.run([sys.executable, "-m", "hexapod.cli", "validate", "child.yaml"],
                         capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.startswith("child.yaml: invalid scenario typo.yaml (base of child.yaml):\n"
                                 "  simulation.duraton_s: unknown key 'duraton_s'")  # fmt: skip


# -- the out-of-reach message gives the distance, the bound and by how much ---------------


def _reach_message(overrides):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({}, overrides, check_plan=True)
    return err.value.problems[0][2]


def test_out_of_reach_gives_the_distance_the_bound_and_the_excess():
    import math
    import re

    from hexapod.planner import PLAN_FIELDS, MotionPlan
    from hexapod.plant.model import hip_layout

    over = ["locomotion.body_height_m=1.5"]  # thigh + shank = 1 m: the hip 1.5 m above the toe
    msg = _reach_message(over)
    m = re.search(r"the hip-ankle distance reaches ([\d.]+) m, ([\d.]+) m beyond "
                  r"L_i1 \+ L_i2 = ([\d.]+) m, the farthest", msg)  # fmt: skip
    d, beyond, bound = map(float, m.groups())
    scn = scenario_from_dict({}, over)
    assert bound == scn.robot.thigh_length_m + scn.robot.shank_length_m == 1.0
    assert d == pytest.approx(bound + beyond, abs=1e-4)
    # in support the toe is on the ground (flat foot): the ankle 1.5 m below the hip
    assert 1.5 <= d <= math.hypot(1.5, scn.locomotion.step_length_m + scn.robot.foot_length_m)
    rob = scn.robot
    plan = MotionPlan.from_scenario(scn, hip_layout(rob.legs, rob.stroke_pitch_m,
                                                    rob.lateral_offset_m)[:, 0])  # fmt: skip
    times = np.linspace(0, plan.cycle_s, 2001)
    worst = plan.over(times)[:, :, PLAN_FIELDS.index("reach_excess")].max()
    assert beyond == pytest.approx(worst, abs=1e-4)
    # folded too far: the inner bound |L_i1 - L_i2|
    over = ["robot.thigh_length_m=0.9", "robot.shank_length_m=0.1",
            "locomotion.body_height_m=0.3", "locomotion.step_length_m=0.1"]  # fmt: skip
    m = re.search(r"the hip-ankle distance falls to ([\d.]+) m, ([\d.]+) m below "
                  r"\|L_i1 - L_i2\| = ([\d.]+) m, the nearest", _reach_message(over))  # fmt: skip
    d, below, bound = map(float, m.groups())
    assert bound == 0.8 and d == pytest.approx(bound - below, abs=1e-4) and d < 0.8


def test_a_renamed_key_is_refused_with_its_new_name_and_value(tmp_path):
    """Scenario files of the first release (control.mode) name what the key became."""
    got = _problems(tmp_path, "control:\n  mode: pd\n")
    assert got["control.mode"][1] == (
        "renamed to control.law (mode: pd -> law: pd), on 2026-12-15 (dec09d5)"
    )
    with pytest.raises(ScenarioError) as err:  # --set, a value the table does not know
        scenario_from_dict({}, ["control.mode=fast"])
    assert err.value.problems[0][2].startswith(
        "renamed to control.law (mode: cascade -> law: cascade, mode: pd -> law: pd)"
    )
    # a sweep's or an optimisation's parameter path says it too
    sweep = tmp_path / "sw.yaml"
    sweep.write_text("grid:\n  control.mode: [pd, cascade]\n")
    from hexapod.studies.sweep import SweepError, load_sweep

    with pytest.raises(SweepError, match=r"control\.mode: renamed to control\.law"):
        load_sweep(sweep)


def test_the_rename_table_maps_old_keys_to_fields_that_exist():
    from hexapod.scenario import RENAMED_KEYS, allowed_keys

    for old, r in RENAMED_KEYS.items():
        section, key = old.rsplit(".", 1) if "." in old else ("", old)
        loc = tuple(section.split(".")) if section else ()
        assert key not in allowed_keys(loc), old  # still refused, never silently accepted
        if r.new is not None:
            new_section, new_key = r.new.rsplit(".", 1)
            assert new_key in allowed_keys(tuple(new_section.split("."))), r.new
            for value in r.values.values():  # the translated values are valid
                scenario_from_dict({new_section: {new_key: value}})


def test_a_missing_scenario_file_names_the_nearest_ones(tmp_path, monkeypatch):
    (tmp_path / "soft_ground_2.yaml").write_text("{}\n")
    monkeypatch.chdir(tmp_path.parent)  # no scenarios/ folder here: the file's own folder
    with pytest.raises(ScenarioError) as err:
        load_scenario(tmp_path / "soft_grund_2.yaml")
    assert err.value.problems[0][2] == (
        f"no such scenario file; nearest: {tmp_path / 'soft_ground_2.yaml'}"
    )
    shipped = tmp_path / "scenarios"
    shipped.mkdir()
    (shipped / "gait_wave.yaml").write_text("{}\n")
    (shipped / "plain_pd.yaml").write_text("{}\n")
    monkeypatch.chdir(tmp_path)  # and scenarios/ of the working directory
    with pytest.raises(ScenarioError) as err:
        load_scenario("elsewhere/gait_wav.yml")
    assert err.value.problems[0][2] == (
        f"no such scenario file; nearest: {Path('scenarios') / 'gait_wave.yaml'}"
    )


def test_validate_names_the_control_and_the_contact_law(tmp_path, monkeypatch, capsys):
    """A custom ground law is named as the control law is (issue 25, 6c)."""
    from hexapod.cli import main

    repo = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(repo)
    files = ["examples/laws/hunt_crossley.yaml", "examples/laws/impedance.yaml"]
    assert main(["validate", *files]) == 0
    lines = [x for x in capsys.readouterr().out.splitlines() if ": ok (" in x]  # (and the
    # compile lines of the user laws, after each)
    assert ("control law cascade, contact law examples/laws/hunt_crossley.py:law (user), 4 s)"
            in lines[0])  # fmt: skip
    assert "control law examples/laws/impedance.py:law (user), contact law paper, 4 s)" in lines[1]


@settings(max_examples=300, deadline=None)
@given(name=st.text(min_size=1, max_size=20))
def test_the_schemas_name_pattern_states_the_name_rule(name):
    """`hexapod schema`'s pattern (editors, validators) accepts every name the scenario
    accepts, and for ASCII names exactly those; it compiles in Python's ``re`` (the
    jsonschema package's) and in the Rust regex engine of pydantic alike."""
    import re
    import unicodedata

    from pydantic import TypeAdapter, ValidationError
    from pydantic import constr as pattern_of

    from hexapod.scenario import NAME_PATTERN, name_problem

    name = unicodedata.normalize("NFC", name)
    try:
        TypeAdapter(pattern_of(pattern=NAME_PATTERN)).validate_python(name)  # Rust regex
        matches = True
    except ValidationError:
        matches = False
    python = re.search(NAME_PATTERN, name) is not None  # as the jsonschema package reads it
    ok = name_problem(name) is None
    if ok:  # never refuses a valid name, in either engine
        assert matches and python, name
    if name.isascii():  # and for ASCII it is the rule (Python's `$` also matches before a
        assert matches == ok, name  # final newline, which the scenario itself refuses)
        assert python == ok or name.endswith("\n"), name
