# mf_itsmfc gains tuned by python -m force_analysis.tune config/tuning/robust.yaml (2026-12-15):
# robust objective 0.05692 (Table I 0.07928) over 30 trials. Use after config/force_controller.yaml; the defaults stay Table I.
force_controller:
  ros__parameters:
    mf_itsmfc.k1: 0.5593699798005418
    mf_itsmfc.k2: 0.044878601380637956
    mf_itsmfc.sigma2: 140.16462051116534
