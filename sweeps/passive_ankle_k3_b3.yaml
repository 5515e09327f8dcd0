# The paper's passive-ankle study (Section 5.1): ankle stiffness K_3 over six decades and
# a few dampings B_3, everything else as the paper's passive-ankle case.
#   hexapod sweep sweeps/passive_ankle_k3_b3.yaml [--backend ray]
name: passive_ankle_k3_b3
base: ../scenarios/paper_passive_ankle.yaml
set:
  simulation.duration_s: 3.0
  output.rerun: false
  output.mcap: false
grid:
  ankle.stiffness_Nm_rad: [0, 0.1, 0.5, 1, 3, 5, 10, 100, 1000]
  ankle.damping_Nms_rad: [0.5, 2.5, 10]
