# The paper's motor-ankle walk on a Hunt-Crossley soil (hunt_crossley.py) instead of the
# linear-spring, non-linear-damper soil of eq. (10)-(11). The stiffness is chosen so that
# the standing robot sinks about as deep as on compact clay (~50 um at ~170 N per point:
# k = 170 / (5e-5)^1.5), the damping lambda = 1.5 s/m * k.
base: ../../scenarios/paper_motor_ankle.yaml
name: hunt_crossley_soil
ground:
  law: hunt_crossley.py:law
  law_params:
    stiffness: 4.8e8
    exponent: 1.5
    damping: 7.2e8
    stiffness_x: 1302152.0
    damping_x: 2.0e9
