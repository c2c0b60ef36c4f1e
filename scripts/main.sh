#!/usr/bin/env bash
# Set up (idempotent), then reproduce the paper's results. Arguments go to force_analysis.reproduce.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh >&2  # keep stdout for the results
# shellcheck disable=SC1091
. scripts/env.sh
exec python -m force_analysis.reproduce "$@"
