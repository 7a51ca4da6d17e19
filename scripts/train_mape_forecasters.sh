#!/usr/bin/env bash
# How the shipped seq2seq-mape models (src/tclflex/forecast/weights/mape/) were made: the shipped MSE models
# fine-tuned on Table II's MAPE, early-stopped on the validation days' MAPE (about 15 minutes on 2 cores).
# (The format-2 models were fine-tuned in three stages: a second and a third run --init-from the one before,
# --learning-rate 3e-4, the third also --load-dropout 0.25; README, "Measured with the format-2 models".)
# Usage: scripts/train_mape_forecasters.sh [WORK_DIR]
set -euo pipefail
work=${1:-results/mape}
tclflex=${TCLFLEX:-.venv/bin/tclflex}
$tclflex forecast train --loss mape --init-from src/tclflex/forecast/weights --max-minutes 20 --out "$work/stage1"
echo "to ship: cp $work/stage1/{load.pt,solar.pt,metrics.json,table_ii.txt} src/tclflex/forecast/weights/mape/"
