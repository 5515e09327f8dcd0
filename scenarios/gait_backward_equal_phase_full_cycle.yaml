# The paper's motor-ankle hexapod in the backward equal phase full cycle gait (beta = 0.5).
base: paper_motor_ankle.yaml
name: gait_backward_equal_phase_full_cycle
locomotion:
  gait: backward_equal_phase_full_cycle
