# The paper's motor-ankle hexapod in the equal phase half cycle gait (beta = 0.5).
base: paper_motor_ankle.yaml
name: gait_equal_phase_half_cycle
locomotion:
  gait: equal_phase_half_cycle
