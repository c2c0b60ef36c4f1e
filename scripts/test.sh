#!/usr/bin/env bash
# Set up (idempotent), then lint and run the tests. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
# shellcheck disable=SC1091
. scripts/env.sh

echo "[test] ruff check src tests scripts"
ruff check src tests scripts

echo "[test] python -m pytest tests -q -rfER $*"
rc=0
python -m pytest tests -q -rfER "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
    echo "[test] ERROR: pytest collected no tests" >&2
    exit 1
fi
exit "$rc"
