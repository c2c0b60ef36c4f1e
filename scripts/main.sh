#!/usr/bin/env bash
# Set up (idempotent), then the main job:
#  1. the simulated node graph in lockstep over Fast DDS: AITSMFC on the paper's S-curve,
#     recorded to an MCAP bag under bags/, its e_rms / e_max beside the paper's;
#  2. the analysis of that bag: statistics and figures in out/analysis/;
#  3. the offline reproduction of Table II: 4 laws x 4 profiles x 5 seeds, table and
#     figures in out/reproduction/.
# Arguments go to the offline reproduction (force_analysis.reproduce --help).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh >&2  # keep stdout for the results
# shellcheck disable=SC1091
. scripts/env.sh
echo "== 1/3 node graph, lockstep, recorded: AITSMFC on the S-curve (python -m ear_force_bringup.launch)"
log=$(mktemp)
python -m ear_force_bringup.launch --mode lockstep --law aitsmfc --seed 0 --record 2>&1 | tee "$log" \
    | grep -v '^\[INFO\]'
bag=$(sed -n 's/^\[launch\] bag: //p' "$log" | tail -n 1)
rm -f "$log"
echo
echo "== 2/3 analysis of the bag (python -m force_analysis.analyze $bag)"
python -m force_analysis.analyze "$bag" --out out/analysis
echo
echo "== 3/3 offline reproduction of Table II (python -m force_analysis.reproduce)"
python -m force_analysis.reproduce "$@"
echo
echo "Reports: out/analysis/analysis.md (the recorded graph run, bag $bag),"
echo "         out/reproduction/table.md (the paper's matrix offline), with their figures."
