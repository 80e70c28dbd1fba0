#!/usr/bin/env bash
# Re-ship the edge model from the committed training state: the error head on the frozen
# EMA weights, export + tract check, int8, reports, the demo recording and the default
# lens's tables for the new model id, signatures (the development key), the daemon rebuilt
# with the new tables linked in. Every step is one of models/README.md's; run from any
# directory. Outputs under $OUT (default target/reship): logs and the reports' JSON.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PY:-.venv/bin/python}
D=${DATA:-models/fish2mesh/runs/data}
OUT=${OUT:-target/reship}
S=models/fish2mesh/state/edge
SPLITS="--split test_dr --split test_heldout_style --split test_heldout_lens --split test_default_lens"
mkdir -p "$OUT"
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}

# The error head's training frames: the newest 30 complete shards unless CONF_SPLITS names
# others (shard numbers differ between machines: the stream continues from the newest it finds).
NEWEST=$(ls -d $D/stream_*/meta.json 2>/dev/null | sort | tail -n 30 | xargs -r -n1 dirname | xargs -r -n1 basename | paste -sd, -)
CONF_SPLITS=${CONF_SPLITS:-$NEWEST}
[ -n "$CONF_SPLITS" ] || { echo "reship: no complete stream_* shards under $D (models/README.md renders them)" >&2; exit 1; }
echo "== error head (train_conf.py) on $S/ema.pt, frames of $CONF_SPLITS"
$PY -m models.fish2mesh.train_conf --ckpt $S/ema.pt --data $D --threads 2 \
    --splits "$CONF_SPLITS" --val-split val_dr \
    --cache $S/conf_features.npz --out $S/ema_conf.pt | tee "$OUT/conf_fit.json"

echo "== export + onnxruntime and tract checks"
$PY -m models.fish2mesh.export --ckpt $S/ema_conf.pt --out models/edge/edge_f32.onnx --check-npz "$OUT/edge_check.npz"
cargo build --workspace --release -q --examples
target/release/examples/tract_latency models/edge/edge_f32.onnx --check "$OUT/edge_check.npz" --runs 20 --warmup 5

echo "== int8"
$PY -m models.fish2mesh.quantize --onnx models/edge/edge_f32.onnx --form qlinear --select fc1,fc2 --fold-bias \
    --data $D --calib-split val_dr --calib-n 64 --out models/edge/edge_int8.onnx

echo "== reports: the checkpoint (docs/model_report.*), then both graphs"
$PY -m models.fish2mesh.report --data $D --mean-from 'stream_*' --ckpt $S/ema_conf.pt $SPLITS \
    --json docs/model_report.json --plot docs/model_report.png
for g in f32 int8; do
    $PY -m models.fish2mesh.report --data $D --mean-from 'stream_*' --onnx models/edge/edge_$g.onnx $SPLITS \
        --json "$OUT/report_$g.json"
done

echo "== demo recording and the default lens's tables; signatures"
models/demo/make_demo.sh
chmod 600 keys/dev-signing.secret
cargo build --workspace --release -q
# The device's compiled graph (decluttered NNEF, tagged with the new model id; checked
# against the ONNX graph). tract's NNEF cannot hold the int8 graph's quantisation ops, so
# the int8 form loads from ONNX.
target/release/f2m compile models/edge/edge_f32.onnx
target/release/f2m sign --key keys/dev-signing.secret models/edge/edge_f32.onnx models/edge/edge_int8.onnx \
    models/edge/edge_f32.nnef.tar models/edge/tables/remap.f2mt models/edge/tables/epe.f2mt
echo "== done: now cargo test --workspace --release --all-features, then update models/edge/MODEL_CARD.md from $OUT"
