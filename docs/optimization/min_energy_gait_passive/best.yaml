# best feasible scenario of optimizations/min_energy_gait_passive.yaml: energy_per_distance_J_m = 542.903
name: min_energy_gait_passive-best
robot:
  legs: 6
  stroke_pitch_m: 1.0
  thigh_length_m: 0.5
  shank_length_m: 0.5
  foot_length_m: 0.1
  foot_offset_m: 0.0
  body_mass_kg: 88.0
  thigh_mass_kg: 1.0
  shank_mass_kg: 1.0
  foot_mass_kg: 0.1
  body_stiffness_x_N_m: 100000.0
  body_stiffness_z_N_m: 10000.0
  body_damping_x_Ns_m: 1000.0
  body_damping_z_Ns_m: 100.0
  lateral_offset_m: 0.3
  gravity_m_s2: 9.81
locomotion:
  gait: wave
  phases: null
  duty_factor: 0.5191112162199074
  step_length_m: 0.969617184329193
  body_height_m: 0.8339787001053124
  foot_clearance_m: 0.08641636993674834
  speed_m_s: 1.0
  foot_angle_rad: 0.0
ground:
  preset: compact_clay
  stiffness_x_N_m: 1302152.0
  stiffness_z_N_m: 1705199.0
  damping_x_Ns_m: 2364932.0
  damping_z_Ns_m: 2706233.0
  exponent_x: 1.0
  exponent_z: 0.9
  max_penetration_m: 4.822926825549393e-05
  law: paper
  law_params: {}
control:
  law: cascade
  law_params: {}
  kp:
  - 8000.0
  - 500.0
  - 100.0
  kd:
  - 60.0
  - 40.0
  - 2.5
  force_gain: 0.9
  torque_max_Nm: 400.0
  force_sensor:
    time_constant_s: 0.001
ankle:
  mode: passive
  stiffness_Nm_rad: 5.0
  damping_Nms_rad: 2.5
  spring_rest_rad: null
simulation:
  duration_s: 3.0
  stepping: error
  dt_s: 2.5e-06
  dt_max_s: 0.001
  tolerance:
    rtol: 0.001
    atol_m: 5.0e-06
    atol_m_s: 0.001
    atol_N: 1.0
  error_estimate: richardson
  check_convergence: false
  dt_coarse_s: 0.0005
  step_growth: 0.02
  approach_fraction: 0.5
  approach_accel_m_s2: 1000.0
  touchdown_lead_s: 0.0005
  contact_settle_s: 0.0
  skip_cycles: 1
  seed: 0
  loop: compiled
output:
  rate_hz: 1000.0
  scene_rate_hz: 100.0
  timeseries: parquet
  rerun: false
  mcap: false
