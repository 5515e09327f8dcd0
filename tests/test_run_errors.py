"""Run errors name their cause (issue 25): masses MuJoCo cannot hold, user laws that return
non-finite numbers, the state that diverged first."""

from __future__ import annotations

import mujoco
import pytest

from hexapod.plant import model
from hexapod.scenario import ScenarioError, scenario_from_dict


def _problems(overrides):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({}, overrides)
    return {p: m for p, _, m in err.value.problems}


def test_mjminval_is_mujocos():
    assert model.MJ_MINVAL == mujoco.mjMINVAL


def test_a_tiny_foot_mass_is_refused_with_the_smallest_allowed_value():
    msg = _problems(["robot.foot_mass_kg=1e-20"])["robot.foot_mass_kg"]
    assert "robot.foot_length_m = 0.1 m" in msg and "mjMINVAL = 1e-15" in msg
    assert "allowed: at least 1.2e-06 kg at this length" in msg
    # that value is MuJoCo's own limit: just above it builds, just below it is refused
    scn = scenario_from_dict({}, [f"robot.foot_mass_kg={1.2e-6 * 1.01}"])
    mujoco.MjModel.from_xml_string(model.build_mjcf(scn))
    assert "robot.foot_mass_kg" in _problems([f"robot.foot_mass_kg={1.2e-6 * 0.99}"])


def test_a_tiny_body_or_link_is_refused_naming_its_field():
    assert "at least 2.02e-12 kg" in _problems(["robot.body_mass_kg=1e-13"])["robot.body_mass_kg"]
    msg = _problems(["robot.shank_length_m=1e-5"])["robot.shank_mass_kg"]
    assert "robot.shank_length_m = 1e-05 m" in msg and "at least 120 kg at this length" in msg
    assert "(or robot.shank_length_m >= 0.00011 m at this mass)" in msg
    scn = scenario_from_dict({}, ["robot.shank_length_m=1.1e-4"])  # the length it names builds
    mujoco.MjModel.from_xml_string(model.build_mjcf(scn))


def test_mujocos_refusal_of_a_body_is_mapped_to_its_fields(monkeypatch):
    from hexapod import scenario as S
    from hexapod.sim import _compile_model

    monkeypatch.setattr(S, "_mass_problems", lambda rob: [])  # as if validation missed it
    scn = scenario_from_dict({}, ["robot.foot_mass_kg=1e-20"])
    with pytest.raises(ValueError, match=r"robot\.foot_mass_kg, robot\.foot_length_m: .*mjMINVAL"):
        _compile_model(scn)
