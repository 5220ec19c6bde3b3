#!/usr/bin/env bash
# A private single-node Slurm cluster for the tests (Debian's slurmctld, slurmd and munge).
#
#   tests/slurm/cluster.sh start DIR   start munged, slurmctld and slurmd with their state,
#                                      spool, sockets, logs and slurm.conf in DIR; waits
#                                      until the node is idle; prints SLURM_CONF=DIR/slurm.conf
#   tests/slurm/cluster.sh stop DIR    stop the three daemons started in DIR (by their pid
#                                      files) and wait until they are gone
#
# It touches nothing outside DIR: its own munge key and socket, its own ports (the first free
# pair from 16817), SlurmUser=root, ProctrackType=proctrack/linuxproc, TaskPlugin=task/none,
# no cgroups and no accounting. Exit 3 means the packages are missing (the caller skips), any
# other non-zero exit a cluster that did not come up (its logs are printed).
set -euo pipefail

usage() { echo "usage: $0 start|stop DIR" >&2; exit 2; }
[ $# -eq 2 ] || usage
action=$1
dir=$2

stop_pid_file() { # pid file, daemon name
  local f=$1 pid
  [ -f "$f" ] || return 0
  pid=$(cat "$f" 2>/dev/null || true)
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
    kill -TERM "$pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null || true
  fi
  rm -f "$f"
}

case $action in
stop)
  [ -d "$dir" ] || exit 0
  export PATH="$PATH:/usr/sbin"
  # end the jobs first, so that no task outlives its node daemon
  if [ -f "$dir/slurm.conf" ] && [ -f "$dir/slurmctld.pid" ]; then
    export SLURM_CONF="$dir/slurm.conf"
    if timeout 10 scancel --full --quiet --user="$(id -un)" 2>/dev/null; then
      for _ in $(seq 100); do
        [ -z "$(timeout 5 squeue -h -o %i 2>/dev/null)" ] && break
        sleep 0.1
      done
    fi
  fi
  stop_pid_file "$dir/slurmd.pid"
  stop_pid_file "$dir/slurmctld.pid"
  stop_pid_file "$dir/munged.pid"
  exit 0
  ;;
start) ;;
*) usage ;;
esac

for b in munged mungekey slurmctld slurmd sbatch squeue scontrol sinfo; do
  if ! command -v "$b" >/dev/null 2>&1 && [ ! -x "/usr/sbin/$b" ]; then
    echo "$b is not installed (apt-get install -y slurmctld slurmd munge slurm-client)" >&2
    exit 3
  fi
done
export PATH="$PATH:/usr/sbin"
if [ "$(id -u)" != 0 ]; then
  echo "the private cluster runs its daemons as root (SlurmUser=root); run as root" >&2
  exit 3
fi

mkdir -p "$dir"
dir=$(cd "$dir" && pwd)
mkdir -p "$dir/state" "$dir/spool" "$dir/munge" "$dir/log"
chmod 700 "$dir/munge"

port_free() { ! (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }
port=16817
while ! port_free "$port" || ! port_free $((port + 1)); do port=$((port + 2)); done

host=$(hostname -s)
cpus=$(nproc)
mem=$(awk '/MemTotal/ { printf "%d", $2 / 1024 / 2 }' /proc/meminfo)

[ -f "$dir/munge/munge.key" ] || mungekey --create --keyfile="$dir/munge/munge.key" --force
chmod 600 "$dir/munge/munge.key"
munged --force --socket="$dir/munge/munge.socket" --key-file="$dir/munge/munge.key" \
  --pid-file="$dir/munged.pid" --log-file="$dir/log/munged.log" \
  --seed-file="$dir/munge/munged.seed"

cat >"$dir/slurm.conf" <<CONF
# private single-node cluster of hmcc's tests (tests/slurm/cluster.sh)
ClusterName=hmcc
SlurmctldHost=$host
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$dir/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
MinJobAge=300
MaxArraySize=1001
MaxJobCount=10000
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF

export SLURM_CONF="$dir/slurm.conf"
fail() {
  echo "the private Slurm cluster did not come up: $1" >&2
  for f in "$dir"/log/*.log; do echo "--- $f" >&2; tail -n 20 "$f" >&2 || true; done
  "$0" stop "$dir"
  exit 1
}
slurmctld -i -f "$SLURM_CONF" || fail "slurmctld did not start"
slurmd -f "$SLURM_CONF" -N "$host" || fail "slurmd did not start"
for _ in $(seq 150); do
  state=$(sinfo -h -n "$host" -o %t 2>/dev/null || true)
  case $state in idle|mix|alloc) echo "SLURM_CONF=$SLURM_CONF"; exit 0 ;; esac
  sleep 0.2
done
fail "node $host is '${state:-unknown}' after 30 s"
