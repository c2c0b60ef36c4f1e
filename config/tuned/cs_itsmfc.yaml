# cs_itsmfc gains tuned by python -m force_analysis.tune config/tuning/robust.yaml (2026-12-15):
# robust objective 0.01259 (Table I 0.01415) over 30 trials. Use after config/force_controller.yaml; the law's defaults stay its own (docs/fifth-law.md).
# Safety: with these gains the safety layer's cores tripped velocity_limit in 3 of 200 S-curves
# (python -m force_analysis.safety_screen's screen, seeds 0-199); the defaults trip in none. Not for the rig as they are.
force_controller:
  ros__parameters:
    cs_itsmfc.lambda: 15.72394039568623
    cs_itsmfc.rho: 0.234551098359195
    cs_itsmfc.sigma2: 1117.0684900269412
