#!/usr/bin/env bash
# Measures what a Slurm array task costs beyond its simulations, on the private single-node
# cluster of cluster.sh (or on the cluster SLURM_CONF names, if set), with the shipped L16 study.
#
#   cargo build --release && tests/slurm/overhead.sh [HMCC]      (HMCC: target/release/hmcc)
#
# Three submissions of the 16 runs: (a) 1 run per task, one task at a time: each task's
# overhead is the time from the previous row file (or the submission) to its row file, minus
# the simulation's own wall time; (b) 16 runs in one task: the fixed cost of one array from
# submission to the last row; (c) 1 run per task with every CPU in use: the throughput.
# Prints the figures docs/slurm.md quotes.
set -euo pipefail
cd "$(dirname "$0")/../.."
hmcc=$(realpath "${1:-target/release/hmcc}")
work=$(mktemp -d /tmp/hmcc-overhead.XXXXXX)
own_cluster=
if [ -z "${SLURM_CONF:-}" ]; then
  tests/slurm/cluster.sh start "$work/cluster" >/dev/null
  own_cluster=1
  export SLURM_CONF="$work/cluster/slurm.conf"
fi
cleanup() {
  if [ -n "$own_cluster" ]; then tests/slurm/cluster.sh stop "$work/cluster"; fi
  rm -rf "$work"
}
trap cleanup EXIT

submit() { # name, extra flags...
  local name=$1; shift
  local t0 t1
  t0=$(date +%s.%N)
  timeout 900 "$hmcc" doe studies/hm1_switch_l16.toml --executor slurm --out "$work/$name" "$@" \
    >/dev/null 2>"$work/$name.log"
  t1=$(date +%s.%N)
  echo "$t0 $t1" >"$work/$name.wall"
}

submit a --rows-per-task 1 --max-parallel 1
submit b --rows-per-task 16
submit c --rows-per-task 1

/usr/bin/python3 - "$work" <<'PY'
import json, os, statistics, sys
work = sys.argv[1]
def rows(name):
    d = os.path.join(work, name, "rows")
    out = []
    for f in os.listdir(d):
        if f.endswith(".json"):
            p = os.path.join(d, f)
            r = json.load(open(p))
            out.append((os.stat(p).st_mtime, r["seconds"], r["run"]))
    return sorted(out)
def wall(name):
    t0, t1 = map(float, open(os.path.join(work, name + ".wall")).read().split())
    return t0, t1
def submitted(name):
    return os.stat(os.path.join(work, name, "jobs/1/slurm_job_id")).st_mtime

a = rows("a"); prev = submitted("a"); over = []
for mtime, seconds, _ in a:
    over.append(mtime - prev - seconds); prev = mtime
sim_a = statistics.mean(s for _, s, _ in a)
print(f"(a) 1 run per task, 1 task at a time: per-task overhead (previous row file to this one, "
      f"minus the simulation) median {statistics.median(over):.2f} s, mean {statistics.mean(over):.2f} s, "
      f"min {min(over):.2f} s, max {max(over):.2f} s; simulation {sim_a:.3f} s per run")
print(f"    first task: submission to row file {a[0][0] - submitted('a'):.2f} s")
b = rows("b"); t0, t1 = wall("b")
sim_b = sum(s for _, s, _ in b)
print(f"(b) 16 runs in 1 task: submission to last row file {b[-1][0] - submitted('b'):.2f} s, "
      f"simulations {sim_b:.2f} s, so fixed cost {b[-1][0] - submitted('b') - sim_b:.2f} s; "
      f"hmcc doe wall time {t1 - t0:.2f} s")
c = rows("c"); t0, t1 = wall("c")
print(f"(c) 1 run per task, all CPUs ({os.cpu_count()}): submission to last row file "
      f"{c[-1][0] - submitted('c'):.2f} s for 16 runs = {16 / (c[-1][0] - submitted('c')):.2f} runs/s; "
      f"hmcc doe wall time {t1 - t0:.2f} s")
PY
