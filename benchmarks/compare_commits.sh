#!/bin/bash
# fit-modulus --example at two commits, side by side: each commit exported with
# `git archive` and run from there (python -m fitting.cli), cold (a fresh
# EHDJAX_CACHE_DIR) then warm (the same cache again), with and without plots,
# interleaved repeat by repeat so that the machine's load hits both alike.
#
#   bash benchmarks/compare_commits.sh OLD_COMMIT NEW_COMMIT [REPEATS]
#
# Prints one line per process: commit, plots, cold/warm, seconds. Uses the Python on PATH
# (activate the project's venv first); the two commits share its installed packages.
set -euo pipefail
old=$1 new=$2 repeats=${3:-3}
root=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for c in "$old" "$new"; do
  mkdir -p "$work/$c"
  git -C "$root" archive "$c" | tar -x -C "$work/$c"
done
export OPENBLAS_NUM_THREADS=1 PJRT_NPROC=1
for rep in $(seq 1 "$repeats"); do
  for flags in "" "--no-plots"; do
    for c in "$old" "$new"; do
      cache=$(mktemp -d -p "$work") out=$(mktemp -d -p "$work")
      for kind in cold warm; do
        start=$(date +%s.%N)
        (cd "$work/$c" && PYTHONPATH="$work/$c" EHDJAX_CACHE_DIR="$cache" \
          python -m fitting.cli --example --out "$out/$kind" --quiet $flags > /dev/null 2>&1)
        end=$(date +%s.%N)
        echo "$c plots=${flags:-yes} $kind $(echo "$end - $start" | bc)"
      done
      rm -rf "$cache" "$out"
    done
  done
done
