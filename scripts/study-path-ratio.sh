#!/usr/bin/env bash
# The study path's integration rate against `mmcsim bench` at the same batch size
# (docs/benchmarks.md, "The study path against the bench"; issue 12).
#
#   scripts/study-path-ratio.sh [MMCSIM_BINARY] [OUT_DIR] [THREADS] [DURATION_S] [REPS]
#
# Runs, on the CPU backend with THREADS workers (default 2), a MODIS-T truth Monte Carlo
# (64 cases, every flexible mode's frequency sigma 5 %: each case has its own uncompensated
# twin, so the truth batch holds 128 runs) and a 64-point MODIS-T predictor-frequency sweep
# (mode 22, +-10 %: one shared twin, 65 truth runs), both on a DURATION_S record (default
# 10 s, 2 ms steps), one batch each; then `mmcsim bench` at the same truth batch sizes and
# the same step count. The study's rate is truth runs x 655 modes x steps over the
# seconds the study reports for its cases (everything of the batch: setup, predictors,
# feed-forward, truth, jitter); the predictor's few modes are not counted as work.
# The study and the bench run in turn REPS times (default 5) and each figure is the median
# of its REPS (a shared machine's speed drifts by tens of percent between runs; running the
# two in turn keeps the ratio fair). Prints one line per study with the ratio, and the CPU.
set -euo pipefail
BIN=${1:-target/release/mmcsim}
OUT=${2:-study-path-out}
THREADS=${3:-2}
DUR=${4:-10}
REPS=${5:-5}
if ! [[ $REPS =~ ^[1-9][0-9]*$ ]]; then
  echo "study-path-ratio.sh: REPS must be a positive whole number, got '$REPS'" >&2
  exit 2
fi
ROOT=$(cd "$(dirname "$0")/.." && pwd)
# shellcheck source=lib/studies.sh
. "$ROOT/scripts/lib/studies.sh"
mkdir -p "$OUT"
cpu=$(lscpu | sed -n 's/^Model name: *//p' | head -1)
steps=$(awk "BEGIN{printf \"%d\", $DUR / 0.002 + 0.5}")

mc_study "$OUT/mc.toml" "study path: MODIS-T truth Monte Carlo, 64 cases, $DUR s" 64 "$DUR" 7 random
sweep_study "$OUT/sweep.toml" "study path: MODIS-T predictor frequency of mode 22, 64 points, $DUR s" \
  "$DUR" "[1.0, 9.0]"

# median of the numbers on stdin
median() {
  sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'
}

# study NAME TRUTH_RUNS
study() {
  local secs="" bench="" r
  for ((r = 0; r < REPS; r++)); do
    rm -rf "$OUT/$1.out"
    "$BIN" study "$OUT/$1.toml" --out "$OUT/$1.out" --backend cpu --threads "$THREADS" --batch 64 \
      > "$OUT/$1.log" 2> "$OUT/$1.err"
    local t
    t=$(sed -n 's/.* cases computed in \([0-9.]*\) s.*/\1/p' "$OUT/$1.err")
    if [[ -z $t ]]; then
      echo "study-path-ratio.sh: no 'cases computed in' line in $OUT/$1.err" >&2
      exit 1
    fi
    secs+="$t"$'\n'
    bench+="$("$BIN" bench --json --threads "$THREADS" --cases "$2" --steps "$steps" |
      sed -n 's/.*"case_mode_steps_per_s":\([0-9.e+-]*\).*/\1/p')"$'\n'
  done
  secs=$(printf '%s' "$secs" | median)
  bench=$(printf '%s' "$bench" | median)
  local rate
  rate=$(awk "BEGIN{printf \"%.3e\", $2 * 655 * $steps / $secs}")
  printf '| %s | %s truth runs x 655 x %s | %s s | %s | %.3e | %.0f %% |\n' \
    "$1" "$2" "$steps" "$secs" "$rate" "$bench" "$(awk "BEGIN{print 100 * $rate / $bench}")"
}
echo "| study | truth work | study seconds | study case-mode-steps/s | bench at that batch | ratio |"
echo "|---|---|---|---|---|---|"
study mc 128
study sweep 65
echo "CPU: $cpu, $THREADS threads, medians of $REPS runs"
