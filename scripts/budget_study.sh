#!/usr/bin/env bash
# The equal-budget study of issue 27 (docs/model_card.md, "Learning efficiency"): three
# trainings of the same wall-clock budget on the corpus of scripts/make_corpus.sh, one at a time,
# then 10 clutter rounds on novel objects with each run's best checkpoint (by
# val/top5_precision). Run it on a quiet machine: nothing else computing beside it.
#
#   scripts/budget_study.sh [BUDGET] [OUTPUT_DIR]
#
# BUDGET: trainer.max_time per configuration (default 00:01:00:00); OUTPUT_DIR: paths.output_dir
# (default outputs). Each run's metrics (train/samples_per_sec, test/rotation_valid,
# test/top5_precision) are in outputs/study/multiruns/<time>/<n>/csv/; the clutter results in
# outputs/study_clutter/<n>/.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
BUDGET=${1:-00:01:00:00}
OUT=${2:-outputs}
# regression (the paper's head) against bins at the paper's 8,192 points; then bins at 4,096
"$PY" train.py -m +experiment=study model=paper,bins trainer.max_time="$BUDGET" paths.output_dir="$OUT"
"$PY" train.py -m +experiment=study model=bins data.config.preprocess.num_points=4096 trainer.max_time="$BUDGET" paths.output_dir="$OUT"
for run in $(ls -d "$OUT"/study/multiruns/*/* | sort); do
  # the study keeps one top-k checkpoint: the best by val/top5_precision
  best=$(ls "$run"/checkpoints/epoch*.ckpt 2>/dev/null | head -1 || true)
  [ -n "$best" ] || { echo "[study] $run: no checkpoint"; continue; }
  name=$(echo "$run" | tr '/' '_')
  "$PY" evaluate.py +experiment=eval_paper tasks=[clutter] clutter.rounds=10 clutter.sets=[novel] \
    num_workers=2 grasp_planner=network grasp_planner.checkpoint="$best" run_name=study_clutter out="$OUT/study_clutter/$name" paths.output_dir="$OUT"
done
