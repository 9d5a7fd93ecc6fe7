"""scripts/rotation_study.py: the rules its figures rest on (validity, smoothing, the labels'
neighbour choice)."""

from __future__ import annotations

import pytest
import torch

from tests.apps import load_script


@pytest.fixture(scope="module")
def study():
    return load_script("rotation_study")


def test_the_middle_of_the_longest_circular_run_of_valid_bins(study) -> None:
    assert study.middle_of_longest_run(0b000000111000, 12) == 4  # bins 3-5
    assert study.middle_of_longest_run(0b100000000011, 12) == 0  # bins 11, 0, 1 wrap round
    assert study.middle_of_longest_run(0b000100000111, 12) == 1  # the longer of two runs
    every = 0b111111111111  # no run starts: any bin is right, and one is given
    assert (every >> study.middle_of_longest_run(every, 12)) & 1


def test_validity_reads_each_bin_in_the_label_frame(study) -> None:
    normal = torch.nn.functional.normalize(torch.tensor([[0.2, -0.3, -0.9]] * 3), dim=-1)
    bits = torch.tensor([1 << 4, 1 << 4, (1 << 4) | (1 << 5)])
    data = {"k": 12, "normal": normal, "label_normal": normal.clone(), "bits": bits}
    # the same normal predicted: a bin is valid exactly when its bit is set
    assert study.validity(data, torch.tensor([4, 5, 5])) == pytest.approx(2 / 3)
    # a predicted normal tilted past the bin's width moves the bin in the label frame
    tilted = torch.nn.functional.normalize(normal + torch.tensor([0.0, 0.0, 3.0]), dim=-1)
    assert study.validity({**data, "normal": tilted}, torch.tensor([4, 4, 4])) < 1.0


def test_smoothing_favours_a_bin_whose_neighbours_are_likely(study) -> None:
    logits = torch.tensor([[0.0, 2.1, 0.0, 0.0, 1.9, 1.8, 1.8, 0.0, 0.0, 0.0, 0.0, 0.0]])
    assert int(logits.argmax(-1)) == 1
    assert int(study.smoothed(logits, 0.5).argmax(-1)) == 5  # the middle of a wide run
    assert torch.equal(study.smoothed(logits, 0.0), logits)
