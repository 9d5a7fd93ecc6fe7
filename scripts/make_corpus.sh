#!/usr/bin/env bash
# The training corpus and the YCB set of docs/data.md ("The training corpus"), with the default
# labelling. Resumable: run it again after an interruption (planned objects and finished shards
# are skipped; a second copy running on the same folders is refused).
#
#   scripts/make_corpus.sh [OUTPUT_DIR] [YCB_ROOT]
#
# OUTPUT_DIR: paths.output_dir (default: outputs); YCB_ROOT: the YCB mesh folder (default:
# ../shared/ycb; the YCB set is skipped when it is absent). PYTHON picks the interpreter
# (default .venv/bin/python); WORKERS the processes per stage (default 2).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
OUT=${1:-outputs}
YCB=${2:-../shared/ycb}
W=${WORKERS:-2}
if [ -d "$YCB/meshes" ]; then
  YCB=$(realpath "$YCB")
  "$PY" datagen/generate.py stage=objects objects=mesh_folder objects.root="$YCB" run_name=ycb num_workers="$W" rrd_objects=0 paths.output_dir="$OUT"
  "$PY" datagen/generate.py stage=scenes objects=mesh_folder objects.root="$YCB" run_name=ycb num_workers="$W" num_scenes=300 rrd_samples=0 paths.output_dir="$OUT"
else
  echo "[corpus] no YCB folder at $YCB: the YCB set is skipped"
fi
"$PY" datagen/generate.py stage=objects objects.limit=500 run_name=urdf num_workers="$W" rrd_objects=0 paths.output_dir="$OUT"
"$PY" datagen/generate.py stage=scenes objects.limit=500 run_name=urdf num_workers="$W" num_scenes=2100 rrd_samples=0 paths.output_dir="$OUT"
echo "[corpus] done: $OUT/urdf/dataset, $OUT/ycb/dataset"
