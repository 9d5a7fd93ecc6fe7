"""A device this torch does not have is named with the key to change, not a raw assertion
from torch or Lightning (issue: every bad input named)."""

from __future__ import annotations

import pytest
import torch

from graspnet2.devices import device_problem
from graspnet2.inference import GraspPredictor, InferenceConfigError, PredictorConfig
from graspnet2.pipelines.config import ConfigError, check_accelerator, check_device
from tests.unit.test_inference import StandInNet

no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")


@no_cuda
def test_cuda_in_the_python_api_says_this_torch_has_none() -> None:
    with pytest.raises(InferenceConfigError, match=r"device='cuda'.*has no CUDA.*device='cpu'"):
        GraspPredictor(StandInNet(), PredictorConfig(device="cuda"))


@no_cuda
@pytest.mark.parametrize("accelerator", ["gpu", "cuda", "GPU"])
def test_trainer_gpu_names_trainer_cpu(accelerator) -> None:
    with pytest.raises(ConfigError, match=r"has no CUDA.*use trainer=cpu"):
        check_accelerator({"accelerator": accelerator, "devices": 1})
    check_accelerator({"accelerator": "cpu"})
    check_accelerator({"accelerator": "auto"})
    check_accelerator(None)


@no_cuda
def test_the_cli_device_check_names_its_key() -> None:
    with pytest.raises(ConfigError, match=r"predictor\.device=cuda:1: .*predictor\.device=cpu"):
        check_device("cuda:1", "predictor.device")


def test_device_problems() -> None:
    assert device_problem("cpu") is None and device_problem(torch.device("cpu")) is None
    assert device_problem("tpu9").startswith("is not a torch device")
    if not torch.cuda.is_available():
        assert "no CUDA" in device_problem("cuda")
