# pi gains tuned by python -m force_analysis.tune config/tuning/robust.yaml (2026-12-15):
# robust objective 0.02133 (Table I 0.04593) over 30 trials. Use after config/force_controller.yaml; the defaults stay Table I.
force_controller:
  ros__parameters:
    pi.ki: 1.3433646987728738
    pi.kp: 18.9597685388622
