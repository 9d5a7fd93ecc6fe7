# The README's commands. Every target installs first (idempotent, a few seconds when done).
VENV ?= .venv
PY := $(VENV)/bin/python
export PYTHONHASHSEED := 0

.PHONY: help install quickstart lint test test-all bench clean
.DEFAULT_GOAL := help

## This list: each target and the comment above it.
help:
	@awk '/^## /{doc = doc substr($$0, 4) " "; next} /^[a-z-]+:/{if (doc) {sub(/:.*/, "", $$1); printf "  make %-10s %s\n", $$1, doc}; doc = ""; next} {doc = ""}' $(MAKEFILE_LIST)

## Create .venv and install the project with every dependency (CPU torch pinned first).
install:
	VENV=$(VENV) bash scripts/install.sh

## Main job on the embedded default objects (pybullet_data random_urdfs).
quickstart: install
	$(PY) datagen/generate.py stage=objects objects=random_urdfs objects.limit=20
	$(PY) datagen/generate.py stage=scenes objects=random_urdfs objects.limit=20 num_scenes=40
	$(PY) predict.py checkpoint=models/graspnet2_cpu.ckpt input=examples/ycb_scene_cloud.npy out=outputs/quickstart/prediction
	@echo "grasp databases: outputs/quickstart/objects/ (rerun outputs/quickstart/object_grasps.rrd)"
	@echo "scene dataset:   outputs/quickstart/dataset/ (rerun outputs/quickstart/scenes.rrd, outputs/quickstart/scenes.png)"
	@echo "prediction:      outputs/quickstart/prediction/ (grasps.npz/json; rerun the .rrd there)"
	@echo "train a model:   $(PY) train.py +experiment=quickstart   (about 12 minutes on 2 cores)"

## Style, formatting, types and the layer contract (pyproject: [tool.ruff], [tool.mypy],
## [tool.importlinter]; docs/architecture.md). Runs on Python sources only.
lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports

## The quick loop, under 3 minutes on two cores: the library's tests (tests/unit, slow ones
## excluded; see pyproject markers) on two workers (pytest-xdist). Includes the layer contract
## (tests/unit/test_boundaries.py).
test: install
	$(PY) -m pytest -q -n 2 tests/unit

## Every test, as CI runs it (.ci/run): tests/unit, the entry points end to end
## (tests/integration) and the slow subprocess tests (DDP, multirun, joblib launcher, kill -9).
test-all: install
	$(PY) -m pytest -q -n 2 -m ""

## The single-object planning benchmark (outputs/bench/single_object.json); the others are
## bench/*.py.
bench: install
	$(PY) bench/single_object.py

## Remove the quickstart outputs and pytest's cache.
clean:
	rm -rf outputs/quickstart .pytest_cache
