#!/usr/bin/env bash
# The long edge-model run: resumable (rerun to continue from models/fish2mesh/state/edge),
# one process per core (DDP on gloo), fresh shards picked up every 500 steps.
# MINUTES (default 60) bounds this stretch; the state is checkpointed every 100 steps.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PY:-.venv/bin/python}
NPROC=${NPROC:-$(nproc)}
DATA=${DATA:-models/fish2mesh/runs/data}
export OMP_NUM_THREADS=1
exec "$PY" -m torch.distributed.run --standalone --nproc-per-node "$NPROC" -m models.fish2mesh.train \
    --variant edge --override '{"drop_path": 0.0, "joint_pool_dim": 16}' --data "$DATA" \
    --train-splits "${TRAIN_SPLITS:-train_*}" --reload-every 500 ${POOL:+--pool-shards $POOL} \
    --val-split "${VAL_SPLIT:-val}" --out models/fish2mesh/state/edge --batch 32 --lr 1e-3 --warmup 300 \
    --val-every 500 --ckpt-every 100 --max-minutes "${MINUTES:-60}" --plot docs/model_loss_edge.png "$@"
