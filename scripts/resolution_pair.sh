#!/usr/bin/env bash
# The resolution pair of issue 27 (docs/model_card.md, "The resolution pair"): the release
# stack (SA 1024 at radius 0.1) and 2,048 first-stage centroids at the same radius, both from
# scratch under +experiment=study, side by side on one thread each, resumable over sessions.
# Launch it from a separate git worktree so that edits cannot disturb it, and run nothing
# heavy beside it.
#
#   scripts/resolution_pair.sh BUDGET [OUTPUT_DIR]
#
# BUDGET: this segment's trainer.max_time for each run (e.g. 00:01:45:00; max_time counts the
# wall time of earlier segments too, so each run is given its elapsed time plus BUDGET).
# Each run continues from, in order: its newest last.ckpt under OUTPUT_DIR (ckpt_path=last), else
# the repository's copy (models/resolution_pair_{base,sa2048}_last.ckpt), else from scratch.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
BUDGET=${1:?give the budget of this segment, e.g. 00:01:45:00}
OUT=${2:-outputs}
common=(+experiment=study model=bins runtime.torch_threads=1 "paths.output_dir=$OUT"
  +callbacks.last_checkpoint.every_n_train_steps=500 callbacks.last_checkpoint.every_n_epochs=null)

start() {  # RUN_NAME COPY: the ckpt_path override of a run
  if compgen -G "$OUT/$1/runs/*/checkpoints/last.ckpt" > /dev/null; then echo "ckpt_path=last"
  elif [ -f "$2" ]; then echo "ckpt_path=$2"
  fi
}

elapsed() {  # CHECKPOINT: seconds its Timer had counted (0 without one)
  [ -n "$1" ] || { echo 0; return; }
  "$PY" -c 'import sys, torch
c = torch.load(sys.argv[1], map_location="cpu", weights_only=False)
print(int(c["callbacks"].get("Timer", {}).get("time_elapsed", {}).get("train", 0)))' "$1"
}

budget_after() {  # CHECKPOINT: max_time = elapsed + BUDGET, as DD:HH:MM:SS
  IFS=: read -r d h m s <<< "$BUDGET"
  total=$(( $(elapsed "$1") + ((10#$d * 24 + 10#$h) * 60 + 10#$m) * 60 + 10#$s ))
  printf "%02d:%02d:%02d:%02d" $((total / 86400)) $((total % 86400 / 3600)) $((total % 3600 / 60)) $((total % 60))
}

checkpoint_of() {  # RUN_NAME COPY: the file the run resumes from ("" from scratch)
  case "$(start "$1" "$2")" in
    ckpt_path=last) ls -t "$OUT/$1"/runs/*/checkpoints/last.ckpt | head -1 ;;
    ckpt_path=*) echo "$2" ;;
  esac
}

mkdir -p "$OUT/logs"
for variant in base sa2048; do
  copy=models/resolution_pair_${variant}_last.ckpt
  if [ "$variant" = base ]; then  # the run of "A first look at the finer first stage", resumed
    name=study_fine_base; extra=()
  else
    name=study_sa2048; extra=(model.backbone.sa.0.npoint=2048)
  fi
  ckpt=$(checkpoint_of "$name" "$copy")
  OMP_NUM_THREADS=1 nohup "$PY" train.py "${common[@]}" run_name="$name" $(start "$name" "$copy") \
    trainer.max_time="$(budget_after "$ckpt")" "${extra[@]}" > "$OUT/logs/$name.log" 2>&1 &
done
wait
