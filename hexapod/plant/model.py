"""MJCF of the planar n-leg robot, generated from a scenario (Table 1 by default).

Structure, per leg i (names ``L<i>_...``, i = 1..n):
- body segment ``L<i>_segment`` of mass M_b / n with slide joints ``L<i>_body_x`` and
  ``L<i>_body_z`` (world axes; qpos = displacement along x from the nominal layout and the
  absolute height along z). The segment origin is the hip.
- hinges ``L<i>_hip``, ``L<i>_knee``, ``L<i>_ankle`` about the lateral axis (axis 0 -1 0:
  positive angle swings a downward link forward), see :mod:`hexapod.planner.kinematics`.
- links ``L<i>_thigh``, ``L<i>_shank``, ``L<i>_foot``: uniform slender rods (inertia
  m L^2 / 12 about the centre); sites ``L<i>_heel`` (at the ankle) and ``L<i>_toe``.
- motors ``L<i>_hip``, ``L<i>_knee``, ``L<i>_ankle`` (gear 1, unlimited: saturation eq. (7)
  is applied by the controller, so the metrics see the applied torque).
- eq. (9) intersegment spring-dashpots as fixed tendons ``spine_<a>_<b>_x`` / ``_z`` on the
  difference of the two segments' slide coordinates (rest length 0: the nominal layout),
  between ladder neighbours (the two legs of a pair; consecutive legs of a side).

MuJoCo's own contacts are off (flag and contype/conaffinity): the soil of eq. (10)-(11)
is the only contact (:mod:`hexapod.plant.soil`). Layout: legs 1-2 the front pair at
x = +S_P (n = 6), odd legs left (+y), even legs right (-y).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np

INERTIA_EPS = 1e-6  # relative axial inertia of a slender rod (no dof turns about it)
SEGMENT_HALF_SIZE = (0.15, 0.08, 0.05)  # drawing only [m]
LINK_RADIUS = 0.02  # drawing only [m]


def _f(x: float) -> str:
    return f"{float(x):.12g}"


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def xml_comment(text: str) -> str:
    """``<!-- text -->`` with ``text`` made safe for a comment: no ``--`` (which XML forbids
    inside a comment, and whose ``-->`` would end it), no trailing ``-``, no markup or control
    characters. The scenario name is a slug already; this holds for any text."""
    text = re.sub(r"[^\x20-\x7e]", "?", text).replace("<", "(").replace(">", ")")
    while "--" in text:
        text = text.replace("--", "- -")
    return f"<!-- {text.rstrip('-')} -->\n"


def hip_layout(legs: int, stroke_pitch_m: float, lateral_offset_m: float) -> np.ndarray:
    """Nominal hip (x, y) of each leg [m]: pairs S_P apart, centred on x = 0."""
    pairs = legs // 2
    xy = np.empty((legs, 2))
    for i in range(legs):
        pair = i // 2
        xy[i, 0] = ((pairs - 1) / 2.0 - pair) * stroke_pitch_m
        xy[i, 1] = lateral_offset_m if i % 2 == 0 else -lateral_offset_m
    return xy


def spine_links(legs: int) -> list[tuple[int, int]]:
    """Ladder adjacency of eq. (9), 0-based leg indices: pairs, then each side front to rear."""
    links = [(2 * m, 2 * m + 1) for m in range(legs // 2)]
    links += [(i, i + 2) for i in range(legs - 2)]
    return sorted(links, key=lambda ab: (ab[0], ab[1]))


#: MuJoCo's mjMINVAL: every moving body's mass and each of its principal inertias must be at
#: least this (kg, kg m^2), or the model does not compile (tests/test_validation.py checks it
#: against ``mujoco.mjMINVAL``).
MJ_MINVAL = 1e-15


def smallest_masses(robot) -> dict[str, tuple[float, str]]:
    """The smallest mass [kg] MuJoCo accepts for each body of ``robot`` (a
    :class:`~hexapod.scenario.Robot`) at its lengths, by field, with the length field it
    depends on (or ''): its mass and each principal inertia at least :data:`MJ_MINVAL`. A
    rod's least inertia is its axial INERTIA_EPS m L^2 / 12 (:func:`_rod_inertial`); a body
    segment's the box's m (b^2 + c^2) / 3 of :data:`SEGMENT_HALF_SIZE`, the segment holding
    M_b / n."""
    a, b, c = SEGMENT_HALF_SIZE
    box = min(b * b + c * c, a * a + c * c, a * a + b * b) / 3.0
    out = {"body_mass_kg": (robot.legs * MJ_MINVAL / min(1.0, box), "")}
    for part in ("thigh", "shank", "foot"):
        length = getattr(robot, f"{part}_length_m")
        rod = INERTIA_EPS * length * length / 12.0
        out[f"{part}_mass_kg"] = (MJ_MINVAL / min(1.0, rod), f"{part}_length_m")
    return out


def _rod_inertial(parent, mass, length, axis):
    """Uniform rod of ``length`` along ``axis`` ('x' or 'z') starting at the body origin."""
    i = mass * length * length / 12.0
    if axis == "z":
        pos, diag = (0.0, 0.0, -length / 2.0), (i, i, INERTIA_EPS * i)
    else:
        pos, diag = (length / 2.0, 0.0, 0.0), (INERTIA_EPS * i, i, i)
    ET.SubElement(parent, "inertial", pos=_v(*pos), mass=_f(mass), diaginertia=_v(*diag))


def home_qpos(scenario) -> np.ndarray:
    """qpos of the planned pose at t = 0 (the run's initial state), in MuJoCo's dof order."""
    from hexapod.planner import MotionPlan

    rob = scenario.robot
    plan = MotionPlan.from_scenario(
        scenario, hip_layout(rob.legs, rob.stroke_pitch_m, rob.lateral_offset_m)[:, 0]
    ).at(0.0)
    qpos = np.zeros((rob.legs, 5))
    qpos[:, 1] = plan[:, 1]  # body_z: absolute hip height; body_x: 0 (nominal layout)
    qpos[:, 2:5] = plan[:, 8:11]
    return qpos.ravel()


def build_mjcf(scenario) -> str:
    """The MJCF (robot, visual floor, light, ``home`` keyframe) of ``scenario``."""
    rob = scenario.robot
    n = rob.legs
    l1, l2, l3 = rob.thigh_length_m, rob.shank_length_m, rob.foot_length_m
    m_seg = rob.body_mass_kg / n

    root = ET.Element("mujoco", model="hexapod")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    opt = ET.SubElement(
        root, "option", timestep=_f(scenario.simulation.dt_s), integrator="Euler",
        gravity=_v(0, 0, -rob.gravity_m_s2),
    )  # fmt: skip
    ET.SubElement(opt, "flag", contact="disable")
    vis = ET.SubElement(root, "visual")
    ET.SubElement(vis, "global", azimuth="90", elevation="-15")
    ET.SubElement(vis, "headlight", diffuse="0.6 0.6 0.6", ambient="0.3 0.3 0.3")

    default = ET.SubElement(ET.SubElement(root, "default"), "default", attrib={"class": "hexapod"})
    ET.SubElement(default, "joint", damping="0", armature="0", limited="false")
    ET.SubElement(default, "geom", contype="0", conaffinity="0", density="0", group="1")
    ET.SubElement(default, "site", size="0.015", group="2")
    for cls, attrs in {
        "slide_x": {"type": "slide", "axis": "1 0 0"},
        "slide_z": {"type": "slide", "axis": "0 0 1"},
        "hinge": {"type": "hinge", "axis": "0 -1 0"},
    }.items():
        d = ET.SubElement(default, "default", attrib={"class": cls})
        ET.SubElement(d, "joint", **attrs)
    d = ET.SubElement(default, "default", attrib={"class": "link"})
    ET.SubElement(d, "geom", type="capsule", size=_f(LINK_RADIUS), rgba="0.3 0.45 0.7 1")
    d = ET.SubElement(default, "default", attrib={"class": "segment"})
    ET.SubElement(d, "geom", type="box", size=_v(*SEGMENT_HALF_SIZE), rgba="0.7 0.7 0.72 1")
    d = ET.SubElement(default, "default", attrib={"class": "motor"})
    ET.SubElement(d, "motor", gear="1")

    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "texture", name="grid", type="2d", builtin="checker", width="512",
                  height="512", rgb1="0.55 0.45 0.35", rgb2="0.5 0.4 0.3")  # fmt: skip
    ET.SubElement(asset, "material", name="soil", texture="grid", texrepeat="8 8")

    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", pos="0 0 4", dir="0 0 -1", directional="true")
    ET.SubElement(world, "geom", name="ground", type="plane", size="50 3 0.1", pos="20 0 0",
                  material="soil", contype="0", conaffinity="0")  # fmt: skip

    layout = hip_layout(n, rob.stroke_pitch_m, rob.lateral_offset_m)
    for i in range(n):
        p = f"L{i + 1}_"
        pos = _v(layout[i, 0], layout[i, 1], 0)
        seg = ET.SubElement(world, "body", name=p + "segment", pos=pos, childclass="hexapod")
        ET.SubElement(seg, "joint", name=p + "body_x", attrib={"class": "slide_x"})
        ET.SubElement(seg, "joint", name=p + "body_z", attrib={"class": "slide_z"})
        a, b, c = SEGMENT_HALF_SIZE
        ET.SubElement(seg, "inertial", pos="0 0 0", mass=_f(m_seg),
                      diaginertia=_v(m_seg * (b * b + c * c) / 3, m_seg * (a * a + c * c) / 3,
                                     m_seg * (a * a + b * b) / 3))  # fmt: skip
        ET.SubElement(seg, "geom", name=p + "segment", attrib={"class": "segment"})
        ET.SubElement(seg, "site", name=p + "hip", pos="0 0 0")
        thigh = ET.SubElement(seg, "body", name=p + "thigh", pos="0 0 0")
        ET.SubElement(thigh, "joint", name=p + "hip", attrib={"class": "hinge"})
        _rod_inertial(thigh, rob.thigh_mass_kg, l1, "z")
        ET.SubElement(thigh, "geom", name=p + "thigh", fromto=_v(0, 0, 0, 0, 0, -l1),
                      attrib={"class": "link"})  # fmt: skip
        shank = ET.SubElement(thigh, "body", name=p + "shank", pos=_v(0, 0, -l1))
        ET.SubElement(shank, "joint", name=p + "knee", attrib={"class": "hinge"})
        _rod_inertial(shank, rob.shank_mass_kg, l2, "z")
        ET.SubElement(shank, "geom", name=p + "shank", fromto=_v(0, 0, 0, 0, 0, -l2),
                      attrib={"class": "link"})  # fmt: skip
        foot = ET.SubElement(shank, "body", name=p + "foot", pos=_v(0, 0, -l2))
        ET.SubElement(foot, "joint", name=p + "ankle", attrib={"class": "hinge"})
        _rod_inertial(foot, rob.foot_mass_kg, l3, "x")
        ET.SubElement(foot, "geom", name=p + "foot", fromto=_v(0, 0, 0, l3, 0, 0),
                      attrib={"class": "link"})  # fmt: skip
        ET.SubElement(foot, "site", name=p + "heel", pos="0 0 0", rgba="0.9 0.2 0.2 1")
        ET.SubElement(foot, "site", name=p + "toe", pos=_v(l3, 0, 0), rgba="0.2 0.8 0.2 1")

    tendon = ET.SubElement(root, "tendon")
    for a_leg, b_leg in spine_links(n):
        for axis, k, bdamp in (
            ("x", rob.body_stiffness_x_N_m, rob.body_damping_x_Ns_m),
            ("z", rob.body_stiffness_z_N_m, rob.body_damping_z_Ns_m),
        ):
            fixed = ET.SubElement(tendon, "fixed", name=f"spine_{a_leg + 1}_{b_leg + 1}_{axis}",
                                  stiffness=_f(k), damping=_f(bdamp), springlength="0")  # fmt: skip
            ET.SubElement(fixed, "joint", joint=f"L{a_leg + 1}_body_{axis}", coef="1")
            ET.SubElement(fixed, "joint", joint=f"L{b_leg + 1}_body_{axis}", coef="-1")

    act = ET.SubElement(root, "actuator")
    for i in range(n):
        for j in ("hip", "knee", "ankle"):
            ET.SubElement(act, "motor", name=f"L{i + 1}_{j}", joint=f"L{i + 1}_{j}",
                          attrib={"class": "motor"})  # fmt: skip

    keyframe = ET.SubElement(root, "keyframe")
    ET.SubElement(keyframe, "key", name="home", qpos=_v(*home_qpos(scenario)))

    ET.indent(root, space="  ")
    header = xml_comment(
        f"Generated by hexapod.plant.model.build_mjcf from the scenario '{scenario.name}'. "
        "Do not edit by hand: `hexapod model` regenerates it."
    )
    return header + ET.tostring(root, encoding="unicode") + "\n"
