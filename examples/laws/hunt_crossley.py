"""A contact law that is not the paper's: Hunt & Crossley (1975) in the vertical direction.

    f_z = k delta^n + lambda delta^n deltadot,    deltadot = -vz      (delta > 0)
    f_x = -k_x (x - x_0) - b_x delta^n vx

The damping vanishes with the depth (no force jump at touchdown, unlike the linear
Kelvin-Voigt soil) and the stiffness hardens as delta^n (Hertzian contact for n = 1.5).

For the implicit step the law is written in the affine form of :mod:`hexapod.laws`,
F = a - c v+, by linearising the spring about the step's start with backward Euler,
delta+ = delta - h vz+:

    a_z = k delta^n,   c_z = k n delta^(n-1) h + lambda delta^n
    a_x = -k_x (x - x_0),   c_x = k_x h + b_x delta^n

Above the ground it gives no force (a = c = 0): a point that lands within a step is caught
at the next one (the adaptive step closes on each touchdown, so this costs little).

Units: k [N/m^n], lambda [N s/m^(n+1)], k_x [N/m], b_x [N s/m^(n+1)].

Reference: K. H. Hunt, F. R. E. Crossley, "Coefficient of restitution interpreted as damping
in vibroimpact", J. Appl. Mech. 42 (1975) 440-445.
"""

from hexapod import laws as L


@L.contact_law("stiffness", "exponent", "damping", "stiffness_x", "damping_x")
def law(leg, point, x, p, out):
    k, n, lam, kx, bx = p[0], p[1], p[2], p[3], p[4]
    depth, h = x[L.GI_DEPTH], x[L.GI_H]
    if depth <= 0.0:
        out[L.GO_AX] = 0.0
        out[L.GO_AZ] = 0.0
        out[L.GO_CX] = 0.0
        out[L.GO_CZ] = 0.0
        return
    dn = depth**n
    out[L.GO_AZ] = k * dn
    out[L.GO_CZ] = k * n * (dn / depth) * h + lam * dn
    out[L.GO_AX] = -kx * x[L.GI_XREL]
    out[L.GO_CX] = kx * h + bx * dn
