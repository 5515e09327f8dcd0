"""A controller that is not the paper's: a phase-scheduled impedance law with feedforward
of the sensed ground load (``load_gain`` 0.9 in impedance.yaml; 1, the whole load, does not
walk: see below).

In transfer the leg tracks its cycloid stiffly; in support it is compliant
(``support_scale`` times the transfer stiffness and damping) and carries the body through
feedforward of the sensed ground load instead of through a position error::

    tau_C = s Kp_j (q_ref - h qd_ref - q) + s Kd_j (qd_ref - qd) - g (J_F^T F_s)_j

with s = 1 in transfer and ``support_scale`` in support (the planner's support flag) and
g = ``load_gain`` (the paper's cascade is the special case s = 1 with both terms scaled
by Gc2 = 0.9). A load gain of 1 (the whole sensed load fed forward) does not walk: the
net stiffness against the ground load vanishes, the stance legs chatter (hundreds of
touchdowns in 3 s) and the hip saturates; 0.9, the paper's Gc2, is stable. The law in the
affine form of :mod:`hexapod.laws`: a the torque without the
load term, g the load gain, k = s Kp, d = s Kd, vt = qd_ref, limited by tau_max.
"""

from hexapod import laws as L


@L.control_law("kp_hip", "kp_knee", "kp_ankle", "kd_hip", "kd_knee", "kd_ankle",
             "support_scale", "load_gain")  # fmt: skip
def law(leg, joint, x, p, out):
    s = p[6] if x[L.CI_SUPPORT] > 0.5 else 1.0
    kp, kd = s * p[joint], s * p[3 + joint]
    q_des = x[L.CI_QREF] - x[L.CI_H] * x[L.CI_QDREF]
    out[L.CO_A] = kp * (q_des - x[L.CI_Q]) + kd * (x[L.CI_QDREF] - x[L.CI_QD])
    out[L.CO_G] = p[7]
    out[L.CO_K] = kp
    out[L.CO_D] = kd
    out[L.CO_VT] = x[L.CI_QDREF]
    out[L.CO_LIMITED] = 1.0
