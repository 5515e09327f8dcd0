"""Motion plan: hip path eq. (1), cycloid foot path eq. (2)-(3), joint plan eq. (4).

Inputs (per leg i): phase phi_i [-], nominal hip x offset [m]; shared: cycle time T [s],
duty factor beta [-], step length L_S [m], foot clearance F_C [m], speed V_F [m/s], body
height H_B [m], desired foot angle theta_i3hd [rad], foot offset O_i [m], link lengths [m].

Outputs at time t [s] (one row per leg, :data:`PLAN_FIELDS`): planned hip and toe position
and velocity [m, m/s], joint angles and rates [rad, rad/s] by inverse kinematics, a support
flag and the reach excess [m] (> 0: out of reach).

Timing: leg i touches down at t = (phi_i + k) T, stays in support for beta T and is in
transfer for (1 - beta) T. Hip, eq. (1): x = x_i0 + V_F t, z = H_B + L_i3 sin(theta_i3hd).
Foot in support, eq. (3): fixed, centred under the hip at mid-stance (plus O_i). Foot in
transfer (MODEL-NOTES form of eq. 2), with tau = (t - t_liftoff) / ((1 - beta) T):
x = x_liftoff + L_S (tau - sin(2 pi tau) / (2 pi)), z = z_s + F_C (1 - cos(2 pi tau)) / 2,
so the foot velocity is zero at lift-off and touchdown and the foot lands L_S ahead.

The planned foot point is the toe (the paper's "tip of the foot"). Its support height z_s
is max(0, L_i3 sin(theta_i3hd)): for heel walking the toe is raised so that the heel, the
lowest point, is on the ground.
"""

from __future__ import annotations

import math

import numpy as np

from hexapod import _jit
from hexapod.planner.kinematics import inverse_cs, joint_rates

#: Columns of the plan array returned by :func:`plan_legs`.
PLAN_FIELDS = (
    "hip_x", "hip_z", "hip_vx", "hip_vz",
    "toe_x", "toe_z", "toe_vx", "toe_vz",
    "q1", "q2", "q3", "qd1", "qd2", "qd3",
    "support", "reach_excess",
)  # fmt: skip
NPLAN = len(PLAN_FIELDS)

#: Indices into the gait-parameter vector consumed by :func:`plan_legs`.
GAIT_PARAMS = (
    "cycle_s", "duty_factor", "step_length_m", "foot_clearance_m", "speed_m_s",
    "body_height_m", "foot_angle_rad", "foot_offset_m", "thigh_m", "shank_m", "foot_m",
)  # fmt: skip


@_jit.njit(cache=True)
def plan_legs(t, phases, hip_x0, gp, out):
    """Fill ``out[i, :]`` (:data:`PLAN_FIELDS`) with leg i's plan at time t [s]."""
    cycle, beta, step, clear, speed = gp[0], gp[1], gp[2], gp[3], gp[4]
    height, theta, offset, l1, l2, l3 = gp[5], gp[6], gp[7], gp[8], gp[9], gp[10]
    cos_theta, sin_theta = math.cos(theta), math.sin(theta)  # once for all legs
    hip_z = height + l3 * sin_theta  # eq. (1)
    toe_z_support = max(0.0, l3 * sin_theta)
    t_transfer = (1.0 - beta) * cycle
    for i in range(phases.shape[0]):
        hip_x = hip_x0[i] + speed * t  # eq. (1)
        u = t / cycle - phases[i]
        k = math.floor(u)
        s = u - k
        # Foot x at the support that started at t_td = (phi + k) T, eq. (3).
        x_support = hip_x0[i] + offset + speed * cycle * (phases[i] + k + 0.5 * beta)
        if s < beta:
            toe_x, toe_z, toe_vx, toe_vz, support = x_support, toe_z_support, 0.0, 0.0, 1.0
        else:  # transfer, cycloid (eq. 2, MODEL-NOTES form)
            tau = (s - beta) / (1.0 - beta)
            w = 2.0 * math.pi * tau
            toe_x = x_support + step * (tau - math.sin(w) / (2.0 * math.pi))
            toe_z = toe_z_support + 0.5 * clear * (1.0 - math.cos(w))
            toe_vx = step * (1.0 - math.cos(w)) / t_transfer
            toe_vz = 0.5 * clear * 2.0 * math.pi * math.sin(w) / t_transfer
            support = 0.0
        q1, q2, q3, excess = inverse_cs(
            toe_x - hip_x, toe_z - hip_z, theta, cos_theta, sin_theta, l1, l2, l3
        )  # eq. (4b)
        qd1, qd2, qd3 = joint_rates(q1, q2, q3, toe_vx - speed, toe_vz, 0.0, l1, l2, l3)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = hip_x, hip_z, speed, 0.0
        out[i, 4], out[i, 5], out[i, 6], out[i, 7] = toe_x, toe_z, toe_vx, toe_vz
        out[i, 8], out[i, 9], out[i, 10] = q1, q2, q3
        out[i, 11], out[i, 12], out[i, 13] = qd1, qd2, qd3
        out[i, 14], out[i, 15] = support, excess


@_jit.njit(cache=True)
def plan_into(times, phases, hip_x0, gp, out):
    """Fill ``out[k]`` (n_legs, NPLAN) with the plan at ``times[k]``."""
    for k in range(times.shape[0]):
        plan_legs(times[k], phases, hip_x0, gp, out[k])


def plan_over(times, phases, hip_x0, gp):
    """The plan at each of ``times``: array (len(times), n_legs, NPLAN)."""
    out = np.empty((times.shape[0], phases.shape[0], NPLAN))
    plan_into(times, phases, hip_x0, gp, out)
    return out
