"""Configs built in Python are type-checked like the CLI's: the field is named, a string is
never taken for a bool or a number (issue: every bad input named)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graspnet2.data.transforms import PreprocessConfig
from graspnet2.exceptions import Graspnet2Error
from graspnet2.geometry.approach import ApproachConfig
from graspnet2.inference import GraspPredictor
from graspnet2.inference.depth_input import DepthInputConfig
from graspnet2.inference.errors import InferenceConfigError
from graspnet2.inference.predictor_config import PredictorConfig
from graspnet2.inference.rotation import RotationRefineConfig
from graspnet2.inference.workspace import WorkspaceConfig
from graspnet2.typecheck import check_field_types, value_matches

CKPT = Path(__file__).parents[2] / "models" / "graspnet2_cpu.ckpt"


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: PredictorConfig(nms="yes"), "PredictorConfig.nms"),
        (lambda: PredictorConfig(nms="false"), "PredictorConfig.nms"),
        (lambda: PredictorConfig(max_candidates="abc"), "PredictorConfig.max_candidates"),
        (lambda: PredictorConfig(category_threshold="0.5"), "PredictorConfig.category_threshold"),
        (lambda: PredictorConfig(device=0), "PredictorConfig.device"),
        (lambda: WorkspaceConfig(min_object_points=2.5), "WorkspaceConfig.min_object_points"),
        (lambda: RotationRefineConfig(window_deg="30"), "RotationRefineConfig.window_deg"),
        (lambda: ApproachConfig(d_max_m=[0.04]), "ApproachConfig.d_max_m"),
        (lambda: DepthInputConfig(depth_scale_m="0.001"), "DepthInputConfig.depth_scale_m"),
    ],
)
def test_a_wrong_type_names_the_field(build, field) -> None:
    with pytest.raises(Graspnet2Error, match=field.replace(".", r"\.")):
        build()


def test_preprocess_types_are_checked() -> None:
    with pytest.raises(Graspnet2Error, match="num_points"):
        PreprocessConfig(num_points="8192")


def test_numbers_of_any_numeric_type_are_numbers() -> None:
    config = PredictorConfig(max_candidates=np.int64(64), category_threshold=np.float32(0.25))
    assert config.max_candidates == 64
    assert value_matches(np.int32(3), int) and value_matches(np.float64(0.5), float)
    assert not value_matches(True, int) and not value_matches(np.bool_(True), float)
    assert value_matches(None, int | None) and not value_matches(None, int)


def test_from_checkpoint_refuses_a_string_flag() -> None:
    if not CKPT.is_file():
        pytest.skip("no shipped checkpoint")
    with pytest.raises(InferenceConfigError, match=r"PredictorConfig\.nms='yes'"):
        GraspPredictor.from_checkpoint(CKPT, nms="yes")


def test_check_field_types_on_any_dataclass() -> None:
    from dataclasses import dataclass

    class Bad(Exception):
        pass

    @dataclass
    class Probe:
        count: int = 1
        name: str = "a"
        scale: float | None = None

    check_field_types(Probe(2, "b", 0.5), Bad)
    with pytest.raises(Bad, match=r"Probe\.count='2': expected an integer, got str"):
        check_field_types(Probe("2"), Bad)  # type: ignore[arg-type]


def test_the_predictor_takes_only_its_own_config_types() -> None:
    from tests.unit.test_inference import StandInNet

    with pytest.raises(InferenceConfigError, match="config must be a PredictorConfig, got dict"):
        GraspPredictor(StandInNet(), {"nms": True})  # type: ignore[arg-type]
    with pytest.raises(InferenceConfigError, match="gripper must be a GripperSpec, got str"):
        GraspPredictor(StandInNet(), gripper="paper")  # type: ignore[arg-type]
