#!/usr/bin/env bash
# Fleets of 16 and 32 robots in the SIL (docs/sil.md, "Fleets of 16 and 32").
#
#   scripts/sil-scale.sh [OUT_DIR]      (default docs/results/sil-scale)
#
# Generates a 180-node lattice (seeded), then runs `hil-sim sil` with the
# shipped MAGEC policy for 16 and for 32 agents over 1 800 simulated
# seconds with two robots SIGKILLed (300 s and 1 100 s), 10 % of messages
# delivered. Each run writes OUT_DIR/agents-N/{summary.txt,summary.json,
# timeseries.csv}: the speed-up achieved, CPU seconds per simulated second
# and peak RSS of every agent, one-way latency, frames per second on the
# fleet's keys, crashes, and which survivors noticed each SIGKILL.
#
# Environment
#   SPEEDUP   simulated seconds per wall-clock second (default 20: what 32
#             agents sustain on a 2-core machine)
#   SEED      the runs' seed (default 1)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docs/results/sil-scale}
speedup=${SPEEDUP:-20}
seed=${SEED:-1}

cargo build --release --locked -p hil_sim -p firmware_agent --bins
bin="${CARGO_TARGET_DIR:-target}/release"
mkdir -p "$out"
map="$out/lattice-180.graph"
"$bin/hil-sim" generate --family lattice --nodes 180 --seed 7 --out "$map"

for n in 16 32; do
    dir="$out/agents-$n"
    run_dir=$(mktemp -d)
    mkdir -p "$dir"
    echo "== $n agents (run directory $run_dir)"
    "$bin/hil-sim" sil --strategy magec --map "$map" --agents "$n" \
        --duration 1800 --attrition 300,1100 --comms 0.1 \
        --speedup "$speedup" --seed "$seed" \
        --run-dir "$run_dir" --out "$dir" | tee "$dir/summary.txt"
    # The run directory (the run log holds every frame: ~300 MB for 32
    # agents) stays out of the repository.
    rm -rf "$run_dir"
done
