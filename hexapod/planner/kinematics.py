"""Planar leg kinematics: forward, inverse (eq. 4b) and Jacobian (eq. 4c).

Conventions (shared with the MJCF model, :mod:`hexapod.plant.model`):
- x forward, z up (the paper's y is our z); all hinges turn about the lateral axis.
- Joint angles ``q1`` (hip), ``q2`` (knee), ``q3`` (ankle) are relative angles. With all
  three zero the thigh and shank hang straight down and the foot points forward,
  perpendicular to the shank. ``q1`` is the thigh's angle from the downward vertical,
  positive when the thigh swings forward.
- Absolute angles: thigh ``q1``, shank ``q1 + q2``; the foot's angle to the horizontal
  ground is ``theta_h = q1 + q2 + q3`` (< 0 toe lower than heel: toe-tip walking).
- The ankle joint is at the heel end of the foot; the toe is the other end.

Inverse kinematics selects the forward knee (``q2 < 0``: the knee ahead of the hip-ankle
line) as in the paper. The task coordinates are the toe relative to the hip and the foot
angle: ``p = (x_toe - x_hip, z_toe - z_hip, theta_h)`` [m, m, rad].

All functions are numba-compiled scalar kernels, callable from Python and from the
per-step loop alike.
"""

from __future__ import annotations

import math

import numpy as np

from hexapod import _jit


@_jit.njit(cache=True)
def forward(q1, q2, q3, l1, l2, l3):
    """Toe and ankle positions relative to the hip [m]: (x_toe, z_toe, x_ankle, z_ankle)."""
    xa = l1 * math.sin(q1) + l2 * math.sin(q1 + q2)
    za = -l1 * math.cos(q1) - l2 * math.cos(q1 + q2)
    th = q1 + q2 + q3
    return xa + l3 * math.cos(th), za + l3 * math.sin(th), xa, za


@_jit.njit(cache=True)
def inverse(dx, dz, theta_h, l1, l2, l3):
    """Eq. (4b): joint angles for toe at (dx, dz) from the hip with foot angle theta_h.

    Returns (q1, q2, q3, reach_excess) where reach_excess = |hip-ankle| - (l1 + l2) [m]; a
    positive excess (or a target closer than |l1 - l2|, returned as a positive excess over
    the inner limit) means the pose is out of reach and the angles are clipped.
    """
    return inverse_cs(dx, dz, theta_h, math.cos(theta_h), math.sin(theta_h), l1, l2, l3)


@_jit.njit(cache=True, inline="always")
def inverse_cs(dx, dz, theta_h, cos_theta_h, sin_theta_h, l1, l2, l3):
    """:func:`inverse` given cos and sin of theta_h (the planner's foot angle is fixed, so
    the per-step plan computes them once for all legs); the same result bit for bit."""
    xa = dx - l3 * cos_theta_h
    za = dz - l3 * sin_theta_h
    d = math.hypot(xa, za)
    excess = d - (l1 + l2)
    inner = abs(l1 - l2) - d
    if inner > excess:
        excess = inner
    c2 = (d * d - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    c2 = min(1.0, max(-1.0, c2))
    q2 = -math.acos(c2)  # forward knee
    alpha = math.atan2(xa, -za)  # direction hip -> ankle, from the downward vertical
    cb = (l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * max(d, 1e-12))
    cb = min(1.0, max(-1.0, cb))
    q1 = alpha + math.acos(cb)
    q3 = theta_h - q1 - q2
    return q1, q2, q3, excess


@_jit.njit(cache=True)
def jacobian(q1, q2, q3, l1, l2, l3):
    """J = dp/dq of p = (x_toe, z_toe, theta_h) relative to the hip, a 3x3 array."""
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    s123, c123 = math.sin(q1 + q2 + q3), math.cos(q1 + q2 + q3)
    j = np.empty((3, 3))
    j[0, 0] = l1 * c1 + l2 * c12 - l3 * s123
    j[0, 1] = l2 * c12 - l3 * s123
    j[0, 2] = -l3 * s123
    j[1, 0] = l1 * s1 + l2 * s12 + l3 * c123
    j[1, 1] = l2 * s12 + l3 * c123
    j[1, 2] = l3 * c123
    j[2, 0] = 1.0
    j[2, 1] = 1.0
    j[2, 2] = 1.0
    return j


@_jit.njit(cache=True)
def joint_rates(q1, q2, q3, vx, vz, wth, l1, l2, l3):
    """Eq. (4c): joint rates J^-1 pdot for toe velocity (vx, vz) and foot rate wth [rad/s].

    With theta_h fixed the foot translates, so the ankle moves with the toe and the first
    two rates solve the 2x2 knee-chain system; q3dot = wth - q1dot - q2dot.
    """
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    s123, c123 = math.sin(q1 + q2 + q3), math.cos(q1 + q2 + q3)
    # Ankle velocity = toe velocity minus the foot's rotation about the ankle.
    vax = vx + l3 * s123 * wth
    vaz = vz - l3 * c123 * wth
    a11, a12 = l1 * c1 + l2 * c12, l2 * c12
    a21, a22 = l1 * s1 + l2 * s12, l2 * s12
    det = a11 * a22 - a12 * a21  # = l1 l2 sin(q2); zero only for a straight knee
    if abs(det) < 1e-12:  # singular (straight knee, out of reach): no finite rates
        return math.nan, math.nan, math.nan
    qd1 = (a22 * vax - a12 * vaz) / det
    qd2 = (-a21 * vax + a11 * vaz) / det
    return qd1, qd2, wth - qd1 - qd2
