"""The paper's numbers, in one place.

Every number of Table 1 ("System parameters") and Table 2 ("Controller parameters") of
Silva, Machado & Jesus (2006) lives here, in SI units, and nowhere else: the scenario
defaults (:mod:`hexapod.scenario`) point at these constants, the MJCF model is generated
from the scenario, and the controllers read their gains from the scenario.

References:
    M. F. Silva, J. A. T. Machado, I. S. Jesus, "Modeling and simulation of walking robots
    with 3 dof legs", Proc. 25th IASTED MIC, 2006. Table 1 and Table 2.
"""

from __future__ import annotations

from types import MappingProxyType

#: Table 1, "Robot model parameters" (SI units).
TABLE1_ROBOT = MappingProxyType(
    {
        "stroke_pitch_m": 1.0,  # S_P
        "thigh_length_m": 0.5,  # L_i1
        "shank_length_m": 0.5,  # L_i2
        "foot_length_m": 0.1,  # L_i3
        "foot_offset_m": 0.0,  # O_i
        "body_mass_kg": 88.0,  # M_b
        "thigh_mass_kg": 1.0,  # M_i1
        "shank_mass_kg": 1.0,  # M_i2
        "foot_mass_kg": 0.1,  # M_i3
        "body_stiffness_x_N_m": 1e5,  # K_xH
        "body_stiffness_z_N_m": 1e4,  # K_yH (the paper's y is our z)
        "body_damping_x_Ns_m": 1e3,  # B_xH
        "body_damping_z_Ns_m": 1e2,  # B_yH
    }
)

#: Table 1, "Locomotion parameters" (SI units; beta as a fraction).
TABLE1_LOCOMOTION = MappingProxyType(
    {
        "duty_factor": 0.5,  # beta = 50 %
        "step_length_m": 1.0,  # L_S
        "body_height_m": 0.9,  # H_B
        "foot_clearance_m": 0.1,  # F_C
        "speed_m_s": 1.0,  # V_F (so T = L_S / V_F = 1 s)
    }
)

#: Table 1, "Ground parameters": compact clay. The exponents are those of eq. (11).
COMPACT_CLAY = MappingProxyType(
    {
        "stiffness_x_N_m": 1302152.0,  # K_xF
        "stiffness_z_N_m": 1705199.0,  # K_yF
        "damping_x_Ns_m": 2364932.0,  # B_xF
        "damping_z_Ns_m": 2706233.0,  # B_yF
        "exponent_x": 1.0,  # v_x, eq. (11)
        "exponent_z": 0.9,  # v_y, eq. (11) and Table 1 "v"
    }
)

#: Named soil presets. Table 1 gives only compact clay.
SOIL_PRESETS = MappingProxyType({"compact_clay": COMPACT_CLAY})

#: Table 2, left column: ankle (j = 3) passive. Kp/Kd for hip (1) and knee (2);
#: K_3 [Nm/rad], B_3 [Nms/rad] of the ankle spring-dashpot, eq. (8).
TABLE2_PASSIVE = MappingProxyType(
    {"kp": (8000.0, 500.0), "kd": (60.0, 40.0), "K3_Nm_rad": 5.0, "B3_Nms_rad": 2.5}
)

#: Table 2, right column: ankle motor-driven. Kp [Nm/rad], Kd [Nms/rad] for hip, knee, ankle.
TABLE2_ACTIVE = MappingProxyType({"kp": (8000.0, 500.0, 100.0), "kd": (60.0, 40.0, 2.5)})

#: Section 5.1: inner force-loop gain G_c2 (Kp_j = 0.9) and actuator limit of eq. (7).
FORCE_LOOP_GAIN = 0.9
TORQUE_MAX_NM = 400.0

#: Standard gravity [m/s^2] (the paper does not state its value).
GRAVITY_M_S2 = 9.81

#: Not the paper's: the default tolerance of the error-controlled step
#: (``simulation.tolerance``, :func:`hexapod.plant.loop.error_steps`), chosen so that the
#: bench's indices stay within their stated tolerances of a 5e-7 s fixed step
#: (docs/bench.md, "Convergence").
STEP_TOLERANCE = MappingProxyType({"rtol": 1e-3, "atol_m": 5e-6, "atol_m_s": 1e-3, "atol_N": 1.0})

#: Not the paper's: under error control the shortest step (the time quantum every step is a
#: whole number of, ``simulation.min_step_s`` when null) is ``simulation.dt_s`` / this, the
#: contact events still located within dt_s. Some walks are limited by the shortest step,
#: not by the tolerance: their feet chatter, and a step the controller wants shorter is
#: taken at the shortest, unchecked (docs/model.md, "What dt_s limits") [-].
MIN_STEP_DIVISOR = 10

#: The error controller's constants (standard values, e.g. Hairer, Norsett & Wanner, Solving
#: ODEs I, II.4): the safety factor on the optimal step and the bounds on its change per
#: step [-].
STEP_CONTROLLER = MappingProxyType({"safety": 0.9, "grow": 2.0, "shrink": 0.2})

#: Not the paper's: the convergence check (``simulation.check_convergence``,
#: ``hexapod run --check-convergence``, :mod:`hexapod.convergence`) runs a scenario again
#: with every ``simulation.tolerance`` times this factor (``stepping: fixed`` / ``rules``:
#: the steps divided by its inverse, 10) [-].
CONVERGENCE_CHECK_FACTOR = 0.1
