"""scripts/load_study.py: the static load factor of a grasp's contacts, against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from tests.apps import load_script


def _pads(offset_y_m: float = 0.0):
    # two antipodal contacts on a 40 mm wide object, closing along x, the first on pad 0
    points = np.array([[0.02, offset_y_m, 0.0], [-0.02, offset_y_m, 0.0]])
    normals_out = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    return points, normals_out


def test_antipodal_pads_hold_twice_mu_f_over_the_weight() -> None:
    script = load_script("load_study")
    points, normals = _pads()
    down = np.array([0.0, 0.0, -1.0])
    factor = script.load_factor(points, normals, np.zeros(3), 0.5, down, 10.0, 0.5)
    # friction 2 mu F = 10 N against 0.5 kg x 9.81: the cone's polygon touches the circle along z
    assert factor == pytest.approx(2 * 0.5 * 10.0 / (0.5 * 9.81), rel=1e-6)
    heavier = script.load_factor(points, normals, np.zeros(3), 1.0, down, 10.0, 0.5)
    assert heavier == pytest.approx(factor / 2, rel=1e-6)


def test_a_centre_of_mass_beside_the_contact_line_needs_torsion() -> None:
    script = load_script("load_study")
    points, normals = _pads(offset_y_m=0.03)  # the line passes 30 mm beside the centre
    down = np.array([0.0, 0.0, -1.0])
    args = (points, normals, np.zeros(3), 0.1, down, 10.0, 0.5)
    assert script.load_factor(*args, torsion_arm_m=0.0) == pytest.approx(0.0, abs=1e-9)
    # each pad's force F splits between lift (mu per newton) and torsion (mu a per newton), so
    # s m g / (2 mu) + s m g d / (2 mu a) = F: s = 2 mu F / (m g (1 + d / a))
    held = script.load_factor(*args, torsion_arm_m=0.004)
    assert held == pytest.approx(2 * 0.5 * 10.0 / (0.1 * 9.81 * (1 + 0.03 / 0.004)), rel=1e-6)


def test_agreement_counts() -> None:
    script = load_script("load_study")
    # (predicted, lifted): 3 true positives, 1 false positive, 2 false negatives, 4 true negatives
    rows = [(True, True)] * 3 + [(True, False)] + [(False, True)] * 2 + [(False, False)] * 4
    result = script.agreement(rows)
    assert result["passed"] == 4 and result["n"] == 10
    assert result["precision"] == 3 / 4 and result["recall"] == 3 / 5
    chance = (4 * 5 + 6 * 5) / 100
    assert result["kappa"] == pytest.approx((0.7 - chance) / (1 - chance))
