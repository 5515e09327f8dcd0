# Toe-tip walking: desired foot angle theta_i3hd < 0 (toe lower than heel), eq. (1) lowers
# the hip by L_i3 |sin theta|. Motor-driven ankle.
base: paper_motor_ankle.yaml
name: toe_tip_walking
locomotion:
  foot_angle_rad: -0.3
