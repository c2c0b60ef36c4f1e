#!/usr/bin/env bash
# Set up (idempotent), then lint and run the tests. Extra arguments go to pytest.
#
# Without arguments the suite runs in two phases. First, on $EAR_FORCE_TEST_WORKERS pytest-xdist workers (default 2,
# one a core here; a file's tests stay on one worker, so a module fixture is built once): the tests that need no DDS
# and time no fake device (not `ros`, not `serial`: the cores, the offline pipeline, the bags) and the graph tests
# that time nothing on the wall clock (marker `parallel_safe`: lockstep runs, the attack suite's lockstep cases, nodes
# refusing a bad parameter file, the workspace build; each worker takes its own block of DDS domains,
# tests/graph_util.py). Then the other graph tests (marker `ros`) and the fake-device tests (marker `serial`) one at a
# time: they time real processes and threads on wall time (the fake NI rig lost 6
# AI samples of 428 beside another worker, CI 2026-12-24), so nothing runs beside them.
# EAR_FORCE_TEST_WORKERS=1 runs the whole suite in one serial pytest, as any run with arguments does.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
# shellcheck disable=SC1091
. scripts/env.sh

echo "[test] ruff check src tests scripts"
ruff check src tests scripts

WORKERS=${EAR_FORCE_TEST_WORKERS:-2}
[[ "$WORKERS" =~ ^[1-9][0-9]*$ ]] || { echo "[test] ERROR: EAR_FORCE_TEST_WORKERS=$WORKERS is not a whole number >= 1" >&2; exit 2; }

# One pytest run; exit 5 (nothing collected) is an error here.
run_pytest() {
    echo "[test] python -m pytest tests -q -rfER $*"
    local rc=0
    python -m pytest tests -q -rfER "$@" || rc=$?
    if [ "$rc" -eq 5 ]; then
        echo "[test] ERROR: pytest collected no tests" >&2
        return 1
    fi
    return "$rc"
}

if [ "$#" -gt 0 ] || [ "$WORKERS" -eq 1 ]; then
    run_pytest "$@"
    exit $?
fi

rc=0
start=$SECONDS
run_pytest -m "parallel_safe or not (ros or serial)" -n "$WORKERS" --dist loadfile || rc=$?
cores_s=$((SECONDS - start))
run_pytest -m "(ros or serial) and not parallel_safe" || { r=$?; [ "$rc" -ne 0 ] || rc=$r; }
echo "[test] the cores and the untimed graph tests on $WORKERS workers in ${cores_s} s, the timed graph and fake-device tests one at a time in $((SECONDS - start - cores_s)) s; exit $rc"
exit "$rc"
