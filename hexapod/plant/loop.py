"""The compiled step loop: ``mj_step1`` -> kernel -> ``mj_step2`` with the step size under
error control (:func:`error_steps`, ``simulation.stepping: error``, the default) or the
earlier hand-set rules (:func:`rule_steps`, ``stepping: rules``; ``fixed``: one tick).
The rest of this docstring describes the rules.

Time is counted in integer *ticks* (``Scenario.tick_s``: the base step ``simulation.dt_s``,
or under error control the shortest step ``simulation.min_step_s``, null: dt_s / 10); every
physics step
is a whole number of ticks, so sample instants (every ``ticks_per_sample``) and the analysis
window's ends are hit exactly and no time is lost to round-off over millions of steps. A step
is ``coarse_ticks`` long (``simulation.dt_coarse_s``) unless the contact rule asks for the
fine step (one tick), and it is shortened so as not to cross the next sample instant, window
end or the end of the run. Each step writes its own length to ``mjModel.opt.timestep``, so
MuJoCo's integrator, the implicit soil law (K h terms) and the metric integrals all use it.

Contact rule (:func:`fine_needed`): the fine step is taken while any heel or toe
- is in the soil without pushing while moving down (a touchdown or a bounce being resolved;
  a point rising out of its hole after lift-off is not an event),
- is above the ground but moving down and would reach it within ``touchdown_lead_s``
  (a predicted touchdown, from its height and velocity), or
- changed its in-soil or pushing state less than ``contact_settle_s`` ago.

Approach rule (:func:`approach_ticks`): a heel or toe above the ground may descend at most
``approach_fraction`` of its height within a step, at its present rate and its downward
acceleration over the last step plus ``approach_accel_m_s2``; so the steps shrink
geometrically toward each touchdown.

Impact rule: after a touchdown the leg's impact transient (the force peak, the force loop
and the sensor settling, tens of ms) is resolved with a step that grows from ``dt_s`` by
``step_growth`` per second since the latest touchdown of any point (:func:`since_touchdown`)
until it reaches the coarse step: at the default 0.02, 2e-4 s at 10 ms, 5e-4 s at 25 ms.
Steps shortened by these two rules are counted in ``clock[CK_IMPACT]``.

Inputs: MuJoCo pointers (``MjModel._address``, ``MjData._address``), persistent views of the
MjData arrays and the kernel's parameters (:mod:`hexapod.plant.kernel`). Outputs: the state
advanced in place, timeseries rows in ``log``, accumulators in ``acc``, ``clock`` updated.
"""

from __future__ import annotations

from collections import namedtuple

import mujoco
import numpy as np

from hexapod import _jit
from hexapod.plant import kernel as K
from hexapod.plant.mjc import mj_kinematics, mj_step, mj_step1, mj_step2

# clock (int64): where the loop is. CK_STEPS: accepted steps; CK_FINE: of them one tick
# long; CK_IMPACT: steps shortened by the rules' impact or approach rule, or (error
# control) by a predicted touchdown; CK_REJ_ERR, CK_REJ_EVENT: steps rejected by the error
# test and to locate a contact event; CK_EVALS: kernel + MuJoCo step evaluations in all;
# CK_FLOOR: one-tick steps the error control itself asked for (it wanted a step no longer
# than one tick: the tick, the shortest step, limits the accuracy there, unchecked).
CK_TICK, CK_ROW, CK_STEPS, CK_FINE, CK_WIN_TICKS, CK_STATUS, CK_IMPACT = 0, 1, 2, 3, 4, 5, 6
CK_REJ_ERR, CK_REJ_EVENT, CK_EVALS, CK_FLOOR = 7, 8, 9, 10
NCK = 11
# schedule (int64): ticks of the run; SC_COARSE: the coarse step (rules) or the largest step
# (error control) [ticks]; SC_MODE: the step scheme; SC_EVENT: the precision to which the
# error control locates a contact event [ticks] (simulation.event_precision_s, null: dt_s).
SC_TPS, SC_END, SC_W0, SC_W1, SC_COARSE, SC_MODE, SC_ESTIMATE, SC_EVENT = 0, 1, 2, 3, 4, 5, 6, 7
SC_RATIO = 8  # ticks per dt_s (1, or dt_s / min_step_s under error control)
NSC = 9
EST_HALVES, EST_DOUBLING, EST_RICHARDSON = 0, 1, 2  # the error estimate (error_steps)
MODE_RULES, MODE_ERROR = 0, 1  # (a fixed step: the rules with coarse = 1 tick)
# rule (float64): dt [s], touchdown lead [s], contact settle [s], max depth [m], step growth
# after a touchdown [s/s], approach fraction [-], approach acceleration bound [m/s^2]; the
# error control's relative tolerance [-], absolute tolerances on positions [m, rad],
# velocities [m/s, rad/s] and the sensed forces [N], the controller's safety factor and its
# bounds on the step's growth and shrink per step [-]; the state's bounds (out_of_bounds):
# a body slide's rate [m/s], a hinge's rate [rad/s] and angle [rad], a spine link's stretch
# [m] (and RU_MAXDEPTH).
RU_DT, RU_LEAD, RU_SETTLE, RU_MAXDEPTH, RU_GROWTH, RU_APPROACH, RU_ACCEL = 0, 1, 2, 3, 4, 5, 6
RU_RTOL, RU_ATOL_Q, RU_ATOL_V, RU_ATOL_F, RU_SAFETY, RU_GROW, RU_SHRINK = 7, 8, 9, 10, 11, 12, 13
RU_MAX_SLIDE_V, RU_MAX_HINGE_V, RU_MAX_HINGE_Q, RU_MAX_SPINE = 14, 15, 16, 17
RU_BASE = 18  # simulation.dt_s [s] (RU_DT is the tick, dt_s / sched[SC_RATIO])
NRU = 19
# The error control's own state between calls (float64 ``Stepper.ctl``): the proposed step
# [ticks], the last accepted step's error norm [-].
EC_H, EC_ERR = 0, 1
NEC = 2
#: The error control's buffers: the run's whole state at the step's start and at its middle
#: (:class:`hexapod.plant.kernel.Saved`), the full step's end state (qpos, qvel, the sensed
#: forces) and ``ctl`` (EC_*).
#: ``heights`` (3, legs, 2): heel and toe heights [m] at a step's start, middle and end.
Stepper = namedtuple("Stepper", ("start", "mid", "qpos", "qvel", "sensed", "heights", "ctl"))


def new_stepper(st, mj) -> Stepper:
    """Buffers for :func:`error_steps`, shaped for the kernel state ``st`` and ``mj``."""
    n = st.contact.shape[0]
    ctl = np.zeros(NEC)
    ctl[EC_H] = 2.0
    return Stepper(K.new_saved(st, mj), K.new_saved(st, mj), np.zeros_like(mj.qpos),
                   np.zeros_like(mj.qvel), np.zeros((n, 4)), np.zeros((3, n, 2)), ctl)  # fmt: skip


# status codes
OK, DIVERGED = 0, 1
# MuJoCo warnings that mean the state is lost (frozen into the compiled code; the cache is
# tied to the pinned mujoco minor version's enum).
_BADQPOS = int(mujoco.mjtWarning.mjWARN_BADQPOS)
_BADQVEL = int(mujoco.mjtWarning.mjWARN_BADQVEL)
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
_BADCTRL = int(mujoco.mjtWarning.mjWARN_BADCTRL)


@_jit.njit(cache=True)
def fine_needed(t, contact, lead, settle):
    """The contact rule of the module docstring, from the state the kernel stored."""
    n = contact.shape[0]
    for i in range(n):
        for p in range(2):
            st = contact[i, p]
            z = st[K.ST_Z]
            if z < 0.0 and st[K.ST_PUSH] < 0.5 and st[K.ST_VZ] < 0.0:
                return True
            if z >= 0.0 and z + st[K.ST_VZ] * lead < 0.0:
                return True
            if t - st[K.ST_T_CHANGE] < settle:
                return True
    return False


@_jit.njit(cache=True)
def approach_ticks(contact, fraction, accel, dt):
    """The longest step [ticks] in which no heel or toe above the ground descends by more
    than ``fraction`` of its height, at its present rate and (if downward) its acceleration
    over the last step; at least one tick."""
    n = contact.shape[0]
    best = np.inf
    for i in range(n):
        for p in range(2):
            z, vz, az = contact[i, p, K.ST_Z], contact[i, p, K.ST_VZ], contact[i, p, K.ST_AZ]
            if z < 0.0:
                continue
            # descent within H: -vz H + a H^2 <= fraction z, a from the measured downward
            # acceleration plus the bound ``accel`` on what it may become within the step
            a = 0.5 * ((-az if az < 0.0 else 0.0) + accel)
            b = -vz
            room = fraction * z
            if a > 0.0:
                steps = (-b + np.sqrt(b * b + 4.0 * a * room)) / (2.0 * a) / dt
            elif b > 0.0:
                steps = room / b / dt
            else:
                continue
            if steps < best:
                best = steps
    if best < 1.0:
        return 1
    if best > 1e9:
        return 1_000_000_000
    return int(best)


@_jit.njit(cache=True)
def since_touchdown(t, contact):
    """Time [s] since the latest touchdown of any heel or toe (inf before the first)."""
    n = contact.shape[0]
    latest = -np.inf
    for i in range(n):
        for p in range(2):
            if contact[i, p, K.ST_T_TOUCH] > latest:
                latest = contact[i, p, K.ST_T_TOUCH]
    return t - latest


@_jit.njit(cache=True)
def _mean_hip_x(qpos, body_dofs, hip_x0):
    s = 0.0
    for i in range(body_dofs.shape[0]):
        s += hip_x0[i] + qpos[body_dofs[i]]
    return s / body_dofs.shape[0]


@_jit.njit(cache=True, inline="always")
def _worse(r, worst):
    """Whether the bound ratio ``r`` beats ``worst`` (a NaN beats any number, not a NaN)."""
    if r != r:
        return worst == worst
    return r > worst


@_jit.njit(cache=True, inline="always")
def spine_partner(i, step, n):
    """The leg that segment i's spine link number ``step`` joins (1: its pair partner, i + 1
    for an even i; 2: the next on its side, i + 2), -1 if it has none: the links of
    :func:`hexapod.plant.model.spine_links`, each once (tests/test_run_errors.py)."""
    j = i + step
    if j >= n or (step == 1 and i % 2 == 1):
        return -1
    return j


@_jit.njit(cache=True, inline="always")
def out_of_bounds(t, h, qpos, qvel, legs, st, rule):
    """Whether the state at the end of an accepted step is out of its bounds; if it is and
    nothing was recorded before, the state farthest out of its bound (|value| / bound, a
    NaN first) goes into ``st.fault`` (hexapod.plant.kernel.FAULT_*): a dof's rate (a body
    slide's or a hinge's), a hinge's angle, a spine link's stretch (the difference of its
    two segments' slides, the links of hexapod.plant.model.spine_links) or a heel's or
    toe's depth in the soil (at the step's start). A user law's fault, recorded by the
    kernel, counts as out of bounds."""
    fault = st.fault
    if fault[K.FT_CODE] != K.FAULT_NONE:
        return True
    inv_vs, inv_vh = 1.0 / rule[RU_MAX_SLIDE_V], 1.0 / rule[RU_MAX_HINGE_V]
    inv_qh, inv_sp, inv_d = (
        1.0 / rule[RU_MAX_HINGE_Q],
        1.0 / rule[RU_MAX_SPINE],
        1.0 / rule[RU_MAXDEPTH],
    )
    ix, contact = legs.ix, st.contact
    n = ix.shape[0]
    worst = 1.0
    code, a, b, c = 0, 0, 0, 0
    value = 0.0
    for i in range(n):
        for k in range(5):
            dof = ix[i, K.IX_DOF + k]
            r = abs(qvel[dof]) * (inv_vs if k < 2 else inv_vh)
            if _worse(r, worst):
                worst, code, a, b, c, value = r, K.FAULT_RATE, i, k, 0, qvel[dof]
            if k >= 2:
                r = abs(qpos[dof]) * inv_qh
                if _worse(r, worst):
                    worst, code, a, b, c, value = r, K.FAULT_ANGLE, i, k, 0, qpos[dof]
        for step in range(1, 3):
            j = spine_partner(i, step, n)
            if j < 0:
                continue
            for axis in range(2):
                s = qpos[ix[i, K.IX_DOF + axis]] - qpos[ix[j, K.IX_DOF + axis]]
                r = abs(s) * inv_sp
                if _worse(r, worst):
                    worst, code, a, b, c, value = r, K.FAULT_SPINE, i, j, axis, s
        for p in range(2):
            r = -contact[i, p, K.ST_Z] * inv_d
            if _worse(r, worst):
                worst, code, a, b, c, value = r, K.FAULT_DEPTH, i, p, 0, -contact[i, p, K.ST_Z]
    if code == 0:
        return False
    fault[K.FT_CODE], fault[K.FT_LEG], fault[K.FT_INDEX], fault[K.FT_OUTPUT] = code, a, b, c
    fault[K.FT_T], fault[K.FT_H], fault[K.FT_VALUE] = t, h, value
    if code == K.FAULT_RATE:
        fault[K.FT_BOUND] = rule[RU_MAX_SLIDE_V] if b < 2 else rule[RU_MAX_HINGE_V]
    elif code == K.FAULT_ANGLE:
        fault[K.FT_BOUND] = rule[RU_MAX_HINGE_Q]
    elif code == K.FAULT_SPINE:
        fault[K.FT_BOUND] = rule[RU_MAX_SPINE]
    else:
        fault[K.FT_BOUND] = rule[RU_MAXDEPTH]
    return True


@_jit.njit(cache=True, inline="always")
def _diverged(t, h, warning, log, log_row, qpos, qvel, legs, st, rule):
    """The state is lost: a state out of its bounds or a user law's fault
    (:func:`out_of_bounds`), MuJoCo's warnings, and on a sample step a non-finite value in
    the row just logged."""
    bad = out_of_bounds(t, h, qpos, qvel, legs, st, rule)
    if warning[_BADQACC] > 0 or warning[_BADCTRL] > 0:
        bad = True
    if log_row >= 0:
        if warning[_BADQPOS] > 0 or warning[_BADQVEL] > 0:
            bad = True
        out = log[log_row]
        for c in range(out.shape[0]):
            if not np.isfinite(out[c]):
                bad = True
    return bad


@_jit.njit(cache=True, _nrt=False, nogil=True)
def run_steps(
    m_addr, d_addr, timestep, warning, mj, legs, par, st, log, clock, sched, rule, marks, max_row,
    stp,
):  # fmt: skip
    """Advance until ``clock[CK_ROW] == max_row`` samples are logged, the run ends, or the
    state diverges (``clock[CK_STATUS] = DIVERGED``; the offending row is the last logged).

    ``mj``, ``legs``, ``par``, ``st``: the kernel's named blocks (:mod:`hexapod.plant.kernel`);
    ``log`` the timeseries rows; ``clock``, ``sched``, ``rule``: CK_*, SC_*, RU_* above;
    ``marks`` (2): the mean hip x [m] at the analysis window's ends; ``stp``: the error
    control's buffers (:class:`Stepper`). ``sched[SC_MODE]`` chooses the step scheme:
    :func:`error_steps` or :func:`rule_steps`.

    Compiled with ``nogil=True``: it allocates nothing (``_nrt=False``) and touches no
    Python object once its arguments are unboxed, so it runs without the GIL and the
    recordings' writer threads (:mod:`hexapod.observers.recording`) encode the previous
    rows on the other core meanwhile."""
    if sched[SC_MODE] == MODE_ERROR:
        error_steps(m_addr, d_addr, timestep, warning, mj, legs, par, st, log, clock, sched,
                    rule, marks, max_row, stp)  # fmt: skip
    else:
        rule_steps(m_addr, d_addr, timestep, warning, mj, legs, par, st, log, clock, sched,
                   rule, marks, max_row)  # fmt: skip


@_jit.njit(cache=True, inline="always")
def _limit(tick, tps, w0, w1, end):
    """The next tick a step may not cross: a sample instant, a window end, the run's end."""
    limit = (tick // tps + 1) * tps
    if tick < w0 and w0 < limit:
        limit = w0
    if tick < w1 and w1 < limit:
        limit = w1
    if end < limit:
        limit = end
    return limit


@_jit.njit(cache=True, inline="always")
def tick_time(tick, base, ratio, dt):
    """The time [s] of ``tick``: whole base steps ``base`` (dt_s) plus the ticks ``dt``
    (dt_s / ratio) beyond them, so that every dt_s instant (the samples) is the time a run
    at one tick per dt_s gives, and ratio 1 is ``tick * base`` bit for bit."""
    return (tick // ratio) * base + (tick % ratio) * dt


@_jit.njit(cache=True, inline="always")
def _sub_step(m_addr, d_addr, timestep, tick, nt, dt, base, ratio, w0, w1, mj, legs, par, st,
              log, log_row, full=True):  # fmt: skip
    """One physics step of ``nt`` ticks (``dt`` each; ``base``, ``ratio``: :func:`tick_time`)
    from ``tick`` (kernel between MuJoCo's two halves),
    then MuJoCo at the step's end: ``full``, its whole first half (``mj_step1``: the next
    step starts from it); else the positions alone (``mj_kinematics``: the contact events
    are read off the sites), for a state that is restored or extrapolated next."""
    h = nt * dt
    timestep[0] = h
    K.step(tick_time(tick, base, ratio, dt), h, w0 <= tick < w1, mj, legs, par, st, log, log_row)
    mj_step2(m_addr, d_addr)
    if full:
        mj_step1(m_addr, d_addr)
    else:
        mj_kinematics(m_addr, d_addr)


@_jit.njit(cache=True, inline="always")
def _event(z0, z1, push0, legs, st, site_xpos):
    """The first contact event within a sub-step, from the heights [m] and pushing flags at
    its two ends: -1 none; else the fraction [0, 1] of the sub-step at which it happened (a
    point entering or leaving the soil: where its height crosses zero, linearly; the
    pushing set changing: 0.5, a bisection). ``z0``, ``push0``: at its start; the heights at
    its end (MuJoCo's sites) are written into ``z1``, the flags are the kernel's."""
    first = 2.0
    n = legs.ix.shape[0]
    for i in range(n):
        for p in range(2):
            za = z0[i, p]
            zb = site_xpos[legs.ix[i, K.IX_HEEL + p], 2]
            z1[i, p] = zb
            if (za < 0.0) != (zb < 0.0):
                f = za / (za - zb)
                if f < first:
                    first = f
            if (push0[i, p] > 0.5) != (st.contact[i, p, K.ST_PUSH] > 0.5) and 0.5 < first:
                first = 0.5
    return -1.0 if first > 1.0 else first


@_jit.njit(cache=True, inline="always")
def _scaled(e, a, b, atol, rtol):
    """|e| against atol + rtol max(|a|, |b|)."""
    return abs(e) / (atol + rtol * max(abs(a), abs(b)))


@_jit.njit(cache=True, inline="always")
def _doubling_norm(qpos, qvel, force, stp, atol_q, atol_v, atol_f, rtol):
    """The error norm of step doubling: the halves' end state against the whole step's."""
    err = 0.0
    for c in range(qpos.shape[0]):
        err = max(err, abs(qpos[c] - stp.qpos[c]) / atol_q)
    for c in range(qvel.shape[0]):
        err = max(err, _scaled(qvel[c] - stp.qvel[c], qvel[c], stp.qvel[c], atol_v, rtol))
    for i in range(force.shape[0]):
        for k in range(4):
            fa, fb = force[i, K.FC_SENSED + k], stp.sensed[i, k]
            err = max(err, _scaled(fa - fb, fa, fb, atol_f, rtol))
    return err


@_jit.njit(cache=True, inline="always")
def _halves_norm(qvel, force, sv0, sv1, h1, h2, atol_q, atol_v, atol_f, rtol):
    """The error norm of the embedded estimate from the two halves (module docstring):
    positions: semi-implicit Euler against the trapezoidal rule over the two halves,
    (h1 (v1 - v0) + h2 (v2 - v1)) / 2; velocities and the sensed forces: the change of their
    rate between the halves, (h1 + h2) / 4 |(y2 - y1) / h2 - (y1 - y0) / h1|, the two
    halves' first-order error h^2 y''/ 2 with y'' from it. (All dofs are hinges or slides:
    qpos and qvel share their indices.)"""
    err = 0.0
    quarter = 0.25 * (h1 + h2)
    v0s, v1s = sv0.qvel, sv1.qvel
    for c in range(qvel.shape[0]):
        v0, v1, v2 = v0s[c], v1s[c], qvel[c]
        err = max(err, abs(h1 * (v1 - v0) + h2 * (v2 - v1)) / (2.0 * atol_q))
        ev = quarter * ((v2 - v1) / h2 - (v1 - v0) / h1)
        err = max(err, _scaled(ev, v1, v2, atol_v, rtol))
    for i in range(force.shape[0]):
        for k in range(4):
            c = K.FC_SENSED + k
            f0, f1, f2 = sv0.force[i, c], sv1.force[i, c], force[i, c]
            ef = quarter * ((f2 - f1) / h2 - (f1 - f0) / h1)
            err = max(err, _scaled(ef, f1, f2, atol_f, rtol))
    return err


@_jit.njit(cache=True, inline="always")
def _extrapolate(qpos, qvel, st, stp):
    """Local (Richardson) extrapolation of an accepted step: y = 2 y_halves - y_whole for
    MuJoCo's qpos and qvel and the force sensor's output (second order). The contact flags,
    touchdown points and the metric integrals stay the halves' (the integrals are left sums
    along the halves; extrapolating them too gave negative torque-square integrals, a NaN
    RMS, within the first 0.2 s of the default walk)."""
    for c in range(qpos.shape[0]):
        qpos[c] = 2.0 * qpos[c] - stp.qpos[c]
    for c in range(qvel.shape[0]):
        qvel[c] = 2.0 * qvel[c] - stp.qvel[c]
    for i in range(st.force.shape[0]):
        for k in range(4):
            c = K.FC_SENSED + k
            st.force[i, c] = 2.0 * st.force[i, c] - stp.sensed[i, k]


@_jit.njit(cache=True, _nrt=False, nogil=True)
def error_steps(
    m_addr, d_addr, timestep, warning, mj, legs, par, st, log, clock, sched, rule, marks, max_row,
    stp,
):  # fmt: skip
    """:func:`run_steps` under error control (``simulation.stepping: error``).

    Each step of H ticks is taken as two halves from a saved state (:func:`hexapod.plant.
    kernel.save` / ``restore``: MuJoCo's and the kernel's whole state). Its local error is
    estimated (``sched[SC_ESTIMATE]``) by step doubling (:func:`_doubling_norm`: the halves
    against the step taken whole from the same state, three evaluations; semi-implicit Euler
    is first order, so the halves' error is about that difference), with the accepted state
    extrapolated, 2 halves - whole (:func:`_extrapolate`, ``richardson``, the default; second
    order), or not (``doubling``); or from the two halves alone (:func:`_halves_norm`:
    semi-implicit Euler against the trapezoidal rule for positions, the change of rate
    between the halves for velocities and sensed forces; two evaluations, ``halves``). The
    norm is the largest over the state of |error| / scale: positions [m, rad] ``atol_q``;
    velocities [m/s, rad/s] and the sensed soil forces [N] ``atol + rtol * |value|``. A step
    with norm > 1 is rejected and retried shorter; the next step is H * min(grow, max(shrink,
    safety * norm^(-1/2))), between one tick (``simulation.min_step_s``) and
    ``sched[SC_COARSE]`` ticks. A one-tick step is taken once, unchecked; those the
    controller asked for itself (it wanted one tick or less: the tick limits the accuracy
    there) are counted in
    ``clock[CK_FLOOR]``.

    Contact events: a heel or toe entering or leaving the soil, or the pushing set changing,
    within a sub-step longer than ``sched[SC_EVENT]`` ticks (those in dt_s, or in
    ``simulation.event_precision_s``) rejects the step (a half that ends before the event is
    kept), and the step is retried ending at the event's estimated instant
    (the zero of the height, linearly; a bisection for the pushing set), so each event is
    located within that many ticks. A point above the ground that its rate would carry into it
    within the step shortens the step to end there.

    Only accepted sub-steps reach the metric integrals, the interval means and the log:
    a rejected step restores them with the rest of the state.
    """
    tps, end, w0, w1 = sched[SC_TPS], sched[SC_END], sched[SC_W0], sched[SC_W1]
    hmax = sched[SC_COARSE]
    ev_ticks = sched[SC_EVENT]  # a sub-step this short holding an event is kept
    dt = rule[RU_DT]
    base, ratio = rule[RU_BASE], sched[SC_RATIO]
    rtol, atol_q, atol_v, atol_f = rule[RU_RTOL], rule[RU_ATOL_Q], rule[RU_ATOL_V], rule[RU_ATOL_F]
    safety, grow, shrink = rule[RU_SAFETY], rule[RU_GROW], rule[RU_SHRINK]
    qpos, qvel, contact, hip_x0 = mj.qpos, mj.qvel, st.contact, legs.hip_x0
    site_xpos = mj.site_xpos
    body_dofs = legs.ix[:, K.IX_DOF]
    n = legs.ix.shape[0]
    sv0, sv1, ctl = stp.start, stp.mid, stp.ctl
    # heel and toe heights [m] at the start, the middle and the end of a step
    z_a, z_b, z_c = stp.heights[0], stp.heights[1], stp.heights[2]
    tick = clock[CK_TICK]
    row = clock[CK_ROW]
    hc = ctl[EC_H]
    cap = end  # a bound on the next attempt only (a located event), in ticks
    mj_step1(m_addr, d_addr)  # kinematics of the present state (idempotent)
    while tick < end and row < max_row:
        t = tick_time(tick, base, ratio, dt)
        if tick == w0:
            marks[0] = _mean_hip_x(qpos, body_dofs, hip_x0)
        if tick == w1:
            marks[1] = _mean_hip_x(qpos, body_dofs, hip_x0)
        limit = _limit(tick, tps, w0, w1, end)
        floored = hc < 2.0  # the controller's own proposal is one tick or less
        nt = int(hc)
        if nt > hmax:
            nt = hmax
        if nt < 1:
            nt = 1
        truncated = False
        if nt > cap:
            nt = cap
            truncated = True
        # a point above the ground that its rate carries into it within the step: end there
        predicted = False
        for i in range(n):
            for p in range(2):
                z = site_xpos[legs.ix[i, K.IX_HEEL + p], 2]
                vz = contact[i, p, K.ST_VZ]
                if z >= 0.0 and vz < 0.0 and -vz * nt * dt > z:
                    reach = int(z / (-vz * dt))
                    if reach < 1:
                        reach = 1
                    if reach < nt:
                        nt = reach
                        predicted = True
        if tick + nt > limit:
            nt = limit - tick
            truncated = True
        log_row = row if tick % tps == 0 else -1
        if nt == 1:  # the finest step: taken once, no estimate
            _sub_step(m_addr, d_addr, timestep, tick, 1, dt, base, ratio, w0, w1, mj, legs, par,
                      st, log, log_row)  # fmt: skip
            clock[CK_EVALS] += 1
            if floored:
                clock[CK_FLOOR] += 1
            used = 1
            err = 0.0
        else:
            K.save(mj, st, sv0)
            # MuJoCo's warnings of a bad state: a rejected attempt's do not count
            w_acc, w_vel, w_pos, w_ctrl = (warning[_BADQACC], warning[_BADQVEL],
                                           warning[_BADQPOS], warning[_BADCTRL])  # fmt: skip
            est = sched[SC_ESTIMATE]
            doubling = est != EST_HALVES
            rich = est == EST_RICHARDSON
            if doubling:  # the whole step: the estimate's other half (and the extrapolation's)
                timestep[0] = nt * dt
                K.step(t, nt * dt, False, mj, legs, par, st, log, -1)
                mj_step2(m_addr, d_addr)
                clock[CK_EVALS] += 1
                for c in range(qpos.shape[0]):
                    stp.qpos[c] = qpos[c]
                for c in range(qvel.shape[0]):
                    stp.qvel[c] = qvel[c]
                for i in range(n):
                    for k in range(4):
                        stp.sensed[i, k] = st.force[i, K.FC_SENSED + k]
                K.restore(sv0, mj, st)
            n1 = nt // 2
            n2 = nt - n1
            for i in range(n):
                for p in range(2):
                    z_a[i, p] = site_xpos[legs.ix[i, K.IX_HEEL + p], 2]
            _sub_step(m_addr, d_addr, timestep, tick, n1, dt, base, ratio, w0, w1, mj, legs, par,
                      st, log, log_row)  # fmt: skip
            ev1 = _event(z_a, z_b, sv0.contact[:, :, K.ST_PUSH], legs, st, site_xpos)
            K.save(mj, st, sv1)  # the middle (and its pushing flags)
            # its end's kinematics only: the step is then rejected (restored), kept with the
            # extrapolation (recomputed) or kept as it is (mj_step1 below)
            _sub_step(m_addr, d_addr, timestep, tick + n1, n2, dt, base, ratio, w0, w1, mj, legs,
                      par, st, log, -1, False)  # fmt: skip
            clock[CK_EVALS] += 2
            ev2 = _event(z_b, z_c, sv1.contact[:, :, K.ST_PUSH], legs, st, site_xpos)
            if doubling:
                err = _doubling_norm(qpos, qvel, st.force, stp, atol_q, atol_v, atol_f, rtol)
            else:
                err = _halves_norm(qvel, st.force, sv0, sv1, n1 * dt, n2 * dt, atol_q, atol_v,
                                   atol_f, rtol)  # fmt: skip
            if not err <= 1.0:  # (NaN too) rejected: shorter, from the same state
                K.restore(sv0, mj, st)
                warning[_BADQACC], warning[_BADQVEL] = w_acc, w_vel
                warning[_BADQPOS], warning[_BADCTRL] = w_pos, w_ctrl
                mj_step1(m_addr, d_addr)
                clock[CK_REJ_ERR] += 1
                f = safety / np.sqrt(err) if np.isfinite(err) else shrink
                hc = nt * max(shrink, min(1.0, f))
                cap = end
                if nt <= 2 and not np.isfinite(err):
                    if st.fault[K.FT_CODE] == K.FAULT_NONE:
                        st.fault[K.FT_CODE], st.fault[K.FT_T] = K.FAULT_STEP, t
                        st.fault[K.FT_H], st.fault[K.FT_VALUE] = nt * dt, err
                    clock[CK_STATUS] = DIVERGED
                    break
                continue
            used = nt
            if ev1 >= 0.0 and n1 > ev_ticks:  # an event within the first half: retry to it
                K.restore(sv0, mj, st)
                mj_step1(m_addr, d_addr)
                clock[CK_REJ_EVENT] += 1
                cap = max(1, int(ev1 * n1))
                continue
            if ev2 >= 0.0 and n2 > ev_ticks:  # within the second: keep the first half, go to it
                K.restore(sv1, mj, st)
                mj_step1(m_addr, d_addr)
                clock[CK_REJ_EVENT] += 1
                used = n1
                cap = max(1, int(ev2 * n2))
            elif rich:  # Richardson: 2 (halves) - (whole), second order
                _extrapolate(qpos, qvel, st, stp)
                mj_step1(m_addr, d_addr)
            else:  # the halves' end as it is
                mj_step1(m_addr, d_addr)
        # accepted: ``used`` ticks
        clock[CK_STEPS] += 1
        if used == 1:
            clock[CK_FINE] += 1
        elif predicted:
            clock[CK_IMPACT] += 1
        if w0 <= tick < w1:
            clock[CK_WIN_TICKS] += used
        if used == 1:  # an event crossed (or the finest step needed): restart small
            hc = max(2.0, hc * rule[RU_SHRINK])
            cap = end
        elif used == nt:
            cap = end
            f = grow if err <= 0.0 else safety / np.sqrt(err)
            f = max(shrink, min(grow, f))
            if not (truncated and f >= 1.0) and not predicted:
                hc = nt * f
            elif f < 1.0:
                hc = nt * f
            ctl[EC_ERR] = err
        tick += used
        if log_row >= 0:
            row += 1
        t_end = tick_time(tick, base, ratio, dt)
        if _diverged(t_end, used * dt, warning, log, log_row, qpos, qvel, legs, st, rule):
            clock[CK_STATUS] = DIVERGED
            break
    ctl[EC_H] = hc
    clock[CK_TICK] = tick
    clock[CK_ROW] = row


@_jit.njit(cache=True, _nrt=False, nogil=True)
def rule_steps(
    m_addr, d_addr, timestep, warning, mj, legs, par, st, log, clock, sched, rule, marks, max_row
):
    """:func:`run_steps` with the step rules of the module docstring (a fixed step when the
    coarse step is one tick)."""
    tps, end, w0, w1 = sched[SC_TPS], sched[SC_END], sched[SC_W0], sched[SC_W1]
    coarse = sched[SC_COARSE]
    dt, lead, settle = rule[RU_DT], rule[RU_LEAD], rule[RU_SETTLE]
    growth, approach = rule[RU_GROWTH], rule[RU_APPROACH]
    approach_accel = rule[RU_ACCEL]
    qpos, qvel, contact, hip_x0 = mj.qpos, mj.qvel, st.contact, legs.hip_x0
    body_dofs = legs.ix[:, K.IX_DOF]
    tick = clock[CK_TICK]
    row = clock[CK_ROW]
    while tick < end and row < max_row:
        t = tick * dt
        if tick == w0:
            marks[0] = _mean_hip_x(qpos, body_dofs, hip_x0)
        if tick == w1:
            marks[1] = _mean_hip_x(qpos, body_dofs, hip_x0)
        nt = 1
        capped = False
        if coarse > 1 and not fine_needed(t, contact, lead, settle):
            nt = coarse
            if growth > 0.0:  # after a touchdown the step grows from dt by growth * time
                grown = growth * since_touchdown(t, contact) / dt
                if grown < nt - 1:
                    nt = 1 + int(grown)
                    capped = nt > 1
            if approach > 0.0:  # a falling point closes on the ground geometrically
                cap = approach_ticks(contact, approach, approach_accel, dt)
                if cap < nt:
                    nt = cap
                    capped = nt > 1
        limit = (tick // tps + 1) * tps
        if tick < w0 and w0 < limit:
            limit = w0
        if tick < w1 and w1 < limit:
            limit = w1
        if end < limit:
            limit = end
        if tick + nt > limit:
            nt = limit - tick
        h = nt * dt
        timestep[0] = h
        log_row = row if tick % tps == 0 else -1
        in_window = w0 <= tick < w1
        mj_step1(m_addr, d_addr)
        K.step(t, h, in_window, mj, legs, par, st, log, log_row)
        mj_step2(m_addr, d_addr)
        clock[CK_STEPS] += 1
        if nt == 1:
            clock[CK_FINE] += 1
        elif capped:
            clock[CK_IMPACT] += 1
        if in_window:
            clock[CK_WIN_TICKS] += nt
        tick += nt
        if log_row >= 0:
            row += 1
        if _diverged(tick * dt, h, warning, log, log_row, qpos, qvel, legs, st, rule):
            clock[CK_STATUS] = DIVERGED
            break
    clock[CK_TICK] = tick
    clock[CK_ROW] = row


@_jit.njit(cache=True)
def raw_steps(m_addr, d_addr, steps):
    """``steps`` calls of MuJoCo's own ``mj_step`` and nothing else: the benchmark's floor."""
    for _ in range(steps):
        mj_step(m_addr, d_addr)
