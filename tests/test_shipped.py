"""Every shipped scenario validates in full and walks (short smoke run)."""

from __future__ import annotations

from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml

from hexapod.scenario import Scenario, json_schema, load_scenario, paper_scenarios
from hexapod.sim import simulate

SCENARIOS = sorted((Path(__file__).resolve().parents[1] / "scenarios").glob("*.yaml"))
README = (Path(__file__).resolve().parents[1] / "scenarios" / "README.md").read_text()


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
    res = simulate(load_scenario(path, ["simulation.duration_s=0.3", "simulation.dt_s=2e-5"]))
    m = res.metrics
    assert m["status"] == "ok"
    # it walks along its plan: the hips stay within a few cm of eq. (1)
    assert m["hip_error_rms_x_m"] < 0.03 and m["hip_error_rms_z_m"] < 0.05
    assert m["distance_m"] == pytest.approx(0.3 * scn.locomotion.speed_m_s, rel=0.25)
    assert np.isfinite(res.data).all()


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
