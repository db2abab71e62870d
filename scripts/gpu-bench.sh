#!/usr/bin/env bash
# One-shot measurement of a real GPU (the project's device check; see docs/benchmarks.md).
#
#   scripts/gpu-bench.sh [MMCSIM_BINARY] [OUT_DIR]
#
# Runs, in this order, each with a time limit so the whole script stays under 8 minutes of
# machine time on an H100-class GPU:
#   1. `mmcsim gpu info`;
#   2. `mmcsim validate` (CPU reference vs GPU) in f32 and f64 on MODIS-T (300 s record);
#   3. `mmcsim bench --backend gpu` at 256, 1,024, 4,096, 16,384 and 65,536 cases x 655 modes,
#      f32 and f64;
#   4. a 4,096-case Monte Carlo study (MODIS-T truth knowledge error, 30 s record) on the GPU.
# GPU_BENCH_CASES="8 16" and GPU_BENCH_STUDY_CASES=8 shrink it to a smoke test (lavapipe).
# Writes OUT_DIR/gpu-bench.json (every figure) and OUT_DIR/gpu-bench.md (the table for
# docs/benchmarks.md), and the raw outputs beside them. Needs python3 for the summary.
set -uo pipefail
BIN=${1:-target/release/mmcsim}
OUT=${2:-gpu-bench-out}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
# shellcheck source=lib/studies.sh
. "$ROOT/scripts/lib/studies.sh"
mkdir -p "$OUT"
log() { echo "[gpu-bench $(date +%H:%M:%S)] $*" >&2; }
# The whole script stays within GPU_BENCH_BUDGET_S (default 450 s, under 8 minutes with the
# summary): each step's limit is the smaller of its own and what is left.
DEADLINE=$(( $(date +%s) + ${GPU_BENCH_BUDGET_S:-450} ))
limit() { local left=$(( DEADLINE - $(date +%s) )); [ "$left" -lt 1 ] && left=1; [ "$1" -lt "$left" ] && echo "$1" || echo "$left"; }

log "gpu info"
timeout "$(limit 60)" "$BIN" gpu info > "$OUT/gpu-info.txt" 2> "$OUT/gpu-info.err"
cat "$OUT/gpu-info.txt" >&2

for p in f32 f64; do
  log "validate $p"
  timeout "$(limit 150)" "$BIN" validate "$ROOT/scenarios/eos-a1/modis_t.toml" --backend gpu --precision "$p" \
    --duration 300 --cases 4 --json > "$OUT/validate-$p.json" 2> "$OUT/validate-$p.err"
  echo "rc=$?" >> "$OUT/validate-$p.err"
done

for p in f32 f64; do
  for b in ${GPU_BENCH_CASES:-256 1024 4096 16384 65536}; do
    log "bench $p $b cases"
    # Fewer steps for the largest batches keep each point to a few seconds.
    steps=2000; [ "$b" -ge 16384 ] && steps=500
    timeout "$(limit 90)" "$BIN" bench --backend gpu --precision "$p" --cases "$b" --modes 655 --steps "$steps" --json \
      > "$OUT/bench-$p-$b.json" 2> "$OUT/bench-$p-$b.err"
    echo "rc=$?" >> "$OUT/bench-$p-$b.err"
  done
done

log "study: 4096 cases"
STUDY_DIR=$(mktemp -d)
mc_study "$STUDY_DIR/study.toml" "GPU bench: MODIS-T truth knowledge error, 4096 cases, 30 s" \
  "${GPU_BENCH_STUDY_CASES:-4096}" 30.0 1 sobol
start=$(date +%s.%N)
timeout "$(limit 240)" "$BIN" study "$STUDY_DIR/study.toml" --out "$OUT/study" --backend gpu --precision f32 \
  > "$OUT/study.txt" 2> "$OUT/study.err"
echo "rc=$?" >> "$OUT/study.err"
end=$(date +%s.%N)
echo "$start $end" > "$OUT/study.time"

log "summary"
python3 - "$OUT" <<'PY'
import json, os, sys
out = sys.argv[1]
res = {"gpu_info": open(os.path.join(out, "gpu-info.txt")).read(), "validate": {}, "bench": [], "study": {}}
for p in ("f32", "f64"):
    try:
        res["validate"][p] = json.load(open(os.path.join(out, f"validate-{p}.json")))
    except Exception as e:
        res["validate"][p] = {"error": str(e), "stderr": open(os.path.join(out, f"validate-{p}.err")).read()[-2000:]}
rows = []
for p in ("f32", "f64"):
    for b in [int(x) for x in os.environ.get("GPU_BENCH_CASES", "256 1024 4096 16384 65536").split()]:
        try:
            j = json.load(open(os.path.join(out, f"bench-{p}-{b}.json")))
            res["bench"].append(j)
            rate = j.get("case_mode_steps_per_s") or j.get("rate")
            share = j.get("share_of_limit") or j.get("share")
            rows.append(f"| {p} | {b} | {rate:.3e} | {share if share is not None else '-'} | {j.get('peak_rss_bytes', '-')} |")
        except Exception as e:
            err = open(os.path.join(out, f"bench-{p}-{b}.err")).read().strip().splitlines()
            rows.append(f"| {p} | {b} | failed: {err[-2] if len(err) > 1 else e} | | |")
t0, t1 = map(float, open(os.path.join(out, "study.time")).read().split())
n_study = int(os.environ.get("GPU_BENCH_STUDY_CASES", "4096"))
res["study"] = {"cases": n_study, "seconds": t1 - t0, "stderr": open(os.path.join(out, "study.err")).read()[-2000:]}
json.dump(res, open(os.path.join(out, "gpu-bench.json"), "w"), indent=1)
with open(os.path.join(out, "gpu-bench.md"), "w") as f:
    dev = [l for l in res["gpu_info"].splitlines() if l.strip()][:2]
    f.write("GPU: " + " / ".join(dev) + "\n\n")
    f.write("| precision | cases | case-mode-steps/s | share of limit | peak RSS (bytes) |\n|---|---|---|---|---|\n")
    f.write("\n".join(rows) + "\n\n")
    for p, v in res["validate"].items():
        f.write(f"validate {p}: {json.dumps(v)[:400]}\n\n")
    f.write(f"{n_study}-case study (f32, 30 s MODIS-T record): {res['study']['seconds']:.1f} s wall\n")
print(open(os.path.join(out, "gpu-bench.md")).read())
PY
