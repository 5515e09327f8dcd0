# The paper's motor-ankle hexapod in the backward wave gait (beta = 0.5).
base: paper_motor_ankle.yaml
name: gait_backward_wave
locomotion:
  gait: backward_wave
