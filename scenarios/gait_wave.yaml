# The paper's motor-ankle hexapod in the wave gait (beta = 0.5).
base: paper_motor_ankle.yaml
name: gait_wave
locomotion:
  gait: wave
