# A tiny sweep for tests/test_sweep.py: 2 laws x 1 short profile x 2 x 2 plant points x 2 seeds (+ 2 gain values
# for aitsmfc), batches of 5 so that tasks cut across points and seeds.
name: tiny
design: grid
laws: [mb_itsmfc, aitsmfc]
profiles:
  scurve: {profile: scurve, scurve.duration_s: 2.0}
seeds: [0, 1]
plant:
  membrane.stiffness: {scale: [0.5, 2.0]}
  stage.damping: [300.0, 420.0]
gains:
  aitsmfc.sigma2: [300.0, 400.0]
batch_size: 5
