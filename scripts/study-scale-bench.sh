#!/usr/bin/env bash
# Peak memory and throughput of `mmcsim study` at scale (docs/benchmarks.md, "Studies at scale").
#
#   scripts/study-scale-bench.sh [MMCSIM_BINARY] [OUT_DIR] [--quick]
#
# Measures with GNU time (peak RSS, wall and CPU seconds), on the CPU backend:
#   * a truth Monte Carlo (MODIS-T, every flexible mode's frequency sigma 5 %) of 64, 1,024 and
#     4,096 cases on a 10 s record, one batch each;
#   * the same 64 cases on a 100 s record (peak RSS against record length);
#   * a 64-case predictor-frequency sweep (mode 22, +-10 %) on the full 1,100 s MODIS-T record.
# Writes OUT_DIR/scale.json and prints a markdown table. `--quick` skips the 4,096-case and the
# full-record runs.
set -euo pipefail
BIN=${1:-target/release/mmcsim}
OUT=${2:-study-scale-out}
QUICK=${3:-}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
# shellcheck source=lib/studies.sh
. "$ROOT/scripts/lib/studies.sh"
command -v /usr/bin/time >/dev/null || { echo "needs GNU time (/usr/bin/time, Debian package time)" >&2; exit 2; }
mkdir -p "$OUT"
cpu=$(lscpu | sed -n 's/^Model name: *//p' | head -1)

mc() { # n duration file
  mc_study "$3" "scale: MODIS-T truth Monte Carlo, $1 cases, $2 s" "$1" "$2" 7 random
}
sweep() { # file
  sweep_study "$1" "scale: MODIS-T predictor frequency of mode 22, 64 points, full record" "" ""
}

runs=()
add() { runs+=("$1"); }
mc 64 10 "$OUT/mc64_10s.toml"; add mc64_10s
mc 1024 10 "$OUT/mc1024_10s.toml"; add mc1024_10s
mc 64 100 "$OUT/mc64_100s.toml"; add mc64_100s
if [ "$QUICK" != "--quick" ]; then
  mc 4096 10 "$OUT/mc4096_10s.toml"; add mc4096_10s
  sweep "$OUT/sweep64_full.toml"; add sweep64_full
fi
echo "[" > "$OUT/scale.json"
first=1
for r in "${runs[@]}"; do
  rm -rf "$OUT/$r.out"
  /usr/bin/time -v "$BIN" study "$OUT/$r.toml" --out "$OUT/$r.out" --backend cpu > "$OUT/$r.log" 2> "$OUT/$r.time"
  rss=$(sed -n 's/.*Maximum resident set size (kbytes): //p' "$OUT/$r.time")
  wall=$(sed -n 's/.*Elapsed (wall clock) time (h:mm:ss or m:ss): //p' "$OUT/$r.time")
  user=$(sed -n 's/.*User time (seconds): //p' "$OUT/$r.time")
  sys=$(sed -n 's/.*System time (seconds): //p' "$OUT/$r.time")
  line=$(grep -o '[0-9]* of [0-9]* cases computed in [0-9.]* s ([0-9.]* cases/s, batches of [0-9]*)' "$OUT/$r.time" || true)
  [ $first = 1 ] || echo "," >> "$OUT/scale.json"; first=0
  printf '{"run":"%s","cpu":"%s","peak_rss_kib":%s,"wall":"%s","user_s":%s,"sys_s":%s,"report":"%s"}' \
    "$r" "$cpu" "$rss" "$wall" "$user" "$sys" "$line" >> "$OUT/scale.json"
  printf '| %s | %.1f MiB | %s | %s + %s | %s |\n' "$r" "$(awk "BEGIN{print $rss/1024}")" "$wall" "$user" "$sys" "$line"
done
echo "]" >> "$OUT/scale.json"
echo "CPU: $cpu"
