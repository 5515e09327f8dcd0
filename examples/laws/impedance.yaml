# The paper's motor-ankle walk under a phase-scheduled impedance law (impedance.py):
# compliant in support with the full sensed ground load fed forward, stiff in transfer.
base: ../../scenarios/paper_motor_ankle.yaml
name: impedance_control
control:
  law: impedance.py:law
  law_params:
    kp_hip: 8000.0
    kp_knee: 500.0
    kp_ankle: 100.0
    kd_hip: 60.0
    kd_knee: 40.0
    kd_ankle: 2.5
    support_scale: 0.6
    load_gain: 0.9
