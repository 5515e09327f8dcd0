# Heel walking: desired foot angle theta_i3hd > 0 (toe raised, the heel on the ground).
# Motor-driven ankle.
base: paper_motor_ankle.yaml
name: heel_walking
locomotion:
  foot_angle_rad: 0.3
