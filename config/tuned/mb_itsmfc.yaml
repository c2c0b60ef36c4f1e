# mb_itsmfc gains tuned by python -m force_analysis.tune config/tuning/robust.yaml (2026-12-15):
# robust objective 0.01847 (Table I 0.04028) over 30 trials. Use after config/force_controller.yaml; the defaults stay Table I.
force_controller:
  ros__parameters:
    mb_itsmfc.lambda: 13.946315739921728
    mb_itsmfc.lambda0: 1922.4304168597635
    mb_itsmfc.sigma2: 733.5424029302807
