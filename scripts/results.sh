#!/usr/bin/env bash
# Regenerates docs/results/SUITE/ for a shipped experiment suite (paper,
# generalisation): runs it in the fast world (release build) and copies its
# report, table, summary and PNG plots (the SVGs and per-run series stay in
# the output directory, to keep the repository small); for generalisation
# also ratios.md, MAGEC against the best classic strategy per setting
# (scripts/compare-suites.py ratios). Through `cargo run`, so it finds the
# binary wherever CARGO_TARGET_DIR puts it.
#
#   scripts/results.sh paper             # output in target/experiments/paper
#   scripts/results.sh generalisation
set -euo pipefail
cd "$(dirname "$0")/.."
suite=${1:?usage: scripts/results.sh paper|generalisation}
out=target/experiments/$suite
docs=docs/results/$suite
rm -rf "$out"
cargo run --release --locked -q -p hil_sim --bin hil-sim -- experiment --suite "$suite" --out "$out"
rm -rf "$docs"
mkdir -p "$docs/plots"
cp "$out/report.md" "$out/runs.csv" "$out/summary.json" "$docs/"
cp "$out"/plots/*.png "$docs/plots/"
if [ "$suite" = generalisation ]; then
    scripts/compare-suites.py ratios "$docs/runs.csv" > "$docs/ratios.md"
fi
echo "wrote $docs"
