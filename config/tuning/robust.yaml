# The fair comparison (python -m force_analysis.tune config/tuning/robust.yaml): each law's gains tuned on a
# robust objective, the mean over perturbed plants and seeds of both paper profiles, then judged on held-out
# runs (other seeds, another draw of plants). The plants vary where the robustness maps
# (docs/sim-calibration.md) found the laws sensitive, within a physically plausible band around the
# identified plant: membrane stiffness x0.5-2, true stage damping 330-450, force coupling 0-300, Coulomb
# friction 2-8 mV, one or two samples of delay.
name: robust
design: random
samples: 8                  # perturbed plants, drawn from `seed`
seed: 11
laws: [pi, mb_itsmfc, mf_itsmfc, aitsmfc, cs_itsmfc]
profiles:
  scurve: {profile: scurve}
  sine_1hz: {profile: sine, sine.frequency_hz: 1.0, sine.duration_s: 5.0}
seeds: [100, 101]           # tuning seeds
plant:
  membrane.stiffness: {scale: [0.5, 2.0]}
  stage.damping: {range: [330.0, 450.0]}
  stage.force_coupling: {range: [0.0, 300.0]}
  friction.coulomb_v: {range: [0.002, 0.008]}
batch_size: 512
tuning:
  trials: 30
  sampler_seed: 0
  eval_seeds: [0, 1, 2, 3]  # held out: never tuned on
  eval_plant_seed: 12
  gains:
    pi: {kp: {range: [1.0, 64.0], log: true}, ki: {range: [0.005, 5.0], log: true}}
    mb_itsmfc: {sigma2: {range: [100.0, 2000.0], log: true}, lambda: {range: [1.0, 100.0], log: true},
                lambda0: {range: [100.0, 2000.0], log: true}}
    mf_itsmfc: {sigma2: {range: [10.0, 500.0], log: true}, k1: {range: [0.01, 1.0], log: true},
                k2: {range: [0.01, 1.0], log: true}}
    aitsmfc: {sigma2: {range: [100.0, 2000.0], log: true}, lambda0: {range: [100.0, 2000.0], log: true},
              phi: {range: [0.002, 0.2], log: true}}
    # Ours: the gains of (49) it keeps, not the schedule's f_min, which was chosen under the velocity limit
    # (docs/fifth-law.md) and stays a safety choice.
    cs_itsmfc: {sigma2: {range: [300.0, 5000.0], log: true}, rho: {range: [0.1, 0.6]},
                lambda: {range: [1.0, 100.0], log: true}}
