#!/usr/bin/env bash
# A real Slurm run of deploy/slurm/synth-array.sh on this machine: installs Debian's slurm-wlm
# and munge, starts munged, slurmctld and slurmd (one node with the machine's real CPU count
# and memory, as `slurmd -C` reports them), submits the array script with a small N as a real
# job array, requeues one task while it renders (`scontrol requeue`), waits for the array,
# merges the shards with `synth merge` and checks that the merged dataset is byte-identical to
# a single run. Then the same for a webdataset run (`--format webdataset`), whose merged .tar
# shards must equal a single run's. See docs/cluster.md ("A real scheduler").
#
#   tests/slurm/one_node.sh [SYNTH_BINARY]      (default target/debug/synth)
#
# Runs under CI (CI set) or when SYNTH_SLURM_TEST=1; otherwise it says so and exits 0. Needs
# root (it installs packages and starts daemons). Bounded by SYNTH_SLURM_TIMEOUT_S seconds
# (default 600); everything it starts is stopped and its folder removed on every exit.
set -euo pipefail

if [ -z "${CI:-}" ] && [ "${SYNTH_SLURM_TEST:-}" != 1 ]; then
  echo "slurm test: skipped (runs under CI, or with SYNTH_SLURM_TEST=1; needs root)"
  exit 0
fi
if [ "$(id -u)" != 0 ]; then
  echo "slurm test: needs root to install slurm-wlm and munge and start their daemons" >&2
  exit 1
fi

repo=$(cd "$(dirname "$0")/../.." && pwd)
synth=$(realpath "${1:-$repo/target/debug/synth}")
timeout_s=${SYNTH_SLURM_TIMEOUT_S:-600}
started=$(date +%s)
[ -x "$synth" ] || { echo "slurm test: no synth binary at $synth (cargo build first)" >&2; exit 1; }

log() { echo "slurm test [$(($(date +%s) - started)) s]: $*"; }
fail() {
  echo "slurm test: FAILED: $*" >&2
  for f in "$work"/slurmctld.log "$work"/slurmd.log "$work"/jobs/*.log; do
    [ -f "$f" ] && { echo "--- $f (last lines)" >&2; tail -n 20 "$f" >&2; }
  done
  exit 1
}
left() { echo $((timeout_s - ($(date +%s) - started))); }

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
  log "installing slurm-wlm and munge"
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null 2>&1 || {
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
  }
fi

work=$(mktemp -d /tmp/synth-slurm.XXXXXX)
chmod 755 "$work"
pids=()
cleanup() {
  set +e
  if [ -f "$work/slurm.conf" ]; then
    SLURM_CONF="$work/slurm.conf" scancel --quiet --user=root >/dev/null 2>&1
  fi
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null; done
  for pid in "${pids[@]}"; do
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$pid" 2>/dev/null
  done
  rm -rf "$work"
}
trap cleanup EXIT
trap 'exit 143' TERM INT

# munge: a fresh key and a socket of our own; the system's /etc/munge is not touched.
mkdir -p "$work/munge"
chmod 755 "$work/munge"
head -c 1024 /dev/urandom >"$work/munge/munge.key"
chmod 400 "$work/munge/munge.key"
munged -F -f --key-file="$work/munge/munge.key" --socket="$work/munge/munge.socket.2" \
  --pid-file="$work/munge/munged.pid" --log-file="$work/munge/munged.log" \
  --seed-file="$work/munge/munged.seed" >"$work/munged.out" 2>&1 &
pids+=($!)
for _ in $(seq 50); do [ -S "$work/munge/munge.socket.2" ] && break; sleep 0.1; done
[ -S "$work/munge/munge.socket.2" ] || fail "munged did not start: $(cat "$work/munged.out")"

# One node as slurmd sees this machine: its real CPUs, sockets, cores and memory.
node=$(slurmd -C | head -n 1)
host=$(hostname -s)
mkdir -p "$work/state" "$work/spool" "$work/jobs"
cat >"$work/slurm.conf" <<EOF
ClusterName=synthci
SlurmctldHost=$host
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/munge
AuthInfo=socket=$work/munge/munge.socket.2
CredType=cred/munge
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
MailProg=/bin/true
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SwitchType=switch/none
MinJobAge=3600
KillWait=10
$node
PartitionName=ci Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$work/slurm.conf"
slurmctld -D -f "$SLURM_CONF" >"$work/slurmctld.out" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" >"$work/slurmd.out" 2>&1 &
pids+=($!)
for _ in $(seq 100); do
  sinfo -h -o %t 2>/dev/null | grep -qx idle && break
  sleep 0.2
done
sinfo -h -o %t 2>/dev/null | grep -qx idle || fail "the node did not come up idle: $(sinfo 2>&1)"
log "one-node Slurm up: $node"

# The run: small enough for CI, slow enough per shard that a task can be requeued mid-run.
N=18
SEED=5
CATEGORY=chair
SHARDS=3
SIZE=160x120

# job_state JOBID TASK: the state of one array task (PENDING, RUNNING, COMPLETED, ...).
job_state() { { scontrol show job "$1_$2" 2>/dev/null || true; } | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -n 1; }
restarts() { { scontrol show job "$1_$2" 2>/dev/null || true; } | sed -n 's/.*Restarts=\([0-9]*\).*/\1/p' | head -n 1; }

# run_array NAME EXTRA_ARGS DONE_COUNT: submits the array script (3 tasks, array 1-3 so that
# SLURM_ARRAY_TASK_MIN matters), requeues task 2 once DONE_COUNT says it has written some of
# its samples and not all, waits for the array, merges, compares with a single run.
run_array() {
  local name=$1 extra=$2 progress=$3
  local root="$work/$name"
  mkdir -p "$root"
  local jobid
  # The script's own #SBATCH lines stand but for the array's size and the log files.
  jobid=$(PATH="$(dirname "$synth"):$PATH" N=$N SEED=$SEED CATEGORY=$CATEGORY ROOT="$root" \
    EXTRA_ARGS="--size $SIZE $extra" \
    sbatch --parsable --export=ALL --array=1-$SHARDS --chdir="$work/jobs" \
    --output="$work/jobs/$name-%A_%a.log" "$repo/deploy/slurm/synth-array.sh") ||
    fail "sbatch refused the array script"
  log "$name: submitted array job $jobid (tasks 1-$SHARDS)"
  local shard="$root/shard-0001" requeued=0 done_now=0
  while [ "$requeued" = 0 ]; do
    [ "$(left)" -gt 0 ] || fail "$name: timed out waiting for task 2 to render"
    if [ "$(job_state "$jobid" 2)" = RUNNING ]; then
      done_now=$($progress "$shard")
      if [ "$done_now" -ge 1 ]; then
        scontrol requeue "${jobid}_2" || fail "$name: scontrol requeue ${jobid}_2 failed"
        requeued=1
        log "$name: requeued task 2 while it ran, its shard begun ($progress: $done_now)"
        # Slurm holds a requeued job back for two minutes; let it start as soon as it is
        # pending again.
        for _ in $(seq 300); do
          [ "$(job_state "$jobid" 2)" = PENDING ] && break
          sleep 0.1
        done
        scontrol update JobId="${jobid}_2" StartTime=now >/dev/null 2>&1 || true
      fi
    fi
    state=$(job_state "$jobid" 2)
    case "$state" in
      COMPLETED|FAILED|CANCELLED|TIMEOUT|NODE_FAIL|OUT_OF_MEMORY)
        [ "$requeued" = 1 ] || fail "$name: task 2 ended ($state) before it could be requeued; raise N";;
    esac
    sleep 0.1
  done
  while squeue -h -j "$jobid" 2>/dev/null | grep -q .; do
    [ "$(left)" -gt 0 ] || fail "$name: timed out waiting for array job $jobid"
    sleep 0.5
  done
  for task in $(seq 1 $SHARDS); do
    state=$(job_state "$jobid" "$task")
    [ "$state" = COMPLETED ] || fail "$name: task $task ended $state"
  done
  [ "$(restarts "$jobid" 2)" -ge 1 ] || fail "$name: task 2 was not restarted"
  log "$name: every task completed; task 2 restarted $(restarts "$jobid" 2) time(s)"

  # shellcheck disable=SC2086 # extra is a list of flags
  "$synth" generate --category $CATEGORY --n $N --seed $SEED --size $SIZE $extra \
    --out "$root-single" --quiet
  "$synth" merge --quiet --out "$root-merged" "$root"/shard-*
  diff -r "$root-single" "$root-merged" >/dev/null || fail "$name: merged shards differ from a single run: $(diff -rq "$root-single" "$root-merged" | head -n 5)"
  log "$name: merged shards are byte-identical to a single run ($(find "$root-merged" -type f | wc -l) files)"
}

# How far a directory-layout shard is: its annotation lines.
annotation_lines() { [ -f "$1/annotations.jsonl" ] && wc -l <"$1/annotations.jsonl" || echo 0; }
# How far a webdataset shard is: its finished .tar files and the open one.
# The task can be running before it has made its shard's folder: that counts as 0.
tar_files() { [ -d "$1" ] || { echo 0; return; }; find "$1" -maxdepth 1 -name 'samples-*.tar*' | wc -l; }

run_array directory "" annotation_lines
run_array webdataset "--format webdataset --shard-size 2" tar_files
log "1 passed, 0 failed"
