"""Quality scores: reference pinch, score range and normalisation, score modes, config checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import graspnet2.quality.scores as scores_module
from graspnet2.quality import (
    GraspQualityConfig,
    GraspQualityError,
    ferrari_canny,
    ferrari_canny_no_torsion,
    force_closure,
    reference_quality,
    score_grasps,
    score_grasps_lazily,
)
from graspnet2.quality.scores import pinch_contacts

TS = 1.0 / 0.035
WIDTH = 0.04


def _grasps(rng: np.random.Generator, num: int = 40, max_tilt_deg: float = 16.0):
    """Box-face pinches with offsets and tilts: some in force closure, some not."""
    offset = rng.uniform(-0.015, 0.015, size=(num, 2))
    tilt = rng.uniform(0, np.radians(max_tilt_deg), size=num)
    points = np.zeros((num, 2, 3))
    points[:, 0, 0], points[:, 1, 0] = 0.02, -0.02
    points[:, :, 1:] = offset[:, None]
    points[:, 1, 1] += 0.04 * np.tan(tilt)  # tilted line, contacts still on the x faces
    normals = np.zeros((num, 2, 3))
    normals[:, 0, 0], normals[:, 1, 0] = 1.0, -1.0
    return points, normals


@pytest.mark.parametrize("mode", ["raw", "no_torsion"])
def test_reference_quality_does_not_depend_on_axis_or_position(mode):
    config = GraspQualityConfig(score_mode=mode)
    center = np.array([0.1, -0.2, 0.3])
    q_ref = reference_quality(center, TS, WIDTH, config)
    assert q_ref > 0
    fn = ferrari_canny if mode == "raw" else ferrari_canny_no_torsion
    kw = {"soft_finger_radius": config.soft_finger_radius} if mode == "raw" else {}
    for axis in Rotation.random(8, random_state=0).apply([1.0, 0.0, 0.0]):
        points, normals = pinch_contacts(center, WIDTH, axis)
        q = fn(points, normals, center, config.mu, config.num_cone_edges, TS, **kw)[0]
        assert q == pytest.approx(q_ref, rel=1e-9)
    assert reference_quality(np.zeros(3), TS, WIDTH, config) == pytest.approx(q_ref, rel=1e-9)


def test_reference_quality_grows_with_width_for_no_torsion_only():
    nt = GraspQualityConfig()
    raw = GraspQualityConfig(score_mode="raw")
    c = np.zeros(3)
    assert reference_quality(c, TS, 0.06, nt) > 1.2 * reference_quality(c, TS, 0.03, nt)
    assert reference_quality(c, TS, 0.06, raw) == pytest.approx(
        reference_quality(c, TS, 0.03, raw), rel=1e-3
    )


@pytest.mark.parametrize("mode", ["raw", "no_torsion"])
def test_scores_are_labels_in_unit_interval(mode):
    config = GraspQualityConfig(score_mode=mode)
    points, normals = _grasps(np.random.default_rng(0))
    center = np.zeros(3)
    q_ref = reference_quality(center, TS, WIDTH, config)
    out = score_grasps(points, normals, center, TS, config, q_ref=q_ref)
    assert all(a.shape == (len(points),) for a in dataclasses.astuple(out))
    assert np.all((out.score >= 0) & (out.score <= 1))
    np.testing.assert_array_equal(out.q_b, (out.q_fc > 0).astype(float))
    np.testing.assert_array_equal(out.q_c, out.q_b * out.q_fc)
    assert np.all(out.score[out.q_b == 0] == 0)
    assert 0 < out.q_b.mean() < 1
    # The reference pinch itself scores 1.
    pinch = pinch_contacts(center, WIDTH, [1.0, 0.0, 0.0])
    assert score_grasps(*pinch, center, TS, config, q_ref=q_ref).score[0] == pytest.approx(1.0)


def test_normalize_requires_a_positive_q_ref():
    points, normals = _grasps(np.random.default_rng(1), 3)
    config = GraspQualityConfig()
    with pytest.raises(GraspQualityError, match="q_ref"):
        score_grasps(points, normals, np.zeros(3), TS, config)
    with pytest.raises(ValueError, match="q_ref"):
        score_grasps(points, normals, np.zeros(3), TS, config, q_ref=0.0)
    unnormalised = GraspQualityConfig(normalize=False)
    out = score_grasps(points, normals, np.zeros(3), TS, unnormalised)
    expected = out.q_b * ferrari_canny_no_torsion(points, normals, np.zeros(3), 0.2, 8, TS)
    np.testing.assert_allclose(out.score, expected)


def test_raw_and_no_torsion_modes_share_q_fc_but_not_score():
    points, normals = _grasps(np.random.default_rng(2))
    center = np.zeros(3)
    out = {}
    for mode in ("raw", "no_torsion"):
        config = GraspQualityConfig(score_mode=mode)
        out[mode] = score_grasps(
            points, normals, center, TS, config, q_ref=reference_quality(center, TS, WIDTH, config)
        )
    np.testing.assert_array_equal(out["raw"].q_fc, out["no_torsion"].q_fc)
    np.testing.assert_array_equal(out["raw"].q_b, out["no_torsion"].q_b)
    closed = out["raw"].q_b == 1
    # raw: nearly flat (torsion-bounded); no_torsion: spreads with the tilt.
    assert np.ptp(out["no_torsion"].score[closed]) > 3 * np.ptp(out["raw"].score[closed])


def test_mode_value_is_computed_only_for_force_closure(monkeypatch):
    calls = []
    real = scores_module.ferrari_canny_no_torsion

    def spy(points, *args, **kwargs):
        calls.append(len(points))
        return real(points, *args, **kwargs)

    monkeypatch.setattr(scores_module, "ferrari_canny_no_torsion", spy)
    points, normals = _grasps(np.random.default_rng(3))
    out = score_grasps(points, normals, np.zeros(3), TS, GraspQualityConfig(normalize=False))
    assert calls == [int(out.q_b.sum())]


def test_config_validation_and_immutability():
    with pytest.raises(GraspQualityError, match="mu"):
        GraspQualityConfig(mu=0.0)
    with pytest.raises(ValueError, match="num_cone_edges"):
        GraspQualityConfig(num_cone_edges=2)
    with pytest.raises(ValueError, match="score_mode"):
        GraspQualityConfig(score_mode="soft")
    with pytest.raises(ValueError, match="soft_finger_radius"):
        GraspQualityConfig(soft_finger_radius=-1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        GraspQualityConfig().mu = 0.3  # type: ignore[misc]
    with pytest.raises(ValueError, match="width"):
        reference_quality(np.zeros(3), TS, 0.0, GraspQualityConfig())


def test_non_antipodal_soft_closure_is_not_labelled_graspable() -> None:
    """Dex-Net's free soft-finger torsion puts this twisted grasp (each normal 14 degrees off
    the contact line, in different planes; arctan(0.2) = 11.3 degrees) in force closure with a
    tiny Q_fc. With require_antipodal (the default) Q_b is 0; without it, eq. 1 alone says 1."""
    tilt = np.radians(14.0)
    points = np.array([[[0.0, 0.0, 0.0], [0.04, 0.0, 0.0]]])
    normals = np.array([[[-np.cos(tilt), np.sin(tilt), 0.0], [np.cos(tilt), 0.0, np.sin(tilt)]]])
    center, torque_scale = np.array([0.02, 0.0, 0.0]), 20.0
    strict = score_grasps(
        points, normals, center, torque_scale, GraspQualityConfig(normalize=False)
    )
    literal = score_grasps(
        points,
        normals,
        center,
        torque_scale,
        GraspQualityConfig(normalize=False, require_antipodal=False),
    )
    assert strict.q_fc[0] > 0 and literal.q_fc[0] == strict.q_fc[0]
    assert strict.q_b[0] == 0.0 and strict.q_c[0] == 0.0 and strict.score[0] == 0.0
    assert literal.q_b[0] == 1.0 and literal.q_c[0] == literal.q_fc[0]


@pytest.mark.parametrize("radius", [0.005, 0.0])
@pytest.mark.parametrize("require_antipodal", [True, False])
def test_lazy_scoring_equals_score_grasps_with_fewer_soft_hulls(
    require_antipodal, radius, monkeypatch
):
    """Radius 0 makes every Q_fc 0 where the hard contacts close: the gate must hold there."""
    points, normals = _grasps(np.random.default_rng(5), num=80)
    config = GraspQualityConfig(require_antipodal=require_antipodal, soft_finger_radius=radius)
    q_ref = reference_quality(np.zeros(3), TS, WIDTH, config)
    eager = score_grasps(points, normals, np.zeros(3), TS, config, q_ref)
    calls = []
    real = scores_module.ferrari_canny
    monkeypatch.setattr(
        scores_module, "ferrari_canny", lambda p, *a: calls.append(len(p)) or real(p, *a)
    )
    lazy = score_grasps_lazily(points, normals, np.zeros(3), TS, config, q_ref)
    assert 0 < eager.q_b.sum() < 80 if radius > 0 else eager.q_b.sum() == 0
    for name in ("q_b", "q_c", "score"):
        assert np.array_equal(getattr(lazy, name), getattr(eager, name)), name
    known = np.isfinite(lazy.q_fc)
    assert np.array_equal(lazy.q_fc[known], eager.q_fc[known])
    if require_antipodal:  # soft hulls only where the hard contacts close
        assert sum(calls) == known.sum() < 80
    else:  # the score needs Q_fc of every grasp: score_grasps itself
        assert known.all()


@pytest.mark.parametrize("mu", [0.2, 0.6])
@pytest.mark.parametrize("require_antipodal", [True, False])
def test_force_closure_is_q_b_without_the_hulls_the_verdict_does_not_need(
    require_antipodal, mu, monkeypatch
):
    """The rotation sets of label transfer keep a grasp by this verdict alone."""
    # tilts on both sides of the friction cone's half-angle (11 and 31 degrees)
    points, normals = _grasps(np.random.default_rng(11), num=80, max_tilt_deg=55.0 * mu + 5.0)
    config = GraspQualityConfig(require_antipodal=require_antipodal, mu=mu)
    q_ref = reference_quality(np.zeros(3), TS, WIDTH, config)
    eager = score_grasps(points, normals, np.zeros(3), TS, config, q_ref)
    hard_calls = []
    real = scores_module.ferrari_canny_no_torsion
    monkeypatch.setattr(
        scores_module,
        "ferrari_canny_no_torsion",
        lambda p, *a: hard_calls.append(len(p)) or real(p, *a),
    )
    verdict = force_closure(points, normals, np.zeros(3), TS, config)
    assert verdict.dtype == bool and 0 < verdict.sum() < 80
    assert np.array_equal(verdict, eager.q_b > 0)
    # the hard-contact hull only gates the verdict with require_antipodal; otherwise only the
    # score reads it
    assert (sum(hard_calls) == 80) if require_antipodal else not hard_calls
