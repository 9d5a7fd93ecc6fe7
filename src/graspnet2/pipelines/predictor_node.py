"""The ``predictor`` config group, made from ``PredictorConfig`` itself: one place for defaults.

``conf/predict.yaml`` (``predictor: default`` in its defaults list) and
``conf/grasp_planner/network.yaml`` (``/predictor@predictor: default``) compose this group, so
``python predict.py``, ``python evaluate.py`` and ``GraspPredictor.from_checkpoint(path)`` get
the same settings. Options: ``default`` (the class's own defaults, the best measured) and
``paper`` (``PredictorConfig.paper()``, the paper's post-processing):

    python predict.py ... predictor=paper predictor.nms=true
    python evaluate.py predictor@grasp_planner.predictor=paper

Every ``PredictorConfig`` field is in the node (so ``predictor.FIELD=VALUE`` needs no ``+``)
except ``preprocess``, which comes from the training run; ``category_threshold: null`` means
the checkpoint's (else 0.5). Importing this module registers the group; the entry points and
``pipelines.predict`` / ``pipelines.evaluate`` import it before composing.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from hydra.core.config_store import ConfigStore

from graspnet2.inference.predictor_config import PREDICTOR_PRESETS, PredictorConfig

GROUP = "predictor"


def predictor_node(preset: str) -> dict[str, Any]:
    """The group option ``preset``: ``{preset, <every PredictorConfig field but preprocess>}``."""
    config = PredictorConfig.preset(preset)
    values = dataclasses.asdict(config)
    values.pop("preprocess")
    if preset == "default":
        values["category_threshold"] = None  # the checkpoint's, else 0.5
    return {"preset": preset, **values}


def register() -> None:
    """Store every preset in Hydra's ConfigStore (idempotent)."""
    store = ConfigStore.instance()
    for preset in PREDICTOR_PRESETS:
        store.store(group=GROUP, name=preset, node=predictor_node(preset))


register()
