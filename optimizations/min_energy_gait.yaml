# Minimum energy per distance E_av at V_F = 1 m/s over the gait of the paper's hexapod
# (motor-driven ankle, Table 2 gains, compact clay), with the hips kept on their path and
# the actuators out of saturation. The base is the paper's Table 2 gait (wave, beta = 0.5,
# L_S = 1 m, H_B = 0.9 m, F_C = 0.1 m): it is one member of the first generation.
#   hexapod optimize optimizations/min_energy_gait.yaml [--backend ray] [--workers N]
name: min_energy_gait
base: ../scenarios/paper_motor_ankle.yaml
set:
  simulation.duration_s: 3.0      # one gait cycle skipped, then at least one whole cycle
  output.rerun: false
  output.mcap: false
variables:
  locomotion.duty_factor: [0.5, 0.8]        # beta
  locomotion.step_length_m: [0.5, 1.5]      # L_S (cycle T = L_S / V_F)
  locomotion.body_height_m: [0.7, 1.0]      # H_B; poses out of reach are infeasible
  locomotion.foot_clearance_m: [0.02, 0.2]  # F_C
objective: energy_per_distance_J_m
constraints:
  - hip_error_rms_z_m <= 0.01               # the hip within 1 cm (RMS) of its path
  - saturated_fraction.hip <= 0.01          # actuators saturated < 1 % of the time
  - saturated_fraction.knee <= 0.01
  - saturated_fraction.ankle <= 0.01
  - mean_forward_speed_m_s >= 0.95          # the robot keeps its 1 m/s
algorithm:
  method: differential_evolution
  seed: 0
  popsize: 4          # x 4 variables = 16 points per generation
  maxiter: 30
  tol: 0.005
confirm:
  dt_s: 2.5e-6        # the best (and the base) re-run at a fixed 2.5e-6 s step
