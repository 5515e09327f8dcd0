"""Plant model: the MJCF is what the builder makes, its counts, kinematics and dynamics."""

from __future__ import annotations

import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hexapod.planner.kinematics import forward
from hexapod.plant.model import build_mjcf, hip_layout, spine_links
from hexapod.sim import Simulation
from tests.conftest import scenario

ROOT = Path(__file__).resolve().parents[1]


def test_committed_model_equals_the_builder_output():
    committed = (ROOT / "models" / "hexapod" / "hexapod.xml").read_text()
    assert committed == build_mjcf(scenario()), (
        "run `hexapod model --out models/hexapod/hexapod.xml`"
    )


@pytest.mark.parametrize("legs", [4, 6, 8, 12])
def test_model_counts(legs):
    m = mujoco.MjModel.from_xml_string(build_mjcf(scenario(f"robot.legs={legs}")))
    n_spine = legs // 2 + (legs - 2)  # pairs + consecutive same-side segments
    assert (m.nq, m.nv, m.nu, m.njnt) == (5 * legs, 5 * legs, 3 * legs, 5 * legs)
    assert m.nbody == 1 + 4 * legs
    assert m.nsite == 3 * legs  # hip, heel, toe
    assert m.ntendon == 2 * n_spine == 2 * len(spine_links(legs))
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    scn = scenario(f"robot.legs={legs}")
    assert m.body_mass.sum() == pytest.approx(scn.robot.total_mass_kg)


def test_spine_is_a_ladder():
    links = spine_links(6)
    assert links == [(0, 1), (0, 2), (1, 3), (2, 3), (2, 4), (3, 5), (4, 5)]
    degree = np.bincount(np.array(links).ravel())
    assert degree.tolist() == [2, 2, 3, 3, 2, 2]  # corners u = 2, middle u = 3


def test_layout_front_pair_leads_and_left_is_plus_y():
    xy = hip_layout(6, 1.0, 0.3)
    np.testing.assert_allclose(xy[:, 0], [1, 1, 0, 0, -1, -1])
    np.testing.assert_allclose(xy[:, 1], [0.3, -0.3] * 3)


def test_mujoco_kinematics_match_the_planner_convention():
    sim = Simulation(scenario())
    m, d = sim.model, sim.data
    rng = np.random.default_rng(1)
    d.qpos[:] = rng.uniform(-1, 1, m.nq)
    mujoco.mj_kinematics(m, d)
    for i in range(6):
        dof = sim.ix[i, :5]
        q1, q2, q3 = d.qpos[dof[2:]]
        xt, zt, xa, za = forward(q1, q2, q3, 0.5, 0.5, 0.1)
        hip = np.array([sim.hip_x0[i] + d.qpos[dof[0]], d.qpos[dof[1]]])
        toe = d.site(f"L{i + 1}_toe").xpos[[0, 2]]
        heel = d.site(f"L{i + 1}_heel").xpos[[0, 2]]
        np.testing.assert_allclose(toe, hip + [xt, zt], atol=1e-12)
        np.testing.assert_allclose(heel, hip + [xa, za], atol=1e-12)


def _lagrange_leg(q, qd, qdd, g=9.81):
    """Eq. (5)-(6) for one leg, independently of MuJoCo: tau = H qdd + c + g.

    Coordinates (x, z, q1, q2, q3); segment mass 88/6 kg at the hip, uniform rods. H from
    the closed-form link Jacobians, c from the Christoffel symbols of H (central
    differences), g from the gradient of the potential energy (closed form).
    """
    ms, m1, m2, m3 = 88.0 / 6, 1.0, 1.0, 0.1
    l1, l2, l3 = 0.5, 0.5, 0.1

    def links(p):
        """(mass, inertia about the COM, COM Jacobian 2x5, angular Jacobian 5) per body."""
        _, _, a1, a2, a3 = p
        s1, c1 = np.sin(a1), np.cos(a1)
        s2, c2 = np.sin(a1 + a2), np.cos(a1 + a2)
        s3, c3 = np.sin(a1 + a2 + a3), np.cos(a1 + a2 + a3)
        base = np.array([[1.0, 0.0], [0.0, 1.0]])
        j_seg = np.c_[base, np.zeros((2, 3))]
        j1 = np.c_[base, [[l1 / 2 * c1], [l1 / 2 * s1]], np.zeros((2, 2))]
        j2 = np.c_[base, [[l1 * c1 + l2 / 2 * c2], [l1 * s1 + l2 / 2 * s2]],
                   [[l2 / 2 * c2], [l2 / 2 * s2]], np.zeros((2, 1))]  # fmt: skip
        j3 = np.c_[base, [[l1 * c1 + l2 * c2 - l3 / 2 * s3], [l1 * s1 + l2 * s2 + l3 / 2 * c3]],
                   [[l2 * c2 - l3 / 2 * s3], [l2 * s2 + l3 / 2 * c3]],
                   [[-l3 / 2 * s3], [l3 / 2 * c3]]]  # fmt: skip
        return [
            (ms, 0.0, j_seg, np.zeros(5)),
            (m1, m1 * l1**2 / 12, j1, np.array([0, 0, 1, 0, 0.0])),
            (m2, m2 * l2**2 / 12, j2, np.array([0, 0, 1, 1, 0.0])),
            (m3, m3 * l3**2 / 12, j3, np.array([0, 0, 1, 1, 1.0])),
        ]

    def inertia(p):
        return sum(mass * jv.T @ jv + inert * np.outer(jw, jw) for mass, inert, jv, jw in links(p))

    # dU/dq = sum m g dz_com/dq: the z rows of the COM Jacobians
    grad_u = sum(mass * g * jv[1] for mass, _, jv, _ in links(q))
    eps = 1e-6
    dh = np.zeros((5, 5, 5))  # dH/dq_k
    for k in range(5):
        dp = np.zeros(5)
        dp[k] = eps
        dh[k] = (inertia(q + dp) - inertia(q - dp)) / (2 * eps)
    hdot = np.einsum("kij,k->ij", dh, qd)
    coriolis = hdot @ qd - 0.5 * np.einsum("kij,i,j->k", dh, qd, qd)
    return inertia(q) @ qdd + coriolis + grad_u


def test_mujoco_inverse_dynamics_of_a_leg_equals_the_lagrangian():
    scn = scenario("robot.body_stiffness_x_N_m=0", "robot.body_stiffness_z_N_m=0",
                   "robot.body_damping_x_Ns_m=0", "robot.body_damping_z_Ns_m=0")  # fmt: skip
    sim = Simulation(scn)
    m, d = sim.model, sim.data
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = np.r_[rng.uniform(-0.3, 0.3), rng.uniform(0.5, 1.0), rng.uniform(-1, 1, 3)]
        qd, qdd = rng.normal(size=5), rng.normal(size=5) * 5
        dof = sim.ix[2, :5]  # leg 3
        d.qpos[:] = sim.initial_qpos
        d.qvel[:] = 0
        d.qacc[:] = 0
        d.qpos[dof], d.qvel[dof], d.qacc[dof] = q, qd, qdd
        mujoco.mj_inverse(m, d)
        expected = _lagrange_leg(q, qd, qdd)
        np.testing.assert_allclose(d.qfrc_inverse[dof], expected, rtol=1e-8, atol=1e-8)


def test_model_readme_states_the_default_steps():
    """models/hexapod/README.md quotes the scenario's default steps (they were stale)."""
    from pathlib import Path

    from hexapod.scenario import Scenario

    sim = Scenario().simulation
    text = (Path(__file__).resolve().parents[1] / "models" / "hexapod" / "README.md").read_text()
    quoted = re.search(r"base step \(([\d.e-]+) s: .*\sfrom ([\d.e-]+) s to ([\d.e-]+) s", text,
                       re.S)  # fmt: skip
    assert (float(quoted[1]), float(quoted[2]), float(quoted[3])) == (
        sim.dt_s, sim.dt_s, sim.dt_max_s)  # fmt: skip
