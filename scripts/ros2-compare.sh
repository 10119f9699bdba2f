#!/usr/bin/env bash
# The default SIL scenario through ROS 2 against the SIL's own robot
# interface, same seed (docs/ros2.md, "Idleness through ROS 2").
#
#   scripts/ros2-compare.sh [OUT_DIR]      (default docs/results/ros2-sil)
#
# For each strategy and seed: `hil-sim sil` with `--robot-interface magec`
# and with `--robot-interface ros2` (MAGEC twice more through ROS 2, with
# `--ros-sensing onboard` and `frames`). Writes OUT_DIR/runs.csv, one row
# per run: strategy, seed, interface, sensing, time-averaged idleness (s),
# visits, crashes, agents lost, speed-up achieved, and the ROS run's
# idleness relative to the `magec` interface's on the same seed. Each run
# takes 90 s of wall-clock (1 800 simulated seconds at 20×); the agents are
# processes on the wall clock, so a rerun moves each figure a little.
#
# Environment
#   STRATEGIES  default "cyclic magec" (cyclic: `hil-sim sil`'s default)
#   SEEDS       default "0 1 2 3"
#   BASE_PORT   default 24100
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docs/results/ros2-sil}
strategies=${STRATEGIES:-cyclic magec}
seeds=${SEEDS:-0 1 2 3}
port=${BASE_PORT:-24100}

cargo build --release --locked -p hil_sim -p firmware_agent --bins
bin="${CARGO_TARGET_DIR:-target}/release"
mkdir -p "$out"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

csv="$out/runs.csv"
echo "strategy,seed,interface,sensing,avg_idleness_s,visits,crashes,agents_lost,speedup_achieved,vs_magec_interface" > "$csv"
for strategy in $strategies; do
    for seed in $seeds; do
        runs=("magec -")
        if [ "$strategy" = magec ]; then
            runs+=("ros2 onboard" "ros2 frames")
        else
            runs+=("ros2 onboard")
        fi
        base=""
        for r in "${runs[@]}"; do
            read -r interface sensing <<< "$r"
            args=(--strategy "$strategy" --seed "$seed" --base-port "$port" --json
                  --agent-bin "$bin/firmware-agent" --run-dir "$work/run")
            [ "$interface" = ros2 ] && args+=(--robot-interface ros2 --ros-sensing "$sensing")
            echo "== $strategy seed $seed $interface $sensing"
            "$bin/hil-sim" sil "${args[@]}" > "$work/out.json"
            row=$(python3 - "$work/out.json" "$base" <<'EOF'
import json, sys
d = json.load(open(sys.argv[1]))
base = float(sys.argv[2]) if sys.argv[2] else None
avg = d["avg_idleness_s"]
rel = "" if base is None else f"{100 * (avg / base - 1):+.1f}%"
print(f"{avg:.2f},{d['visits']},{d['crashes']},{d['agents_lost']},{d['speedup_achieved']:.2f},{rel}")
EOF
)
            [ -z "$base" ] && base=$(cut -d, -f1 <<< "$row")
            echo "$strategy,$seed,$interface,$sensing,$row" | tee -a "$csv"
        done
    done
done
echo "wrote $csv"
