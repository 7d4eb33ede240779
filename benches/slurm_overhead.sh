#!/usr/bin/env bash
# Scheduling overhead of the Slurm executor on a running cluster (the local one of
# /work/shared/slurm/start-local-slurm.sh, or any), against the local executor, side by side.
#
#   SLURM_CONF=/tmp/sdt-slurm/slurm.conf benches/slurm_overhead.sh [REPEATS]
#
# Stages are the engine's test kinds with 1-element arrays, so what is measured is the engine and
# Slurm, not the work:
#   chain  K nodes, each the input of the next: every node is its own submission round, so
#          (slurm - local) / K is the latency a node pays for going through Slurm
#          (sbatch, scheduling, job launch, `sdt exec-node` start-up, completion detection);
#   fan    one sweep of N independent nodes, submitted as one job array: the slope between N1 and
#          N2 tasks is the cost of one more array task on this cluster (its CPUs run tasks in
#          parallel, so this is throughput, not latency).
# Also timed alone: Slurm running arrays of `true` tasks (what the cluster itself costs, beside
# what sdt adds), one `sbatch`, one `squeue` (as the executor calls them), one `sdt exec-node`
# start-up on a cached node. Prints a Markdown table; medians of REPEATS (default 3) runs.
set -euo pipefail
cd "$(dirname "$0")/.."
export SLURM_CONF="${SLURM_CONF:-${SDT_SLURM_CONF:?set SLURM_CONF to the cluster\'s slurm.conf}}"
repeats=${1:-3}
K=${K:-8}
N1=${N1:-2}
N2=${N2:-34}
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/sdt-target}"
cargo build --release -q -p sdt --bin sdt
sdt="$CARGO_TARGET_DIR/release/sdt"
export SDT_TEST_KINDS=1
work=$(mktemp -d /tmp/sdt-slurm-bench.XXXXXX)
trap 'rm -rf "$work"' EXIT

chain() {
  echo "[pipeline]"; echo "name = \"chain\""
  echo "[stages.s1]"; echo "kind = \"test.source\""; echo "params = { len = 1, value = $1 }"
  for i in $(seq 2 "$K"); do
    echo "[stages.s$i]"; echo "kind = \"test.map\""; echo "inputs = { x = \"s$((i - 1))\" }"
  done
}
fan() {
  echo "[pipeline]"; echo "name = \"fan\""
  echo "[stages.params]"; echo "kind = \"sweep\""
  echo "sweep.grid.value = { range = [$2, $(($2 + $1))] }"
  echo "[stages.src]"; echo "kind = \"test.source\""; echo "foreach = \"params\""; echo "params = { len = 1 }"
}

now() { date +%s.%N; }
median() { sort -g | awk '{ a[NR] = $1 } END { print a[int((NR + 1) / 2)] }'; }

# Seconds of one fresh run (new values every time, in a new cache, so nothing is cached): $1
# executor, $2 poll, $3 generator, $4 size. `measure` runs it in a subshell, so the run counter
# lives in a file.
run_once() {
  local seq_no
  seq_no=$(( $(cat "$work/seq" 2>/dev/null || echo 0) + 1 ))
  echo "$seq_no" > "$work/seq"
  local file="$work/p$seq_no.toml" cache="$work/c$seq_no"
  case $3 in
    chain) chain "$seq_no" > "$file" ;;
    fan) fan "$4" $((seq_no * 100000)) > "$file" ;;
  esac
  local t0 t1
  t0=$(now)
  SDT_SLURM_POLL=$2 "$sdt" run -q --executor "$1" --cache "$cache" "$file"
  t1=$(now)
  rm -rf "$cache"
  echo "$t1 - $t0" | bc -l
}
measure() { for _ in $(seq 1 "$repeats"); do run_once "$@"; done | median; }

row() { printf '| %s | %s |\n' "$1" "$2"; }
ms() { printf '%.0f ms' "$(echo "$1 * 1000" | bc -l)"; }

load0=$(cut -d' ' -f1-3 /proc/loadavg)
local_chain=$(measure local 1 chain)
slurm_chain=$(measure slurm 1 chain)
slurm_chain_fast=$(measure slurm 0.2 chain)
local_n1=$(measure local 1 fan "$N1")
local_n2=$(measure local 1 fan "$N2")
slurm_n1=$(measure slurm 1 fan "$N1")
slurm_n2=$(measure slurm 1 fan "$N2")

# The primitives.
cat > "$work/true.sh" <<'EOF'
#!/bin/bash
true
EOF
id=$(sbatch --parsable --array=0-0 --output=/dev/null "$work/true.sh")
t_sbatch=$(for _ in $(seq 1 5); do t0=$(now); id=$(sbatch --parsable --array=0-0 --output=/dev/null "$work/true.sh"); t1=$(now); echo "$t1 - $t0" | bc -l; done | median)
t_squeue=$(for _ in $(seq 1 5); do t0=$(now); squeue --noheader --array --states=all --format='%i|%T' --jobs="$id" >/dev/null; t1=$(now); echo "$t1 - $t0" | bc -l; done | median)
# Slurm alone, for comparison: an array of N `true` tasks, from sbatch until none is pending,
# running or completing.
slurm_alone() {
  local t0 t1 job
  t0=$(now)
  job=$(sbatch --parsable --array=0-$(($1 - 1)) --output=/dev/null "$work/true.sh")
  while [ -n "$(squeue --noheader --jobs="$job" --states=PD,R,CG 2>/dev/null)" ]; do sleep 0.02; done
  t1=$(now)
  echo "$t1 - $t0" | bc -l
}
alone_1=$(for _ in $(seq 1 "$repeats"); do slurm_alone 1; done | median)
alone_n1=$(for _ in $(seq 1 "$repeats"); do slurm_alone "$N1"; done | median)
alone_n2=$(for _ in $(seq 1 "$repeats"); do slurm_alone "$N2"; done | median)
chain 0 > "$work/warm.toml"
"$sdt" run -q --cache "$work/warm" "$work/warm.toml"
t_exec=$(for _ in $(seq 1 5); do t0=$(now); "$sdt" exec-node --pipeline "$work/warm.toml" --cache "$work/warm" --node s1 >/dev/null; t1=$(now); echo "$t1 - $t0" | bc -l; done | median)

echo "Slurm $(sbatch --version | awk '{ print $2 }'), $(sinfo --noheader --format='%c CPUs, %N' | head -1); $(nproc) cores here ($(lscpu | sed -n 's/^Model name: *//p')); $(date -u '+%Y-%m-%d %H:%M') UTC; load average before/after: $load0 / $(cut -d' ' -f1-3 /proc/loadavg); medians of $repeats runs"
echo
echo "| measurement | value |"
echo "|---|---|"
row "chain of $K: local executor" "$(ms "$local_chain")"
row "chain of $K: slurm executor (poll 1 s)" "$(ms "$slurm_chain")"
row "chain of $K: slurm executor (poll 0.2 s)" "$(ms "$slurm_chain_fast")"
row "**per node** through Slurm, poll 1 s: (slurm - local) / $K" "**$(ms "$(echo "($slurm_chain - $local_chain) / $K" | bc -l)")**"
row "**per node** through Slurm, poll 0.2 s" "**$(ms "$(echo "($slurm_chain_fast - $local_chain) / $K" | bc -l)")**"
row "fan of $N1 / $N2: local executor" "$(ms "$local_n1") / $(ms "$local_n2")"
row "fan of $N1 / $N2: slurm executor, one array each" "$(ms "$slurm_n1") / $(ms "$slurm_n2")"
row "**per array task**: slurm slope - local slope" "**$(ms "$(echo "(($slurm_n2 - $slurm_n1) - ($local_n2 - $local_n1)) / ($N2 - $N1)" | bc -l)")**"
row "Slurm alone: 1-task array of \`true\`, sbatch → out of the queue" "$(ms "$alone_1")"
row "Slurm alone: $N1 / $N2-task array of \`true\`" "$(ms "$alone_n1") / $(ms "$alone_n2")"
row "Slurm alone: per array task (slope)" "$(ms "$(echo "($alone_n2 - $alone_n1) / ($N2 - $N1)" | bc -l)")"
row "one \`sbatch --parsable\` (1-task array)" "$(ms "$t_sbatch")"
row "one batched \`squeue\`" "$(ms "$t_squeue")"
row "one \`sdt exec-node\` start-up (cached node)" "$(ms "$t_exec")"
