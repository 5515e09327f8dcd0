# A quadruped (n = 4) with the same segment mass as the hexapod (M_b / n = 14.67 kg) in a
# four-beat wave gait (beta = 0.75: three feet on the ground at a time); the body is
# lowered to 0.85 m so that the longer stroke (beta L_S = 0.75 m) stays within reach.
base: paper_motor_ankle.yaml
name: quadruped
robot:
  legs: 4
  body_mass_kg: 58.666667
locomotion:
  gait: wave
  duty_factor: 0.75
  body_height_m: 0.85
