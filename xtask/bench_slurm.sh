#!/usr/bin/env bash
# The Slurm backend's per-unit overhead against the local backend, and how many units per
# array task amortise it (`cargo xtask bench-slurm`, on the one-node Slurm of
# `cargo xtask slurm-up`). The work: 12 singles units (6 gains x 2 seeds) of StackCube with
# fewer probes, about 2 s each. Every Slurm run's sweep.json is compared with the local one.
#
#   bench_slurm.sh CSA_BINARY
set -euo pipefail
CSA=$(realpath "${1:?usage: $0 CSA_BINARY}")
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=$(mktemp -d /tmp/csa-bench-slurm.XXXXXX)
trap 'rm -rf "$WORK"' EXIT
CFG=$WORK/small-stack.toml
sed -e 's/^episodes_per_mix = 4/episodes_per_mix = 1/' \
    -e 's/^probe_episodes = 4/probe_episodes = 1/' \
    -e 's/^n_transition_probes = 256/n_transition_probes = 48/' \
    "$ROOT/configs/stack-residual.toml" > "$CFG"
grep -q '^n_transition_probes = 48' "$CFG" || { echo "bench_slurm: config edit failed" >&2; exit 1; }
SET="dynamics.actuator_gain=0.95,0.96,0.97,0.98,0.99,1.0"
SWEEP=stack-residual/sweep-dynamics.actuator_gain-singles
cd "$WORK"
seconds() {
    local start end
    start=$(date +%s%N)
    "$@" > /dev/null 2>&1
    end=$(date +%s%N)
    awk -v a="$start" -v b="$end" 'BEGIN { printf "%.2f", (b - a) / 1e9 }'
}
run() { "$CSA" sweep --config "$CFG" --set "$SET" --singles --seeds 0..2 --results "$@"; }
local_s=$(seconds run "$WORK/local" --threads 2)
echo "local, 2 threads: $local_s s for 12 units"
for n in 1 2 3 6; do
    s=$(seconds run "$WORK/s$n" --backend slurm --wait --units-per-task "$n")
    cmp -s "$WORK/s$n/$SWEEP/sweep.json" "$WORK/local/$SWEEP/sweep.json" ||
        { echo "bench_slurm: sweep.json of units-per-task $n differs from local" >&2; exit 1; }
    tasks=$(( (12 + n - 1) / n ))
    echo "slurm, $n unit(s) per task ($tasks tasks, 2 at a time): $s s; +$(awk -v a="$s" -v b="$local_s" 'BEGIN { printf "%.2f", a - b }') s over local; sweep.json identical"
done
SUB=$WORK/s1/$SWEEP/slurm/1/submission.json
echo "csa unit on a finished unit (process start, config, grid): $(seconds "$CSA" unit --submission "$SUB" --index 0) s"
echo "csa merge of 12 seed files: $(seconds "$CSA" merge --submission "$SUB") s"
