# A softer ground: Table 1's compact clay with stiffness and damping divided by 10.
# Illustrative values (not from the paper), to show the soil's effect on the indices.
base: paper_motor_ankle.yaml
name: soft_ground
ground:
  stiffness_x_N_m: 130215.2
  stiffness_z_N_m: 170519.9
  damping_x_Ns_m: 236493.2
  damping_z_Ns_m: 270623.3
