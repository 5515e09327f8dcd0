"""The compiled step loop: ``mj_step1`` -> kernel -> ``mj_step2`` with the step-size rule.

Time is counted in integer *ticks* of the base step ``simulation.dt_s``; every physics step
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

import mujoco
import numba as nb
import numpy as np

from hexapod.plant import kernel as K
from hexapod.plant.mjc import mj_step, mj_step1, mj_step2

# clock (int64): where the loop is.
CK_TICK, CK_ROW, CK_STEPS, CK_FINE, CK_WIN_TICKS, CK_STATUS, CK_IMPACT = 0, 1, 2, 3, 4, 5, 6
NCK = 7
# schedule (int64): ticks of the run.
SC_TPS, SC_END, SC_W0, SC_W1, SC_COARSE = 0, 1, 2, 3, 4
NSC = 5
# rule (float64): dt [s], touchdown lead [s], contact settle [s], max depth [m], step growth
# after a touchdown [s/s], approach fraction [-], approach acceleration bound [m/s^2].
RU_DT, RU_LEAD, RU_SETTLE, RU_MAXDEPTH, RU_GROWTH, RU_APPROACH, RU_ACCEL = 0, 1, 2, 3, 4, 5, 6
NRU = 7
# status codes
OK, DIVERGED = 0, 1
# MuJoCo warnings that mean the state is lost (frozen into the compiled code; the cache is
# tied to the pinned mujoco minor version's enum).
_BADQPOS = int(mujoco.mjtWarning.mjWARN_BADQPOS)
_BADQVEL = int(mujoco.mjtWarning.mjWARN_BADQVEL)
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
_BADCTRL = int(mujoco.mjtWarning.mjWARN_BADCTRL)


@nb.njit(cache=True)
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


@nb.njit(cache=True)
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


@nb.njit(cache=True)
def since_touchdown(t, contact):
    """Time [s] since the latest touchdown of any heel or toe (inf before the first)."""
    n = contact.shape[0]
    latest = -np.inf
    for i in range(n):
        for p in range(2):
            if contact[i, p, K.ST_T_TOUCH] > latest:
                latest = contact[i, p, K.ST_T_TOUCH]
    return t - latest


@nb.njit(cache=True)
def _mean_hip_x(qpos, body_dofs, hip_x0):
    s = 0.0
    for i in range(body_dofs.shape[0]):
        s += hip_x0[i] + qpos[body_dofs[i]]
    return s / body_dofs.shape[0]


@nb.njit(cache=True, _nrt=False, nogil=True)
def run_steps(
    m_addr, d_addr, timestep, warning, mj, legs, par, st, log, clock, sched, rule, marks, max_row
):
    """Advance until ``clock[CK_ROW] == max_row`` samples are logged, the run ends, or the
    state diverges (``clock[CK_STATUS] = DIVERGED``; the offending row is the last logged).

    ``mj``, ``legs``, ``par``, ``st``: the kernel's named blocks (:mod:`hexapod.plant.kernel`);
    ``log`` the timeseries rows; ``clock``, ``sched``, ``rule``: CK_*, SC_*, RU_* above;
    ``marks`` (2): the mean hip x [m] at the analysis window's ends.

    Compiled with ``nogil=True``: it allocates nothing (``_nrt=False``) and touches no
    Python object once its arguments are unboxed, so it runs without the GIL and the
    recordings' writer threads (:mod:`hexapod.observers.recording`) encode the previous
    rows on the other core meanwhile."""
    tps, end, w0, w1 = sched[SC_TPS], sched[SC_END], sched[SC_W0], sched[SC_W1]
    coarse = sched[SC_COARSE]
    dt, lead, settle, max_depth = rule[RU_DT], rule[RU_LEAD], rule[RU_SETTLE], rule[RU_MAXDEPTH]
    growth, approach = rule[RU_GROWTH], rule[RU_APPROACH]
    approach_accel = rule[RU_ACCEL]
    qpos, qvel, contact, hip_x0 = mj.qpos, mj.qvel, st.contact, legs.hip_x0
    body_dofs = legs.ix[:, K.IX_DOF]
    n = legs.ix.shape[0]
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
        bad = warning[_BADQACC] > 0 or warning[_BADCTRL] > 0
        if log_row >= 0:
            row += 1
            if warning[_BADQPOS] > 0 or warning[_BADQVEL] > 0:
                bad = True
            out = log[log_row]
            for c in range(out.shape[0]):
                if not np.isfinite(out[c]):
                    bad = True
            for c in range(qvel.shape[0]):
                if not np.isfinite(qvel[c]):
                    bad = True
            for i in range(n):
                col = 1 + i * K.NLEGCOL + K.LC_DEPTH
                if out[col] > max_depth or out[col + 1] > max_depth:
                    bad = True
        if bad:
            clock[CK_STATUS] = DIVERGED
            break
    clock[CK_TICK] = tick
    clock[CK_ROW] = row


@nb.njit(cache=True)
def raw_steps(m_addr, d_addr, steps):
    """``steps`` calls of MuJoCo's own ``mj_step`` and nothing else: the benchmark's floor."""
    for _ in range(steps):
        mj_step(m_addr, d_addr)
