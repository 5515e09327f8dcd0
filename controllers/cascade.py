"""Joint control: PD position loop Gc1, foot-force loop Gc2, saturation, passive ankle.

Inputs per leg i and joint j (arrays of shape (n, 3), joints hip, knee, ankle):
measured angles q [rad] and rates qd [rad/s]; planned q_des, qd_des; ``jtf`` = J_F^T F_RF,
the joint-space image of the measured ground reaction on the leg's foot [Nm].
Outputs: commanded torque tau_C and applied torque tau_m [Nm], both (n, 3).

- Gc1, eq. (12): PD, Gc1 e = Kp_j e + Kd_j edot with e = q_des - q.
- Cascade (Fig. 5, MODEL-NOTES): tau_C = Gc2 (Gc1 e - J_F^T F_RF), Gc2 = 0.9. The force loop
  feeds the torque that the ground load puts on each joint forward, so the PD loop does
  not have to build an error to carry the body. :func:`paper_control` states the law in
  the affine form of :mod:`hexapod.laws`, tau_C = a - g J_F^T F_RF, so that the simulation
  can solve F_RF and tau of the same instant together, F_RF being the sensed force below.
- Foot-force sensor (``control.force_sensor``): the F_RF fed to Gc2 is what a sensor
  reports, a first-order low-pass of the true heel and toe forces,
  T_s dF_s/dt = F_RF - F_s, one sensor per foot feeding all of that leg's motor joints
  (``time_constant_s`` T_s; 0 is the ideal, instantaneous sensor). Over a step of length h
  in which the true force goes linearly from the last step's value F_0 to this step's F
  (first-order hold), the exact solution is
  F_s(t + h) = alpha F_s(t) + (1 - alpha - w) F_0 + w F, alpha = exp(-h / T_s) and
  w = 1 - (T_s / h)(1 - alpha) (:func:`sensor_decay`, :func:`sensor_ramp_weight`); the
  torque of the step uses F_s(t + h), so the force of the same step enters the implicit
  solve with weight w and the dt -> 0 limit is the continuous filter (no one-step delay).
  Holding F constant over the step instead (w = 1 - alpha) is first order in h / T_s and
  was the largest error at coarse steps (docs/model.md).
- Plain PD (``control.law: pd``): tau_C = Gc1 e.
- Saturation, eq. (7): tau_m = tau_C if |tau_C| <= tau_max, else sgn(tau_C) tau_max.
- Passive ankle, eq. (8): tau_i3m = K_3 (theta_i3d - theta_i3) + B_3 (thetadot_i3d -
  thetadot_i3), a mechanical spring-dashpot: no controller, no saturation. With
  ``ankle.spring_rest_rad`` set, tau_i3m = K_3 (theta_rest - theta_i3) - B_3 thetadot_i3.

References:
    Silva, Machado & Jesus (2006), eq. (7), (8), (12), Section 5.1, Table 2.
"""

from __future__ import annotations

import numpy as np

from hexapod import _jit
from hexapod.laws import (
    CI_H,
    CI_Q,
    CI_QD,
    CI_QDREF,
    CI_QREF,
    CO_A,
    CO_D,
    CO_G,
    CO_K,
    CO_LIMITED,
    CO_VT,
    control_law,
)  # fmt: skip

#: Layout of the control-parameter vector (the built-in laws' ``p``).
CONTROL_PARAMS = (
    "kp1", "kp2", "kp3", "kd1", "kd2", "kd3",
    "force_gain", "torque_max", "cascade", "passive_ankle", "K3", "B3",
    "fixed_rest", "rest_angle", "force_sensor_s",
)  # fmt: skip
CP_KP, CP_KD = CONTROL_PARAMS.index("kp1"), CONTROL_PARAMS.index("kd1")  # 3 each
CP_GC2, CP_TMAX = CONTROL_PARAMS.index("force_gain"), CONTROL_PARAMS.index("torque_max")
CP_CASCADE, CP_PASSIVE = CONTROL_PARAMS.index("cascade"), CONTROL_PARAMS.index("passive_ankle")
CP_K3, CP_B3 = CONTROL_PARAMS.index("K3"), CONTROL_PARAMS.index("B3")
CP_FIXED_REST, CP_REST = CONTROL_PARAMS.index("fixed_rest"), CONTROL_PARAMS.index("rest_angle")
CP_SENSOR = CONTROL_PARAMS.index("force_sensor_s")


def control_params(scenario) -> np.ndarray:
    """The CONTROL_PARAMS vector of a scenario."""
    c, a = scenario.control, scenario.ankle
    return np.array(
        [
            *c.kp,
            *c.kd,
            c.force_gain,
            c.torque_max_Nm,
            1.0 if c.law == "cascade" else 0.0,
            1.0 if a.mode == "passive" else 0.0,
            a.stiffness_Nm_rad,
            a.damping_Nms_rad,
            0.0 if a.spring_rest_rad is None else 1.0,
            0.0 if a.spring_rest_rad is None else a.spring_rest_rad,
            c.force_sensor.time_constant_s,
        ]
    )


@_jit.njit(cache=True)
def sensor_decay(h, time_constant_s):
    """alpha = exp(-h / T_s) of the foot-force sensor's exact step (module docstring);
    0 for the ideal sensor (T_s = 0): the sensed force is then the force of the step."""
    if time_constant_s <= 0.0:
        return 0.0
    return np.exp(-h / time_constant_s)


@_jit.njit(cache=True)
def sensor_ramp_weight(h, time_constant_s):
    """w = 1 - (T_s / h)(1 - exp(-h / T_s)): the weight of the step's end value of an input
    that ramps linearly over the step in the filter's exact response (first-order hold)."""
    if time_constant_s <= 0.0:
        return 1.0
    x = h / time_constant_s
    if x < 1e-3:
        return x / 2.0 - x * x / 6.0 + x * x * x / 24.0
    return 1.0 + np.expm1(-x) / x


@_jit.njit(cache=True, inline="always")
def paper_control_terms(joint, h, q, qd, q_ref, qd_ref, p):
    """The paper's joint law of ``joint`` as the scalars (a, g, k, d, vt, limited) of
    :func:`paper_control` (what the compiled kernel calls: no arrays to pass)."""
    q_des = q_ref - h * qd_ref
    qd_des = qd_ref
    if joint == 2 and p[CP_PASSIVE] > 0.5:  # passive ankle, eq. (8): a mechanical spring-dashpot
        if p[CP_FIXED_REST] > 0.5:  # a fixed rest angle: a plain torsion spring-dashpot
            a = p[CP_K3] * (p[CP_REST] - q) - p[CP_B3] * qd
            vt = 0.0
        else:
            a = p[CP_K3] * (q_des - q) + p[CP_B3] * (qd_des - qd)
            vt = qd_des
        return a, 0.0, p[CP_K3], p[CP_B3], vt, 0.0
    gc2 = p[CP_GC2]
    kp, kd = p[CP_KP + joint], p[CP_KD + joint]
    pd = kp * (q_des - q) + kd * (qd_des - qd)  # eq. (12)
    if p[CP_CASCADE] > 0.5:  # cascade: Gc2 (Gc1 e - J_F^T F_RF)
        return gc2 * pd, gc2, gc2 * kp, gc2 * kd, qd_des, 1.0
    return pd, 0.0, kp, kd, qd_des, 1.0


@_jit.njit(cache=True)
@control_law(*CONTROL_PARAMS)
def paper_control(leg, joint, x, p, out):
    """The paper's joint laws in the contract form of :mod:`hexapod.laws` (``p`` the
    CONTROL_PARAMS vector): the cascade (``p[cascade]`` = 1) or plain PD, eq. (12), on the
    motor joints; the passive ankle's spring-dashpot, eq. (8), on joint 2 when
    ``p[passive_ankle]`` = 1.

    Cascade, motor joint: a = Gc2 Gc1 e, g = Gc2, k = Gc2 Kp, d = Gc2 Kd. Plain PD: a = Gc1 e,
    g = 0, k = Kp, d = Kd. Passive ankle: a = K_3 e + B_3 edot, g = 0, k = K_3, d = B_3, not
    limited (a spring, no actuator); with a fixed rest angle a = K_3 (theta_rest - q) - B_3 qd
    and vt = 0. The PD error is taken against q_ref - h qd_ref, the plan at t + h carried
    back along its rate, so that the implicit step (angle q + h qd+) tracks q_ref exactly.
    """
    a, g, k, d, vt, lim = paper_control_terms(
        joint, x[CI_H], x[CI_Q], x[CI_QD], x[CI_QREF], x[CI_QDREF], p
    )
    out[CO_A], out[CO_G], out[CO_K], out[CO_D], out[CO_VT], out[CO_LIMITED] = a, g, k, d, vt, lim


@_jit.njit(cache=True, inline="always")
def saturation_side(tau_cmd, limited, tau_max):
    """Eq. (7): +1 / -1 where a limited actuator saturates high / low, else 0."""
    if limited and tau_cmd > tau_max:
        return 1
    if limited and tau_cmd < -tau_max:
        return -1
    return 0


@_jit.njit(cache=True, inline="always")
def saturate(tau_cmd, limited, tau_max):
    """Eq. (7): tau_m = tau_C if |tau_C| <= tau_max, else sgn(tau_C) tau_max (limited joints)."""
    if limited:
        return min(tau_max, max(-tau_max, tau_cmd))
    return tau_cmd
