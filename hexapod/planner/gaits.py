"""Gait phase tables: which fraction of a cycle each leg's placement lags leg 1's.

Input: gait name, duty factor beta (for the wave gaits), number of legs n.
Output: phase vector phi_i in [0, 1) for i = 1..n (index 0 is leg 1).

Numbering (Song & Waldron): legs 1-2 front pair, 3-4 the next, ...; odd legs left, even
right. Each right leg runs half a cycle from its left partner: phi_{2m+2} = F(phi_{2m+1} + 1/2)
with F the fractional part. For the left legs m = 0, 1, ..., n/2 - 1 (legs 2m + 1):

===================================  ==================  ===============================
gait                                 phi_{2m+1}          hexapod phi_1, phi_3, phi_5
===================================  ==================  ===============================
wave                                 F(m beta)           0, F(beta), F(2 beta)
backward wave                        F(-m beta)          0, F(-beta), F(-2 beta)
equal phase half cycle               F(-m / n)           0, 5/6, 4/6
backward equal phase half cycle      F(m / n)            0, 1/6, 2/6
equal phase full cycle               F(-2 m / n)         0, 2/3, 1/3
backward equal phase full cycle      F(2 m / n)          0, 1/3, 2/3
===================================  ==================  ===============================

The hexapod column is the reconstruction in MODEL-NOTES.md (Song & Waldron, "Machines that
Walk", 1989, could not be checked); the general-n column is the rule that reproduces it.
With beta = 1/2 the wave gait is the tripod gait ({1, 4, 5} and {2, 3, 6} in phase).

References:
    S.-M. Song, K. J. Waldron, Machines that Walk (MIT Press, 1989), ch. 2.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12

#: The paper's six gaits (Section 2), in the order of the table above.
GAITS = (
    "wave",
    "backward_wave",
    "equal_phase_half_cycle",
    "backward_equal_phase_half_cycle",
    "equal_phase_full_cycle",
    "backward_equal_phase_full_cycle",
)


def _frac(x: np.ndarray) -> np.ndarray:
    f = np.mod(x, 1.0)
    f[np.abs(f - 1.0) < _EPS] = 0.0  # F(1 - tiny) -> 0 so equal gaits compare equal
    f[np.abs(f) < _EPS] = 0.0
    return f


def gait_phases(gait: str, duty_factor: float, legs: int) -> np.ndarray:
    """Phase vector of a named gait (see the module table), leg 1 first."""
    if legs < 2 or legs % 2:
        raise ValueError(f"legs must be an even number >= 2, got {legs}")
    if not 0.0 < duty_factor < 1.0:
        raise ValueError(f"duty_factor must lie in (0, 1), got {duty_factor}")
    m = np.arange(legs // 2, dtype=float)
    n = float(legs)
    left = {
        "wave": m * duty_factor,
        "backward_wave": -m * duty_factor,
        "equal_phase_half_cycle": -m / n,
        "backward_equal_phase_half_cycle": m / n,
        "equal_phase_full_cycle": -2.0 * m / n,
        "backward_equal_phase_full_cycle": 2.0 * m / n,
    }.get(gait)
    if left is None:
        raise ValueError(f"unknown gait {gait!r}")
    phases = np.empty(legs)
    phases[0::2] = _frac(left)
    phases[1::2] = _frac(phases[0::2] + 0.5)
    return phases


def support_intervals(phase: float, cycle_s: float, duty_factor: float, t_end: float):
    """Planned (touchdown, lift-off) times [s] of one leg that overlap [0, t_end]."""
    out = []
    k = int(np.floor(-phase)) - 1
    while True:
        t_td = (phase + k) * cycle_s
        t_lo = t_td + duty_factor * cycle_s
        if t_td > t_end:
            break
        if t_lo >= 0.0:
            out.append((t_td, t_lo))
        k += 1
    return out
