# Plain PD joint control (Gc1 only, no foot-force loop), to compare with the cascade.
base: paper_motor_ankle.yaml
name: plain_pd
control:
  law: pd
