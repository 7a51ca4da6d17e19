#!/usr/bin/env bash
# How the shipped seq2seq-mape models (src/tclflex/forecast/weights/mape/) were made: the shipped MSE models
# fine-tuned on Table II's MAPE in three stages, each from the one before, each early-stopped on the validation
# days' MAPE (about 36 minutes in all on 2 cores). Usage: scripts/train_mape_forecasters.sh [WORK_DIR]
set -euo pipefail
work=${1:-results/mape}
tclflex=${TCLFLEX:-.venv/bin/tclflex}
$tclflex forecast train --loss mape --init-from src/tclflex/forecast/weights --max-minutes 20 --out "$work/stage1"
$tclflex forecast train --loss mape --init-from "$work/stage1" --learning-rate 3e-4 --max-minutes 15 \
    --out "$work/stage2"
$tclflex forecast train --loss mape --init-from "$work/stage2" --learning-rate 3e-4 --load-dropout 0.25 \
    --max-minutes 12 --out "$work/stage3"
echo "to ship: cp $work/stage3/{load.pt,solar.pt,metrics.json,table_ii.txt} src/tclflex/forecast/weights/mape/"
