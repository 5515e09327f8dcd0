# How the Table 2 PD gains of hip and knee trade tracking against torque and energy
# (the paper tuned them "testing and evaluating several possible combinations").
#   hexapod sweep sweeps/hip_knee_gains.yaml
name: hip_knee_gains
base: ../scenarios/paper_motor_ankle.yaml
set:
  simulation.duration_s: 3.0
  output.rerun: false
  output.mcap: false
grid:
  control.kp[0]: {geomspace: [2000, 16000, 4]}   # hip Kp [Nm/rad]; Table 2: 8000
  control.kd[0]: [30, 60, 120]                  # hip Kd [Nms/rad]; Table 2: 60
zip:                                            # knee gains scaled together with Table 2's ratio
  control.kp[1]: [250, 500, 1000]
  control.kd[1]: [20, 40, 80]
