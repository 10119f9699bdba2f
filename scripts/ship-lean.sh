#!/usr/bin/env bash
# Ships a finished `model-export train` run as the default `magec-lean`:
# the checkpoint chosen on the validation graphs (best.safetensors), its f32
# and int8 ONNX actors (the int8 calibrated on training-distribution graphs,
# its ranges committed beside it), the progress table and learning curve,
# then re-records the fixtures that are functions of the shipped files
# (the onboard int8 decision, the fuzzer's tiny model seeds).
#
#   scripts/ship-lean.sh models/training/lean-v2
#
# The model card (models/magec-lean.md) is written by hand from what this
# prints and from the suites' reports.
set -euo pipefail
cd "$(dirname "$0")/.."
run="${1:?usage: scripts/ship-lean.sh RUN_DIR (a model-export train --out folder)}"
[ -f "$run/best.safetensors" ] || { echo "$run/best.safetensors not found" >&2; exit 1; }

train="RAYON_NUM_THREADS=1 cargo run --release -p model_export --bin model-export -- train --config model_export/configs/lean.toml --out $run"
export_cmd=(cargo run --release -q -p model_export --bin model-export -- export)

cp "$run/best.safetensors" models/magec-lean.safetensors
cp "$run/progress.csv" models/magec-lean-progress.csv
cp "$run/learning_curve.png" models/magec-lean-learning-curve.png
"${export_cmd[@]}" --out models/magec-lean.onnx --training-command "$train"
"${export_cmd[@]}" --int8 --out models/magec-lean-int8.onnx --training-command "$train"

cargo test -q -p firmware_agent --test onboard_parity -- --ignored
cargo test -q -p tests --test fuzz_inputs write_tiny_model_seeds -- --ignored
sha256sum models/magec-lean.safetensors models/magec-lean.onnx models/magec-lean-int8.onnx
