# The paper's hexapod with all three leg joints motor-driven (Table 2, right column),
# walking on compact clay (Table 1) in the tripod gait (wave, beta = 0.5) for 4 s.
# Every value here is also the built-in default: `hexapod run` with no file runs this case.
name: paper_motor_ankle
locomotion:
  gait: wave
  duty_factor: 0.5
  step_length_m: 1.0
  body_height_m: 0.9
  foot_clearance_m: 0.1
  speed_m_s: 1.0
  foot_angle_rad: 0.0
ground:
  preset: compact_clay
control:
  law: cascade
  kp: [8000.0, 500.0, 100.0]
  kd: [60.0, 40.0, 2.5]
  force_gain: 0.9
  torque_max_Nm: 400.0
ankle:
  mode: motor
simulation:
  duration_s: 4.0
