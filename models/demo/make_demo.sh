#!/usr/bin/env bash
# Rebuild the shipped demo recording and the shipped tables of the default lens.
# Run from the workspace root after training/exporting models/edge/ (models/README.md).
set -euo pipefail
F="cargo run --release -q -p f2m-tools --bin f2m --"
# 24 frames of held-out (test-split) subjects, through the shipped default lens.
$F synth --force --out models/demo/demo.f2mrec --frames 24 --subjects 4 --seed 2026 --split test --lens calib/default.toml
# Remap + EPE tables of the default lens for the shipped model (both the f32 and the
# quantised graph carry the same EPE table, so one set serves both).
$F tables --calib calib/default.toml --model models/edge/edge_int8.onnx --out models/edge/tables
