#!/usr/bin/env bash
# Regenerates docs/results/SUITE/ for a shipped experiment suite (paper,
# generalisation): runs it in the fast world (release build) and copies its
# report, table, summary and PNG plots (the SVGs and per-run series stay in
# the output directory, to keep the repository small).
#
#   scripts/results.sh paper             # output in target/experiments/paper
#   scripts/results.sh generalisation
set -euo pipefail
cd "$(dirname "$0")/.."
suite=${1:?usage: scripts/results.sh paper|generalisation}
out=target/experiments/$suite
docs=docs/results/$suite
cargo build --release --locked -p hil_sim --bin hil-sim
rm -rf "$out"
target/release/hil-sim experiment --suite "$suite" --out "$out"
rm -rf "$docs"
mkdir -p "$docs/plots"
cp "$out/report.md" "$out/runs.csv" "$out/summary.json" "$docs/"
cp "$out"/plots/*.png "$docs/plots/"
echo "wrote $docs"
