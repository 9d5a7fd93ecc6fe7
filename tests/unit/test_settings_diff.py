"""The resume refusals name the changed leaf keys and both values, not only the top-level key."""

from __future__ import annotations

import json

import pytest

from graspnet2.pipelines.config import ConfigError, check_resume_settings
from graspnet2.pipelines.settings_diff import MAX_LISTED, changed_leaves, describe_changes


def test_changed_leaves_walks_dicts_and_names_added_and_removed_keys() -> None:
    was = {"seed": 0, "generator": {"transfer": {"depth_m": 0.01}, "cameras": [1, 2]}}
    now = {"seed": 0, "generator": {"transfer": {"depth_m": 0.01, "fallback_rotations": True},
                                    "cameras": [1, 3]}}  # fmt: skip
    assert changed_leaves(was, now) == [
        ("generator.cameras", [1, 2], [1, 3]),  # a list is compared whole
        ("generator.transfer.fallback_rotations", "(absent)", True),
    ]
    assert changed_leaves(was, was) == []
    assert changed_leaves({"a": 1}, {}) == [("a", 1, "(absent)")]
    assert changed_leaves(1, 2) == [("(root)", 1, 2)]


def test_describe_changes_shows_values_and_caps_the_list() -> None:
    text = describe_changes({"g": {"k": None}}, {"g": {"k": True, "new": "x"}})
    assert text == "g.k: None -> True; g.new: (absent) -> 'x'"
    many = describe_changes({}, {f"k{i:02d}": i for i in range(MAX_LISTED + 3)})
    assert many.count("(absent) ->") == MAX_LISTED and many.endswith("; and 3 more")


def test_resume_refusal_names_the_leaf_key(tmp_path) -> None:
    record = tmp_path / "out" / "_settings.json"
    record.parent.mkdir()
    record.write_text(json.dumps({"seed": 0, "labelling": {"num_points": 40, "mu": 0.5}}))
    new = {"seed": 0, "labelling": {"num_points": 30, "mu": 0.5}}
    with pytest.raises(ConfigError) as error:
        check_resume_settings(record, new, overwrite=False)
    assert "changed: ['labelling']; labelling.num_points: 40 -> 30)" in str(error.value)
