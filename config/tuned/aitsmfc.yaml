# aitsmfc gains tuned by python -m force_analysis.tune config/tuning/robust.yaml (2026-12-15):
# robust objective 0.02158 (Table I 0.04928) over 30 trials. Use after config/force_controller.yaml; the defaults stay Table I.
force_controller:
  ros__parameters:
    aitsmfc.lambda0: 1129.8738808365308
    aitsmfc.phi: 0.08001290589432175
    aitsmfc.sigma2: 759.5791240051092
