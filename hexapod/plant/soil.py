"""Soil block: the foot-ground model of eq. (10)-(11) at each leg's heel and toe.

Force law (eq. 10), per contact point with touchdown point (x_0, y_0 = 0, the ground) and
penetration depth delta = -(z - 0) >= 0 [m]::

    f_x = -K_x (x - x_0) - B'_x delta^v_x  xdot        (10a)
    f_z = -K_z (z - 0)   - B'_z delta^v_z  zdot        (10b)

with the non-linear damping coefficients of eq. (11), B'_eta = B_eta / Delta_max^v_eta, so
that at the depth Delta_max the damping equals the linear soil's B_eta. The ground only
pushes (f_z >= 0); a point leaves contact when it rises above the ground and takes a new
touchdown point at its next touchdown.

Numerics. The damping is enormous for the 0.1 kg foot (B / m ~ 1e7 1/s), so the force is
integrated *implicitly*: each step solves for the forces with the end-of-step velocity
v+ = v + h M^-1 (f0 + J^T F) (MuJoCo's semi-implicit Euler, which this must match), the
damping and, by backward Euler, the spring too (delta+ = delta - h zdot+)::

    F = a - C J v+,   a = (-K_x (x - x_0), K_z delta),   C = diag(B'_x delta^v_x + K_x h,
                                                                B'_z delta^v_z + K_z h)

so ``(I + h C G) F = a - C w`` with G = J M^-1 B and w = J (v + h M^-1 f0), where B F is
the generalized force the soil forces produce: J^T F, less what the controller's force loop
feeds back within the same step (:mod:`hexapod.plant.kernel`). Which points
push is a complementarity problem (f_z >= 0 for pushing points, f_z < 0 would result for the
others); each leg has two points, so every subset is tried and the consistent one kept.
The legs are inertially independent (M is block diagonal, one 5x5 block per leg: segment
x, z and three hinges), so each leg's problem is solved alone. The forces are then applied
through ``qfrc_applied``; MuJoCo's Euler step reproduces exactly the v+ used here.

Units: SI (m, N, N/m, Ns/m, s).
"""

from __future__ import annotations

import numba as nb
import numpy as np

#: Indices into the soil-parameter vector.
SOIL_PARAMS = ("Kx", "Kz", "Bx_nl", "Bz_nl", "vx", "vz")


def nonlinear_damping(linear_damping: float, max_penetration_m: float, exponent: float) -> float:
    """Eq. (11): B' such that B' Delta_max^v = B (the linear soil's damping) [N s / m^(1+v)]."""
    return linear_damping / max_penetration_m**exponent


def soil_params(scenario) -> np.ndarray:
    """The SOIL_PARAMS vector of a scenario (ground section, Delta_max default)."""
    g = scenario.ground
    dmax = scenario.max_penetration_m
    vx, vz = g.value("exponent_x"), g.value("exponent_z")
    return np.array(
        [
            g.value("stiffness_x_N_m"),
            g.value("stiffness_z_N_m"),
            nonlinear_damping(g.value("damping_x_Ns_m"), dmax, vx),
            nonlinear_damping(g.value("damping_z_Ns_m"), dmax, vz),
            vx,
            vz,
        ]
    )


@nb.njit(cache=True)
def point_force(x_rel, z, vx, vz, sp):
    """Eq. (10a)-(10b) evaluated at a state: (f_x, f_z) [N] on a point at depth -z.

    ``x_rel`` = x - x_0 [m], z the height above the ground [m] (< 0 in the soil), velocities
    [m/s]. Zero force above the ground; the vertical force is clipped at zero (no pull).
    This is the explicit law; the simulation uses its implicit form (module docstring).
    """
    delta = -z
    if delta <= 0.0:
        return 0.0, 0.0
    fz = sp[1] * delta - sp[3] * delta ** sp[5] * vz
    if fz <= 0.0:
        return 0.0, 0.0
    fx = -sp[0] * x_rel - sp[2] * delta ** sp[4] * vx
    return fx, fz


@nb.njit(cache=True)
def _cholesky(a, n):
    """In-place lower Cholesky factor of the SPD matrix a[:n, :n]."""
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        a[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / a[j, j]


@nb.njit(cache=True)
def _chol_solve(lo, b, n):
    """Solve (L L^T) x = b in place (b a vector of length n)."""
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= lo[i, k] * b[k]
        b[i] = s / lo[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= lo[k, i] * b[k]
        b[i] = s / lo[i, i]


@nb.njit(cache=True)
def _gauss_solve(a, b, n):
    """Solve a[:n,:n] x = b[:n] in place by elimination with partial pivoting."""
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(a[r, c]) > abs(a[p, c]):
                p = r
        if p != c:
            for k in range(n):
                a[c, k], a[p, k] = a[p, k], a[c, k]
            b[c], b[p] = b[p], b[c]
        for r in range(c + 1, n):
            f = a[r, c] / a[c, c]
            for k in range(c, n):
                a[r, k] -= f * a[c, k]
            b[r] -= f * b[c]
    for r in range(n - 1, -1, -1):
        s = b[r]
        for k in range(r + 1, n):
            s -= a[r, k] * b[k]
        b[r] = s / a[r, r]


# Candidate pushing sets of a leg (vertical force on), tried in order: both, heel, toe, none.
_SETS = ((0, 1), (0, -1), (1, -1), (-1, -1))


@nb.njit(cache=True)
def _solve_set(set_index, x_on, a, c, w, g, h, sys, rhs, rows, force):
    """Forces (4) with x rows of the penetrating points and z rows of ``_SETS[set_index]``."""
    p0, p1 = _SETS[set_index]
    nr = 0
    for p in range(2):
        if x_on[p] != 0:
            rows[nr] = 2 * p
            nr += 1
        if p == p0 or p == p1:
            rows[nr] = 2 * p + 1
            nr += 1
    for r in range(nr):
        rr = rows[r]
        rhs[r] = a[rr] - c[rr] * w[rr]
        for q in range(nr):
            sys[r, q] = h * c[rr] * g[rr, rows[q]]
        sys[r, r] += 1.0
    _gauss_solve(sys, rhs, nr)
    for k in range(4):
        force[k] = 0.0
    for r in range(nr):
        force[rows[r]] = rhs[r]
    return nr


@nb.njit(cache=True)
def free_motion(m5, f0, lo, y0, ymat):
    """No soil force: y0 = M^-1 f0 and M^-1 B = 0 (ymat), where :func:`solve_leg_views`
    leaves them, so that v+ = v + h (y0 + Y F) holds either way; lo (5x5) scratch."""
    for i in range(5):
        y0[i] = f0[i]
        for k in range(5):
            lo[i, k] = m5[i, k]
        for k in range(4):
            ymat[i, k] = 0.0
    _cholesky(lo, 5)
    _chol_solve(lo, y0, 5)


@nb.njit(cache=True)
def solve_leg(m5, f0, v, jac, bmat, a, c, x_on, h, curv, force, work, rows):
    """Implicit complementarity contact solve for one leg (module docstring).

    m5 (5x5) the leg's mass-matrix block [kg, kg m, kg m^2]; f0 (5) the generalized forces
    other than soil [N, Nm]; v (5) velocities; jac (4x5) rows heel x, heel z, toe x, toe z;
    bmat (5x4) the generalized force of the soil forces F: J^T, or J^T less the part the
    force loop of the controller feeds back at once (B F is added to f0);
    a (4), c (4) the affine force law F = a - c * (J v+); x_on (2) whether heel / toe is
    in the soil (its horizontal force of eq. 10a acts); h the timestep [s]; curv (4) the
    curvature of each point's path over the step: p(q + h v) - p(q) - h J v [m], added to
    the straight-line move h J v+ so that the law sees where the point really ends.
    The vertical forces are complementary: f_z >= 0 where it acts, and where it does not,
    the law would pull. Writes force (4) and returns (set index 0..3 of the points whose
    vertical force acts: both/heel/toe/none, 1 if no set was consistent and the fallback
    rule chose). Scratch: work (9, 16) float, rows (4) int.
    """
    return solve_leg_views(m5, f0, v, jac, bmat, a, c, x_on, h, curv, force, work[:5, :5],
                           work[:5, 5], work[:5, 6:10], work[:5, 10], work[5:9, 0:4],
                           work[5:9, 4:8], work[5:9, 8], work[5:9, 9], rows)  # fmt: skip


@nb.njit(cache=True)
def solve_leg_views(m5, f0, v, jac, bmat, a, c, x_on, h, curv, force, lo, y0, ymat, col, g,
                    sys, w, rhs, rows):  # fmt: skip
    """:func:`solve_leg` on scratch views made once by the caller (the per-step kernel):
    lo (5x5), y0 (5), ymat (5x4), col (5), g (4x4), sys (4x4), w (4), rhs (4), rows (4)."""
    for i in range(5):
        y0[i] = f0[i]
        for k in range(5):
            lo[i, k] = m5[i, k]
    _cholesky(lo, 5)
    _chol_solve(lo, y0, 5)
    for r in range(4):  # Y = M^-1 B
        for i in range(5):
            col[i] = bmat[i, r]
        _chol_solve(lo, col, 5)
        for i in range(5):
            ymat[i, r] = col[i]
    for r in range(4):  # G = J Y, w = J (v + h M^-1 f0)
        s = 0.0
        for i in range(5):
            s += jac[r, i] * (v[i] + h * y0[i])
        w[r] = s + curv[r] / h
        for q in range(4):
            s = 0.0
            for i in range(5):
                s += jac[r, i] * ymat[i, q]
            g[r, q] = s
    fallback = -1
    for set_index in range(4):
        _solve_set(set_index, x_on, a, c, w, g, h, sys, rhs, rows, force)
        p0, p1 = _SETS[set_index]
        ok = True
        for p in (p0, p1):  # pushing points push
            if p >= 0 and force[2 * p + 1] < 0.0:
                ok = False
        if not ok:
            continue
        if fallback < 0:
            fallback = set_index
        for p in range(2):  # the others would pull
            if p == p0 or p == p1:
                continue
            rz = 2 * p + 1
            s = w[rz]
            for k in range(4):
                s += h * g[rz, k] * force[k]
            if a[rz] - c[rz] * s >= 0.0:
                ok = False
        if ok:
            return set_index, 0
    # No set is consistent (not expected: the problem is a mixed LCP with a positive
    # definite matrix, C^-1 + h G): keep the largest set whose pushing points push.
    if fallback < 0:
        fallback = 3
    _solve_set(fallback, x_on, a, c, w, g, h, sys, rhs, rows, force)
    return fallback, 1
