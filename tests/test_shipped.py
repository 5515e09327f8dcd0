"""Every shipped scenario validates in full and walks (short smoke run)."""

from __future__ import annotations

import runpy
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml

from hexapod.scenario import Scenario, json_schema, load_scenario, paper_scenarios
from hexapod.sim import simulate

SCENARIOS = sorted((Path(__file__).resolve().parents[1] / "scenarios").glob("*.yaml"))
README = (Path(__file__).resolve().parents[1] / "scenarios" / "README.md").read_text()
TABLE = runpy.run_path(str(Path(__file__).resolve().parents[1] / "scripts" / "scenario_table.py"))


def test_the_expected_scenarios_are_shipped():
    names = {p.stem for p in SCENARIOS}
    gaits = {f"gait_{g}" for g in ("wave", "backward_wave", "equal_phase_half_cycle",
                                   "backward_equal_phase_half_cycle", "equal_phase_full_cycle",
                                   "backward_equal_phase_full_cycle")}  # fmt: skip
    assert {"paper_motor_ankle", "paper_passive_ankle", "toe_tip_walking", "heel_walking",
            "plain_pd", "soft_ground", "quadruped"} | gaits <= names  # fmt: skip


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_shipped_scenario_validates_documents_and_walks(path):
    scn = load_scenario(path, check_plan=True)  # full validation, plan reach included
    assert f"`{path.name}`" in README, "describe it in scenarios/README.md"
    raw = yaml.safe_load(path.read_text())
    jsonschema.validate(raw, json_schema())  # the exported schema accepts it
    res = simulate(load_scenario(path, [f"simulation.duration_s={TABLE['DURATION_S']}"]))
    m = res.metrics
    assert m["status"] == "ok"
    # it walks along its plan: the hips stay within a few cm of eq. (1) (plain PD, without
    # the force loop, lags most: 5 cm in x)
    assert m["hip_error_rms_x_m"] < 0.06 and m["hip_error_rms_z_m"] < 0.05
    window = m["window_s"][1] - m["window_s"][0]
    assert m["distance_m"] == pytest.approx(window * scn.locomotion.speed_m_s, rel=0.25)
    assert np.isfinite(res.data).all()
    # the README's figures are this run's (regenerate: python scripts/scenario_table.py)
    row = next(r for line in README.splitlines()
               if (r := TABLE["ROW"].match(line)) and r["file"] == path.name)  # fmt: skip
    assert (row["e"].strip(), row["z"].strip()) == TABLE["cells"](m), path.name


def test_paper_files_spell_out_the_builtin_paper_cases():
    motor, passive = paper_scenarios()
    root = SCENARIOS[0].parent
    assert load_scenario(root / "paper_motor_ankle.yaml") == motor
    assert load_scenario(root / "paper_passive_ankle.yaml") == passive
    assert motor.model_dump(exclude={"name"}) == Scenario().model_dump(exclude={"name"})


def test_schema_rejects_a_typo():
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"locomotion": {"dutyfactor": 0.5}}, json_schema())
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"ankle": {"mode": "spring"}}, json_schema())


ROOT = Path(__file__).resolve().parents[1]
SHIPPED_STUDIES = sorted([*(ROOT / "sweeps").glob("*.yaml"),
                          *(ROOT / "optimizations").glob("*.yaml")])  # fmt: skip


def test_every_file_the_readme_names_is_shipped():
    import re

    text = (ROOT / "README.md").read_text()
    named = set(
        re.findall(r"\b((?:scenarios|sweeps|optimizations|examples)/[\w./-]*\.(?:yaml|py))", text)
    )
    assert len(named) >= 5  # the pattern still finds the README's files
    missing = sorted(p for p in named if not (ROOT / p).is_file())
    assert not missing, f"the README names files that are not shipped: {missing}"


def test_the_readme_yaml_examples_are_the_shipped_files():
    """A README block headed ``# e.g. <file>`` shows that file's settings."""
    import re

    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```yaml\n# e\.g\. (\S+?):[^\n]*\n(.*?)```", text, re.S)
    assert blocks
    for name, body in blocks:
        assert yaml.safe_load(body) == yaml.safe_load((ROOT / name).read_text()), name


@pytest.mark.parametrize("path", SHIPPED_STUDIES, ids=lambda p: p.stem)
def test_shipped_study_files_load(path):
    from hexapod.studies.optimize import load_optimization
    from hexapod.studies.sweep import expand, load_sweep

    if path.parent.name == "sweeps":
        runs = expand(load_sweep(path))
        assert len(runs) >= 2 and len({r.key for r in runs}) == len(runs)
    else:
        assert load_optimization(path).variables
