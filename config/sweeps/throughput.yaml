# Sweep throughput benchmark (docs/benchmarks.md): one law, the S-curve (5 s), a 32 x 32 grid x 4 seeds =
# 4096 runs = 20480 simulated run-seconds, in batches of 1024 (numpy pays from about a thousand runs a batch:
# 570 run-s per s and core at 256, 922 at 512, 1535 at 1024). Run it with --workers 1, then --workers 2, each
# into a fresh --out.
name: throughput
design: grid
laws: [aitsmfc]
profiles:
  scurve: {profile: scurve}
seeds: [0, 1, 2, 3]
plant:
  membrane.stiffness: {range: [0.278, 1.112], n: 32}      # x0.5-2 of the identified 0.556
  stage.damping: {range: [350.0, 500.0], n: 32}
batch_size: 1024
