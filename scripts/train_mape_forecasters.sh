#!/usr/bin/env bash
# How the shipped seq2seq-mape models (src/tclflex/forecast/weights/mape/) were made: the shipped MSE models
# fine-tuned on Table II's MAPE in two stages, each early-stopped on the validation days' MAPE (about 15 minutes
# each on 2 cores): stage 1 with Adam 1e-3, stage 2 from stage 1 with 3e-4.
# (The format-2 models had a third stage, 3e-4 with --load-dropout 0.25; README, "Measured with the format-2
# models". Ensembles of such runs, `tclflex forecast ensemble`, gained 0.1 point: README, "Ensembles".)
# Usage: scripts/train_mape_forecasters.sh [WORK_DIR]
set -euo pipefail
work=${1:-results/mape}
tclflex=${TCLFLEX:-.venv/bin/tclflex}
$tclflex forecast train --loss mape --init-from src/tclflex/forecast/weights --max-minutes 20 --out "$work/stage1"
$tclflex forecast train --loss mape --init-from "$work/stage1" --learning-rate 3e-4 --max-minutes 20 \
  --out "$work/stage2"
echo "to ship: cp $work/stage2/{load.pt,solar.pt,metrics.json,table_ii.txt} src/tclflex/forecast/weights/mape/"
