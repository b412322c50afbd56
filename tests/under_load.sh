#!/usr/bin/env bash
# The suite under load, as issue 26 asks of every change: a CPU burner on each core
# (nproc of them, or $BURNERS), then the README's test command with any extra pytest
# arguments; the burners are stopped however pytest ends. Its exit status is pytest's.
#   tests/under_load.sh                      # burners on every core
#   OPENBLAS_NUM_THREADS=1 tests/under_load.sh -x
set -u
cd "$(dirname "$0")/.."
n=${BURNERS:-$(nproc)}
pids=()
for _ in $(seq "$n"); do
  python3 -c 'while True: pass' &
  pids+=($!)
done
trap 'kill "${pids[@]}" 2>/dev/null; wait "${pids[@]}" 2>/dev/null' EXIT
echo "under_load: $n CPU burner(s), OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-unset}" >&2
start=$(date +%s)
python -m pytest -q -n 2 --dist loadfile "$@"
rc=$?
echo "under_load: pytest exit $rc after $(( $(date +%s) - start )) s" >&2
exit $rc
