#!/bin/bash
# fit-modulus --example at two commits, side by side: each commit exported with
# `git archive` and run from there (python -m fitting.cli), cold (a fresh
# EHDJAX_CACHE_DIR) then warm (the same cache again), with and without plots,
# interleaved repeat by repeat so that the machine's load hits both alike.
#
#   bash benchmarks/compare_commits.sh OLD_COMMIT NEW_COMMIT [REPEATS] [warm]
#
# With "warm" as the fourth argument: one cache per commit, filled once, then REPEATS
# warm processes with plots per commit, interleaved (for differences of a few tenths of
# a second, which need more repeats than the cold runs allow). With "simulate": the same
# for `ehdjax simulate` of the bundled experiment with --no-plots.
#
# Prints one line per process: commit, plots, cold/warm, seconds. Uses the Python on PATH
# (activate the project's venv first); the two commits share its installed packages.
set -euo pipefail
old=$1 new=$2 repeats=${3:-3} mode=${4:-all}
root=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for c in "$old" "$new"; do
  mkdir -p "$work/$c"
  git -C "$root" archive "$c" | tar -x -C "$work/$c"
done
export OPENBLAS_NUM_THREADS=1 PJRT_NPROC=1
run() {  # commit cache out kind flags: one process, timed
  local start end
  start=$(date +%s.%N)
  (cd "$work/$1" && PYTHONPATH="$work/$1" EHDJAX_CACHE_DIR="$2" \
    python -m fitting.cli --example --out "$3" --quiet $5 > /dev/null 2>&1)
  end=$(date +%s.%N)
  echo "$1 plots=${5:-yes} $4 $(echo "$end - $start" | bc)"
  rm -rf "$3"
}
simulate() {  # commit cache kind: one `ehdjax simulate --no-plots` process, timed
  local start end
  start=$(date +%s.%N)
  (cd "$work/$1" && PYTHONPATH="$work/$1" EHDJAX_CACHE_DIR="$2" \
    python -m ehdjax.cli simulate fitting/example/experiment.toml --young-modulus-Pa 1.08e6 \
    --out "$work/sim" --no-plots --quiet > /dev/null 2>&1)
  end=$(date +%s.%N)
  echo "$1 simulate $3 $(echo "$end - $start" | bc)"
  rm -rf "$work/sim"
}
if [ "$mode" = simulate ]; then
  for c in "$old" "$new"; do simulate "$c" "$work/cache-$c" cold; done
  for rep in $(seq 1 "$repeats"); do
    for c in "$old" "$new"; do simulate "$c" "$work/cache-$c" warm; done
  done
  exit 0
fi
if [ "$mode" = warm ]; then
  for c in "$old" "$new"; do run "$c" "$work/cache-$c" "$work/out" cold ""; done
  for rep in $(seq 1 "$repeats"); do
    for c in "$old" "$new"; do run "$c" "$work/cache-$c" "$work/out" warm ""; done
  done
  exit 0
fi
for rep in $(seq 1 "$repeats"); do
  for flags in "" "--no-plots"; do
    for c in "$old" "$new"; do
      cache=$(mktemp -d -p "$work") out=$(mktemp -d -p "$work")
      for kind in cold warm; do run "$c" "$cache" "$out/$kind" "$kind" "$flags"; done
      rm -rf "$cache" "$out"
    done
  done
done
