"""The default label check is the one the agreement study chose (docs/evaluation.md), and
``labelling=paper`` is the paper's check, one option away."""

from __future__ import annotations

import json
from pathlib import Path

from hydra import compose, initialize_config_dir

from graspnet2.eval.agreement import CHECK_VARIANTS
from graspnet2.eval.judges.analytic import GraspCheckConfig
from graspnet2.labelling.config import LabellingConfig
from graspnet2.pipelines.config import to_dataclass
from graspnet2.pipelines.paths import CONFIG_DIR

FIGURE = Path(__file__).parents[2] / "docs" / "figures" / "agreement_summary.json"


def _labelling(*overrides: str) -> LabellingConfig:
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("datagen", list(overrides))
    return to_dataclass(LabellingConfig, cfg.labelling, "labelling")


def _check(labelling: LabellingConfig) -> GraspCheckConfig:
    return GraspCheckConfig.from_labelling(labelling.to_dict())


def test_the_default_check_is_the_variant_of_the_committed_agreement_figure() -> None:
    figure = json.loads(FIGURE.read_text())
    assert {"kappa", "precision", "recall", "grasps"} <= set(figure)
    # the target, as measured and committed
    assert figure["kappa"] >= 0.6 and figure["precision"] >= 0.9 and figure["grasps"] >= 3000
    paper, default = _check(_labelling("labelling=paper")), _check(_labelling())
    assert CHECK_VARIANTS[figure["check"]](paper) == default
    assert default.contacts.pad_tolerance_m == 0.008 and default.quality.mu == 0.6
    assert not default.quality.require_antipodal


def test_labelling_paper_keeps_the_papers_check() -> None:
    paper = _labelling("labelling=paper")
    assert paper.quality.mu == 0.2 and paper.quality.require_antipodal
    assert paper.contacts.pad_tolerance_m == 0.0005
    assert paper.num_points == 300 and paper.d_min_m == 0.02
