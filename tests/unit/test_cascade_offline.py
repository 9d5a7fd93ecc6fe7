"""scripts/cascade_offline.py: the first 5 of a proposals cache in the network's, the oracle's
and a classifier's order."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import torch
from torch import nn

from tests.apps import load_script


class _PrefersHigh(nn.Module):
    """Logits from the mean height of a grasp's points: the classifier's order of its own."""

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return 50.0 * points[..., 2].mean(dim=1)


def _cache(path) -> None:
    # two views of 6 proposals (cached in the network's order); the positives are the last 3 of
    # view 0 and the first of view 1, and the points rise with the index within each view
    view = np.repeat([0, 1], 6).astype(np.int32)
    label = np.array([0, 0, 0, 1, 1, 1, 1, 0, 0, 0, 0, 0], np.float32)
    within = np.tile(np.arange(6), 2).astype(np.float32)
    points = np.zeros((12, 8, 3), np.float16)
    points[..., 2] = within[:, None] / 10
    np.savez(
        path,
        view=view,
        label=label,
        source=np.zeros(12, np.int8),
        rank_key=np.linspace(1.0, 0.5, 12).astype(np.float32),
        points=points,
    )


def test_orders_of_the_network_the_oracle_and_a_classifier(tmp_path, monkeypatch, capsys) -> None:
    script = load_script("cascade_offline")
    cache = tmp_path / "test.npz"
    _cache(cache)
    monkeypatch.setattr(script, "load_baseline", lambda path, kind: (_PrefersHigh(), {}))
    out = tmp_path / "result.json"
    argv = ["cascade_offline.py", str(cache), "--k", "3", "--classifier", "c=x.ckpt", "--out"]
    monkeypatch.setattr(sys, "argv", [*argv, str(out)])
    script.main()
    result = json.loads(out.read_text())
    assert result["views"] == 2 and result["grasps"] == 12
    # first 3 in cached order: view 0 none of 3, view 1 one of 3
    assert np.isclose(result["network"], (0 + 1 / 3) / 2)
    # the oracle puts every view's positives first: view 0 3 of 3, view 1 its only one
    assert np.isclose(result["oracle"], (1 + 1 / 3) / 2)
    # the classifier alone takes the highest grasps, the last 3 of each view
    assert np.isclose(result["cascade"]["c"]["classifier_only"], (1 + 0) / 2)
    assert np.isclose(result["cascade"]["c"]["w0"], result["network"])  # weight 0: key order


def test_a_cache_without_the_networks_key_is_refused(tmp_path, monkeypatch) -> None:
    script = load_script("cascade_offline")
    cache = tmp_path / "sampled.npz"
    np.savez(cache, view=np.zeros(2), label=np.zeros(2), source=np.zeros(2))
    monkeypatch.setattr(sys, "argv", ["cascade_offline.py", str(cache)])
    with pytest.raises(SystemExit, match="rank_key"):
        script.main()


def test_a_classifier_trained_on_other_features_is_refused(tmp_path, monkeypatch) -> None:
    script = load_script("cascade_offline")
    cache = tmp_path / "grown.npz"
    _cache(cache)
    with np.load(cache) as data:
        arrays = dict(data)
    arrays["features"] = np.array(json.dumps({"num_points": 8, "context_m": 0.02}))
    np.savez(cache, **arrays)
    # a classifier of the closing region alone (its spec from before context_m: the default 0)
    spec = {"features": {"num_points": 8}}
    monkeypatch.setattr(script, "load_baseline", lambda path, kind: (_PrefersHigh(), spec))
    monkeypatch.setattr(sys, "argv", ["cascade_offline.py", str(cache), "--classifier", "c=x"])
    with pytest.raises(SystemExit, match="context_m"):
        script.main()
    spec["features"]["context_m"] = 0.02  # the same features: read
    script.main()
