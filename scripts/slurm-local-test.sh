#!/usr/bin/env bash
# A real Slurm run of the shipped array scripts on this machine (docs/cluster.md):
#
#   sudo scripts/slurm-local-test.sh            # needs root, munge and slurm-wlm (Debian)
#
# 1. starts munged, slurmctld and slurmd for a single node, everything (key, config, state,
#    spool, logs, sockets) in a temporary directory, on ports of its own;
# 2. submits scripts/slurm/study_array.sbatch as a 4-task array for a short 16-case sweep;
#    while task 2 is mid-run it is pre-empted the way Slurm pre-empts (SIGTERM to the batch
#    step), which must end it with status 143 leaving only finished chunks, and is requeued;
# 3. waits for the array, runs scripts/slurm/merge.sbatch as a job, and compares the merged
#    cases.csv and summary.json byte for byte with an unsharded `mmcsim study` run.
#
# MMCSIM: the binary (default: target/release/mmcsim, brought up to date first). KEEP=1 keeps the
# temporary directory. Exit status 0 only if every check passed.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD

[ "$(id -u)" -eq 0 ] || { echo "run as root (slurmd and munged are started here)" >&2; exit 2; }
for b in munged slurmctld slurmd sbatch squeue scontrol scancel; do
    command -v "$b" >/dev/null || { echo "missing $b: apt-get install -y slurm-wlm munge" >&2; exit 2; }
done
if [ -z "${MMCSIM:-}" ]; then
    cargo build --release --quiet
    MMCSIM=$REPO/target/release/mmcsim
fi
export MMCSIM

T=$(mktemp -d /tmp/mmcsim-slurm.XXXXXX)
mkdir -p "$T"/{munge,state,spool,log,results,jobs}
chmod 700 "$T/munge"
PIDS=()
cleanup() {
    local rc=$?
    for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
    sleep 1
    if [ "$rc" -ne 0 ]; then
        echo "--- failed (status $rc); logs in $T/log" >&2
        tail -n 20 "$T"/log/*.log >&2 || true
    fi
    [ "${KEEP:-0}" = 1 ] || [ "$rc" -ne 0 ] || rm -rf "$T"
}
trap cleanup EXIT
# Finished chunk files of a shard directory (0 before it exists).
chunks() { find "$1/chunks" -name 'cases-*.csv' 2>/dev/null | wc -l || true; }
say() { printf '[%s] %s\n' "$(date +%T)" "$*"; }

# --- munge: a fresh key and a private socket.
dd if=/dev/urandom of="$T/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$T/munge/munge.key"
munged --force --key-file="$T/munge/munge.key" --socket="$T/munge/munge.sock" \
    --pid-file="$T/munge/munged.pid" --log-file="$T/log/munged.log" \
    --seed-file="$T/munge/munge.seed"
PIDS+=("$(cat "$T/munge/munged.pid")")

# --- slurm: one node with this machine's CPUs and memory.
HOST=$(hostname -s)
CPUS=$(nproc)
MEM=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 * 3 / 4 ))
export SLURM_CONF=$T/slurm.conf
cat >"$SLURM_CONF" <<EOF
ClusterName=mmcsim-local
SlurmctldHost=$HOST
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$T/munge/munge.sock
CredType=cred/munge
StateSaveLocation=$T/state
SlurmdSpoolDir=$T/spool
SlurmctldPidFile=$T/slurmctld.pid
SlurmdPidFile=$T/slurmd.pid
SlurmctldLogFile=$T/log/slurmctld.log
SlurmdLogFile=$T/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
SchedulerType=sched/builtin
JobRequeue=1
KillWait=30
ReturnToService=2
MpiDefault=none
SwitchType=switch/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
NodeName=$HOST CPUs=$CPUS RealMemory=$MEM State=UNKNOWN
PartitionName=local Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld -i -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 1 60); do
    [ -s "$T/slurmctld.pid" ] && [ -s "$T/slurmd.pid" ] && sinfo -h -o %T 2>/dev/null | grep -qx idle && break
    sleep 1
done
PIDS+=("$(cat "$T/slurmd.pid")" "$(cat "$T/slurmctld.pid")")
sinfo -h -o %T | grep -qx idle || { echo "the node did not come up" >&2; exit 1; }
say "slurm $(sinfo -V | cut -d' ' -f2) up: node $HOST, $CPUS CPUs, $MEM MB"

# --- the study: 16 cases of MODIS-T, 600 s at 2 ms (seconds a case, so that task 2 can be
# caught mid-run).
STUDY=$T/study.toml
cat >"$STUDY" <<EOF
scenario = "$REPO/scenarios/eos-a1/modis_t.toml"
dt = 0.002
duration = 600.0
windows = [1.0, 9.0, 60.0]

[[study.sweep]]
parameter = "predictor_frequency_factor"
modes = "22"
start = 0.92
stop = 1.08
count = 16
EOF
say "unsharded reference run"
"$MMCSIM" study "$STUDY" --out "$T/unsharded" --batch 1 >/dev/null 2>"$T/log/unsharded.log"

# The shipped script asks 8 CPUs and 16 GB a task; this node has fewer, so the submission
# overrides them (options on the command line win over #SBATCH lines).
R=$T/results
cd "$T/jobs"
JOB=$(sbatch --parsable --array=1-4 --cpus-per-task=1 --mem=1G \
    "$REPO/scripts/slurm/study_array.sbatch" "$STUDY" "$R" --batch 1)
say "submitted array job $JOB (4 tasks)"

# --- pre-empt task 2 mid-run: SIGTERM to its batch step, as Slurm's pre-emption does first.
shard=$R/shard-2
for _ in $(seq 1 6000); do
    n=$(chunks "$shard")
    [ "$n" -ge 1 ] && break
    sleep 0.01
done
[ ! -e "$shard/cases.csv" ] || { echo "task 2 finished before it could be pre-empted: lengthen the study" >&2; exit 1; }
# scancel may report "Job can not be altered now, try again later" (and retry) although the
# signal was delivered: the job's state and exit code below are what is checked.
scancel --batch --signal=TERM "${JOB}_2" 2>"$T/log/scancel.err" \
    || say "scancel exited $? ($(tr '\n' ' ' <"$T/log/scancel.err")); checking the task's state"
say "sent SIGTERM to ${JOB}_2 after $(chunks "$shard") chunk(s)"
for _ in $(seq 1 120); do
    st=$(scontrol show job "${JOB}_2" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
    case $st in COMPLETED|FAILED|CANCELLED) break ;; esac
    sleep 0.5
done
code=$(scontrol show job "${JOB}_2" | sed -n 's/.* ExitCode=\([0-9:]*\).*/\1/p')
say "task 2 ended: state $st, exit code $code"
[ "$code" = "143:0" ] || { echo "expected exit code 143:0 (SIGTERM handled), got $code" >&2; exit 1; }
[ ! -e "$shard/cases.csv" ] || { echo "a pre-empted shard must not look finished" >&2; exit 1; }
left=$(find "$shard" -name '*.partial*' | wc -l)
[ "$left" -eq 0 ] || { echo "temporaries left by the pre-empted task: $left" >&2; exit 1; }
kept=$(chunks "$shard")
{ grep -h "resume\|interrupted" "$T/jobs/mmcsim-study-${JOB}_2.log" || true; } | tail -n 3 | sed 's/^/    task 2 log: /'
scontrol requeue "${JOB}_2"
say "requeued ${JOB}_2 ($kept finished chunk(s) kept)"

# --- wait for the array, then the merge job.
for _ in $(seq 1 1200); do
    [ -z "$(squeue -h -j "$JOB" 2>/dev/null)" ] && break
    sleep 0.5
done
for k in 1 2 3 4; do
    st=$(scontrol show job "${JOB}_$k" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
    code=$(scontrol show job "${JOB}_$k" | sed -n 's/.* ExitCode=\([0-9:]*\).*/\1/p')
    say "task $k: $st, exit code $code, $(tail -n 1 "$T/jobs/mmcsim-study-${JOB}_$k.log")"
    [ "$st" = COMPLETED ] || { echo "task $k did not complete" >&2; exit 1; }
done
grep -q "$(( 4 - kept )) of 4 cases computed" "$T/jobs/mmcsim-study-${JOB}_2.log" \
    || { echo "the requeued task recomputed finished chunks" >&2; exit 1; }
MJOB=$(sbatch --parsable --wait --cpus-per-task=1 --mem=1G "$REPO/scripts/slurm/merge.sbatch" "$R")
say "merge job $MJOB: $(tail -n 1 "$T/jobs/mmcsim-merge-$MJOB.log")"

for f in cases.csv summary.json; do
    cmp "$T/unsharded/$f" "$R/merged/$f" || { echo "$f: merged differs from unsharded" >&2; exit 1; }
done
say "PASS: merged cases.csv and summary.json equal the unsharded run byte for byte ($(( $(wc -l <"$R/merged/cases.csv") - 1 )) cases)"
