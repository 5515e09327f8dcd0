# A random sweep around the paper's passive-ankle case: K_3 log-uniform over four decades,
# the hip's Kp drawn uniform and the gait drawn from two; 8 runs with a fixed seed, so the
# same file draws the same runs.
#   hexapod sweep sweeps/passive_ankle_random.yaml --list   # the drawn runs
name: passive_ankle_random
base: ../scenarios/paper_passive_ankle.yaml   # relative to the sweep file
set: {simulation.duration_s: 3.0, output.rerun: false, output.mcap: false}
random:
  samples: 8
  seed: 0
  parameters:
    ankle.stiffness_Nm_rad: {loguniform: [0.1, 1000]}
    control.kp[0]: {uniform: [6000, 10000]}
    locomotion.gait: {choice: [wave, equal_phase_half_cycle]}
