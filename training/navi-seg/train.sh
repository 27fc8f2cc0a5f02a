#!/usr/bin/env bash
# Reproduces the shipped navi-seg model: exports training views from the simulator's
# train scenes, trains on the CPU, and writes assets/navi-seg/{navi-seg.onnx,model.json}.
#
#   bash training/navi-seg/train.sh [OUT_DIR]      (default: assets/navi-seg)
#
# Environment: IMAGES (default 8000), WORK (default .navi/seg-train), and any extra
# train.py options in TRAIN_ARGS (e.g. TRAIN_ARGS="--max-minutes 45").
# Checkpoints go to $WORK/checkpoints every 5 minutes: rerunning with the same
# TRAIN_ARGS resumes where the last run stopped (other arguments start afresh).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
OUT="${1:-$ROOT/assets/navi-seg}"
WORK="${WORK:-$ROOT/.navi/seg-train}"
IMAGES="${IMAGES:-8000}"
cd "$ROOT"
python3 -m pip install -q -r training/navi-seg/requirements.txt
if [ ! -f "$WORK/index.jsonl" ]; then
  cargo run -q --release -p navi-sim -- export-dataset --split train --images "$IMAGES" --out "$WORK"
fi
# shellcheck disable=SC2086
python3 training/navi-seg/train.py --data "$WORK" --out "$OUT" ${TRAIN_ARGS:-}
