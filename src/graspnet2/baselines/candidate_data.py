"""The LightningDataModule that serves a baseline's cached candidates (built by
:mod:`.candidates`) to :mod:`.training`.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset, WeightedRandomSampler

from graspnet2.baselines.candidates import (
    INPUT_KEYS,
    CandidateDataConfig,
    load_candidates,
    roots_with_split,
)
from graspnet2.lit.errors import LitConfigError


class CandidateDataset(Dataset):
    """Candidates as dicts of tensors: the kind's input keys and ``label`` (float 0/1)."""

    def __init__(self, arrays: dict[str, np.ndarray], kind: str) -> None:
        self.kind = kind
        self.keys = INPUT_KEYS[kind]
        self.inputs = {
            k: torch.from_numpy(np.asarray(arrays[k], dtype=np.float32)) for k in self.keys
        }
        self.label = torch.from_numpy(np.asarray(arrays["label"], dtype=np.float32))

    def __len__(self) -> int:
        return int(self.label.shape[0])

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        return {**{k: v[i] for k, v in self.inputs.items()}, "label": self.label[i]}

    def __getitems__(self, idx: list[int]) -> dict[str, Tensor]:
        # a whole batch at once: the default collate's per-item stacking is the slow part
        t = torch.as_tensor(idx)
        return {**{k: v[t] for k, v in self.inputs.items()}, "label": self.label[t]}


def _identity(batch: Any) -> Any:
    return batch


class CandidateDataModule(L.LightningDataModule):
    """Train / val / test candidates of one baseline (see the module docstring)."""

    def __init__(self, config: CandidateDataConfig) -> None:
        super().__init__()
        if not isinstance(config, CandidateDataConfig):
            raise TypeError(f"config must be a CandidateDataConfig, got {type(config).__name__}")
        self.config = config
        self.data: dict[str, CandidateDataset] = {}
        self.gripper: dict[str, Any] | None = None

    def prepare_data(self) -> None:
        """Build and cache the candidates of each split with views (once, before workers read)."""
        for split, views in dataclasses.asdict(self.config.max_views).items():
            if split not in self.data and views > 0 and self._has_split(split):
                load_candidates(self.config, split)

    def _has_split(self, split: str) -> bool:
        return bool(roots_with_split(self.config, split))

    def setup(self, stage: str | None = None) -> None:
        """Load the cached candidates of each split with views not yet loaded, and the gripper."""
        for split, views in dataclasses.asdict(self.config.max_views).items():
            if split in self.data or views <= 0 or not self._has_split(split):
                continue
            arrays = load_candidates(self.config, split)
            self.gripper = json.loads(str(arrays["gripper"]))
            self.data[split] = CandidateDataset(arrays, self.config.kind)

    def spec(self) -> dict[str, Any]:
        """What a planner needs besides the network (stored in checkpoints)."""
        return {**self.config.spec(), "gripper": self.gripper}

    def _loader(self, split: str, train: bool) -> DataLoader:
        if split not in self.data:
            self.setup()
        if split not in self.data:
            raise LitConfigError(f"no {split} candidates (max_views.{split} = 0 or no such split)")
        ds = self.data[split]
        cfg = self.config
        generator = torch.Generator().manual_seed(cfg.seed)
        sampler = None
        if train and cfg.balance == "sampler":
            y = ds.label
            pos = float(y.sum())
            if 0 < pos < len(y):
                w = torch.where(y > 0.5, 0.5 / pos, 0.5 / (len(y) - pos)).double()
                sampler = WeightedRandomSampler(
                    w.tolist(), len(y), replacement=True, generator=generator
                )
        return DataLoader(
            ds,
            batch_size=cfg.batch_size,
            shuffle=train and sampler is None,
            sampler=sampler,
            num_workers=cfg.num_workers,
            collate_fn=_identity,
            generator=generator if sampler is None and train else None,
            drop_last=train and len(ds) > cfg.batch_size,
        )

    def train_dataloader(self) -> DataLoader:
        """Shuffled train batches, class-balanced by a weighted sampler when ``balance`` says so."""
        return self._loader("train", True)

    def val_dataloader(self) -> DataLoader:
        """Validation batches in their cached order."""
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        """Test batches in their cached order."""
        return self._loader("test", False)
