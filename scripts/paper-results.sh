#!/usr/bin/env bash
# Regenerates docs/results/paper/: runs the `paper` experiment suite in the
# fast world (release build) and copies its report, table, summary and PNG
# plots (the SVGs and per-run series stay in the output directory, to keep
# the repository small).
#
#   scripts/paper-results.sh            # output in target/experiments/paper
set -euo pipefail
cd "$(dirname "$0")/.."
out=target/experiments/paper
docs=docs/results/paper
cargo build --release --locked -p hil_sim --bin hil-sim
target/release/hil-sim experiment --suite paper --out "$out"
rm -rf "$docs"
mkdir -p "$docs/plots"
cp "$out/report.md" "$out/runs.csv" "$out/summary.json" "$docs/"
cp "$out"/plots/*.png "$docs/plots/"
echo "wrote $docs"
