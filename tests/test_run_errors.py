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


_NAN_SOIL = (
    "import math\nfrom hexapod import laws as L\n\n\n@L.contact_law()\n"
    "def law(leg, point, x, p, out):\n"
    "    out[L.GO_AX] = 0.0\n    out[L.GO_CX] = 0.0\n    out[L.GO_CZ] = 1e5 * x[L.GI_H]\n"
    "    out[L.GO_AZ] = 1e6 * x[L.GI_DEPTH] if leg != 2 or point != 1 else math.nan\n"
)
_NAN_CONTROL = (
    "import math\nfrom hexapod import laws as L\n\n\n@L.control_law()\n"
    "def law(leg, joint, x, p, out):\n"
    "    out[L.CO_A] = 3000.0 * (x[L.CI_QREF] - x[L.CI_Q])\n    out[L.CO_G] = 0.0\n"
    "    out[L.CO_K] = 3000.0\n    out[L.CO_D] = 50.0\n    out[L.CO_VT] = x[L.CI_QDREF]\n"
    "    out[L.CO_LIMITED] = 1.0\n"
    "    if x[L.CI_T] >= 0.05 and leg == 4 and joint == 1:\n        out[L.CO_D] = math.inf\n"
)


def _diverged(tmp_path, source, section, *overrides):
    from hexapod.sim import SimulationDiverged, simulate

    law = tmp_path / "law.py"
    law.write_text(source)
    scn = scenario_from_dict({section: {"law": f"{law}:law"}}, ["simulation.duration_s=0.2",
                                                                *overrides])  # fmt: skip
    with pytest.raises(SimulationDiverged) as err:
        simulate(scn)
    return law, err.value


@pytest.mark.parametrize("loop", ["compiled", "python"])
def test_a_contact_law_returning_nan_is_named_with_leg_point_and_time(tmp_path, loop):
    law, err = _diverged(tmp_path, _NAN_SOIL, "ground", f"simulation.loop={loop}")
    msg = str(err)
    assert f"the contact law {law}:law (ground.law) returned a_z = nan" in msg, msg
    assert "for leg 3 (L3), point toe (index 1)" in msg and "its inputs: x_rel=" in msg
    assert "MuJoCo warning" not in msg and "mjWARN" not in msg
    assert err.t < 0.01 and f"in the step from t = {err.t:.6g} s" in msg  # the first contact


def test_a_control_law_returning_inf_is_named_with_leg_joint_and_time(tmp_path):
    law, err = _diverged(tmp_path, _NAN_CONTROL, "control")
    msg = str(err)
    assert f"the control law {law}:law (control.law) returned d = inf" in msg, msg
    assert "for leg 5 (L5), joint knee (index 1)" in msg
    assert 0.05 <= err.t < 0.0501 and "its inputs: t=0.05" in msg


def test_the_python_loop_names_a_law_that_raises(tmp_path):
    source = _NAN_SOIL.replace("math.nan", "math.log(-1.0)")
    law, err = _diverged(tmp_path, source, "ground", "simulation.loop=python")
    msg = str(err)
    assert f"the contact law {law}:law (ground.law) raised ValueError: math domain error" in msg
    assert f"at {law}, line 10, for leg 3 (L3), point toe" in msg


def test_a_spine_too_stiff_for_the_step_is_named_with_its_link_and_the_stable_step():
    from hexapod.sim import SimulationDiverged, simulate, spine_omega_max

    stiff = ["robot.body_stiffness_x_N_m=1e9", "robot.body_stiffness_z_N_m=1e9"]
    # the shortest step 1e-3 s too: at dt_s / 10 (1e-4 s, below the stable step) the error
    # control resolves the spine instead
    scn = scenario_from_dict({}, [*stiff, "simulation.dt_s=1e-3", "simulation.min_step_s=1e-3",
                                  "simulation.duration_s=0.05"])  # fmt: skip
    with pytest.raises(SimulationDiverged) as err:
        simulate(scn)
    msg = str(err.value)
    assert "the spine link between segments 3 and 4 (spine_3_4_z) stretched" in msg, msg
    assert err.value.t == pytest.approx(0.004) and "(bound 0.5 m)" in msg
    assert "MuJoCo warning" not in msg and "deep in the soil" not in msg
    h_max = 2 / spine_omega_max(scn.robot, 1e9)
    assert h_max == pytest.approx(1.16e-4, rel=0.01)
    assert "robot.body_stiffness_z_N_m = 1e+09 N/m is too stiff for steps of 0.001 s" in msg
    assert f"stable only for steps below about {h_max:.3g} s" in msg


def test_the_stable_step_of_the_spine_is_where_it_stops_diverging():
    # 2 / omega of the spine (1.16e-4 s at 1e9 N/m): a fixed step just below it walks, one
    # above it diverges on the spine
    from hexapod.sim import SimulationDiverged, simulate

    base = ["robot.body_stiffness_x_N_m=1e9", "robot.body_stiffness_z_N_m=1e9",
            "simulation.stepping=fixed", "simulation.duration_s=0.02"]  # fmt: skip
    simulate(scenario_from_dict({}, [*base, "simulation.dt_s=1e-4"]))
    with pytest.raises(SimulationDiverged, match="spine"):
        simulate(scenario_from_dict({}, [*base, "simulation.dt_s=1.25e-4"]))


def test_a_foot_sunk_into_the_soil_is_named_with_its_leg_and_point(tmp_path):
    # a soil that never pushes: the robot falls through it
    source = _NAN_SOIL.replace("1e6 * x[L.GI_DEPTH] if leg != 2 or point != 1 else math.nan", "0.0")
    _, err = _diverged(tmp_path, source, "ground", "simulation.duration_s=0.3")
    msg = str(err)
    assert " m deep in the soil at t = " in msg and "(bound 0.05 m)" in msg, msg
    assert "the soil cannot carry the robot" in msg
    assert msg.split(": ", 1)[1].startswith(("the heel of leg ", "the toe of leg "))
    assert 0.09 < err.t < 0.2  # free fall by 5 cm: 0.1 s


def test_the_bounds_check_visits_each_spine_link_of_the_model_once():
    """The divergence check's spine links (loop.spine_partner) are the model's tendons
    (model.spine_links), each once, for every leg count."""
    from hexapod.plant import loop
    from hexapod.plant.model import spine_links

    partner = loop.spine_partner.py_func
    for n in range(2, 13, 2):
        pairs = [(i, partner(i, s, n)) for i in range(n) for s in (1, 2)]
        pairs = [(i, j) for i, j in pairs if j >= 0]
        assert sorted(pairs) == sorted(spine_links(n)), n
        assert len(pairs) == len(set(pairs))
