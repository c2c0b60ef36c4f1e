#!/usr/bin/env bash
# Set up (idempotent), then the main job:
#  1. the simulated node graph in lockstep over Fast DDS: AITSMFC on the paper's S-curve,
#     its e_rms / e_max beside the paper's (run folder under log/graph/);
#  2. the offline reproduction of Table II: 4 laws x 4 profiles x 5 seeds, table and
#     figures in out/reproduction/.
# Arguments go to the offline reproduction (force_analysis.reproduce --help).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh >&2  # keep stdout for the results
# shellcheck disable=SC1091
. scripts/env.sh
echo "== 1/2 node graph, lockstep: AITSMFC on the S-curve (python -m ear_force_bringup.launch)"
python -m ear_force_bringup.launch --mode lockstep --law aitsmfc --seed 0 2>&1 | grep -v '^\[INFO\]'
echo
echo "== 2/2 offline reproduction of Table II (python -m force_analysis.reproduce)"
python -m force_analysis.reproduce "$@"
echo
echo "Reports: out/reproduction/table.md (and its figures); the graph run's summary.json and logs are in log/graph/."
