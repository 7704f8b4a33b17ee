#!/usr/bin/env bash
# A one-node Slurm on loopback (Debian's slurm-wlm and munge), and a recipe's plan run through
# it as a job array: the table it collects must equal, digit for digit, the table of the same
# miniature recipe run in one process.
#
#   scripts/slurm-check.sh [BIN] [RECIPE]    # default: target/debug/gtpcl, recipes/cornell-folders.toml
#
# Everything (config, state, logs, the runs) lives under target/slurm-check; the daemons are
# stopped on exit. Where the machine cannot run the daemons, the exact error is printed and the
# exit status is 3 (no Slurm here), not 1.
set -uo pipefail
cd "$(dirname "$0")/.."
bin=$(realpath "${1:-target/debug/gtpcl}")
recipe=${2:-recipes/cornell-folders.toml}
w=$PWD/target/slurm-check
rm -rf "$w"
mkdir -p "$w"/{state,spool,log,run}
no_slurm() { echo "no Slurm on this machine: $1:"; tail -5 "$2" | sed 's/^/  /'; exit 3; }
for tool in slurmctld slurmd munged sbatch; do
  if ! command -v "$tool" >/dev/null; then
    apt-get install -y -qq slurm-wlm munge >"$w/log/apt.log" 2>&1 || no_slurm "apt-get install slurm-wlm munge" "$w/log/apt.log"
    break
  fi
done
host=$(hostname -s)
cpus=$(nproc)
cat >"$w/slurm.conf" <<CONF
AuthInfo=socket=$w/munge/socket
ClusterName=gtpcl-check
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$w/state
SlurmdSpoolDir=$w/spool
SlurmctldPidFile=$w/run/slurmctld.pid
SlurmdPidFile=$w/run/slurmd.pid
SlurmctldLogFile=$w/log/slurmctld.log
SlurmdLogFile=$w/log/slurmd.log
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=check Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF=$w/slurm.conf
# munge: a key of its own, a socket of its own (the conf's AuthInfo names it for slurmctld and slurmd).
mkdir -p "$w/munge"
dd if=/dev/urandom of="$w/munge/key" bs=1024 count=1 status=none
chmod 700 "$w/munge"; chmod 400 "$w/munge/key"
munged --key-file="$w/munge/key" --socket="$w/munge/socket" --pid-file="$w/munge/pid" \
  --log-file="$w/log/munged.log" --seed-file="$w/munge/seed" -f >"$w/log/munged.out" 2>&1 \
  || no_slurm munged "$w/log/munged.out"
export MUNGE_SOCKET=$w/munge/socket
cleanup() {
  scancel --quiet --full -u root 2>/dev/null || true
  for p in "$w/run/slurmd.pid" "$w/run/slurmctld.pid" "$w/munge/pid"; do
    [ -f "$p" ] && kill "$(cat "$p")" 2>/dev/null
  done
}
trap cleanup EXIT
slurmctld -f "$w/slurm.conf" >"$w/log/slurmctld.out" 2>&1 || no_slurm slurmctld "$w/log/slurmctld.out"
slurmd -f "$w/slurm.conf" >"$w/log/slurmd.out" 2>&1 || no_slurm slurmd "$w/log/slurmd.out"
for _ in $(seq 60); do
  sinfo -h -o %T 2>/dev/null | grep -qE '^idle' && break
  sleep 0.5
done
sinfo -h -o %T 2>/dev/null | grep -qE '^idle' || { sinfo >"$w/log/sinfo.out" 2>&1; cat "$w/log/slurmctld.log" >>"$w/log/sinfo.out" 2>/dev/null; no_slurm "the node did not come up" "$w/log/sinfo.out"; }
echo "== one-node Slurm up: $(sinfo -h -o '%P %D node(s) %c CPUs %T')"

# The recipe's miniature: once through the Slurm array, once in one process.
EXP=(experiment --config "$recipe" --miniature --out "$w/slurm-runs" --shared "$w/slurm-shared")
"$bin" "${EXP[@]}" --plan "$w/plan.json" >/dev/null
n=$(python3 -c "import json; print(len(json.load(open('$w/plan.json'))['jobs']))")
jid=$(sbatch --parsable --array=0-$((n - 1)) --cpus-per-task=1 --output="$w/log/job-%a.out" \
  --chdir="$PWD" --wrap "OMP_WAIT_POLICY=passive $bin ${EXP[*]} --run \$SLURM_ARRAY_TASK_ID") \
  || no_slurm sbatch "$w/log/slurmctld.log"
echo "== submitted array job $jid: $n tasks"
t0=$(date +%s)
while squeue -h -j "$jid" 2>/dev/null | grep -q .; do
  if [ $(( $(date +%s) - t0 )) -gt 1200 ]; then echo "the array did not finish in 20 minutes"; squeue; exit 1; fi
  sleep 2
done
"$bin" "${EXP[@]}" --collect >/dev/null
"$bin" experiment --config "$recipe" --miniature --out "$w/one-runs" --shared "$w/one-shared" >/dev/null 2>"$w/log/one.err" \
  || { echo "the one-process run failed:"; tail -5 "$w/log/one.err"; exit 1; }
# The tables name their shared folder; otherwise they must be the same text.
sed "s|$w/slurm-shared|SHARED|g" "$w/slurm-runs/results.md" >"$w/slurm.md"
sed "s|$w/one-shared|SHARED|g" "$w/one-runs/results.md" >"$w/one.md"
# and every run's figures (runs.json: scores, losses, steps; not its wall-clock seconds)
sed "s|$w/slurm-shared|SHARED|g; s|$w/slurm-runs|RUNS|g; /\"seconds\":/d" "$w/slurm-runs/runs.json" >>"$w/slurm.md"
sed "s|$w/one-shared|SHARED|g; s|$w/one-runs|RUNS|g; /\"seconds\":/d" "$w/one-runs/runs.json" >>"$w/one.md"
if cmp -s "$w/slurm.md" "$w/one.md"; then
  echo "== the table through Slurm ($n array tasks, $(( $(date +%s) - t0 )) s) equals the one-process table and runs.json: $(wc -l <"$w/slurm-runs/results.md") lines, $(wc -c <"$w/slurm-runs/runs.json") bytes"
else
  echo "the tables differ:"; diff "$w/slurm.md" "$w/one.md" | head -20
  tail -n 3 "$w"/log/job-*.out | tail -n 30
  exit 1
fi
