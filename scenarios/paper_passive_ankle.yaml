# The paper's hexapod with hip and knee motor-driven and a passive spring-dashpot ankle,
# eq. (8), K_3 = 5 Nm/rad, B_3 = 2.5 Nms/rad (Table 2, left column). Otherwise as
# paper_motor_ankle.yaml.
name: paper_passive_ankle
control:
  law: cascade
  kp: [8000.0, 500.0, 100.0]   # Kp_3 unused with a passive ankle
  kd: [60.0, 40.0, 2.5]
ankle:
  mode: passive
  stiffness_Nm_rad: 5.0
  damping_Nms_rad: 2.5
simulation:
  duration_s: 4.0
