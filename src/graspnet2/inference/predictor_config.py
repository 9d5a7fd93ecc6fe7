"""The predictor's settings: PredictorConfig, its presets (default, paper) and their checks."""

from __future__ import annotations

import dataclasses
from dataclasses import field
from typing import Any

from graspnet2.data.transforms import PreprocessConfig
from graspnet2.geometry.approach import (
    ApproachConfig,
)
from graspnet2.inference.crop_edges import CropEdgeConfig
from graspnet2.inference.errors import InferenceConfigError
from graspnet2.inference.rotation import RotationRefineConfig
from graspnet2.inference.workspace import WorkspaceConfig
from graspnet2.validation import checked, frozen_config, spec

#: The category threshold of the paper's evaluation (VI.A), where precision reached 99 %.
PAPER_CATEGORY_THRESHOLD = 0.573

#: What ``PredictorConfig.rank_by`` may order grasps by (``inference/postprocess.ranking_key``).
RANKINGS = ("score", "category_prob", "product", "confidence")


@frozen_config(InferenceConfigError, prefix="PredictorConfig.", types=True)
class PredictorConfig:
    """How :class:`.predictor.GraspPredictor` turns network outputs into grasps (metres, degrees).

    Attributes:
        preprocess: the training preprocessing (paper V; its jitter is never applied here).
            ``from_checkpoint`` takes it from the training run when recorded.
        category_threshold: keep points whose P_category exceeds this (0.5 until evaluation
            calibrates it; the paper used :data:`PAPER_CATEGORY_THRESHOLD`).
        approach: eq. 4 (d_max = 40 mm) and the footprint tests; by default the fingers stop
            3 mm before the first touch (``clearance_m``).
        max_candidates: eq. 4 and the later steps run on at most this many above-threshold
            points, the highest-scoring first (None: all of them).
        geometry_max_points: eq. 4, collisions and the width use the input cloud, a seeded
            random subset of this many points when it is larger (None: all points).
        min_depth_m: drop grasps whose approach distance d is below this (e.g. 0.02, the D_min
            that made a rotation valid in data generation, IV.A; 0 drops the blocked ones);
            None keeps all, as the paper's inference does.
        collision_check: drop grasps whose open gripper, at the predicted pose, has cloud
            points strictly inside one of its boxes.
        collision_margin_m: inflate the boxes by this much for that test.
        nms: suppress near-duplicates (after the collision filter), keeping the best score.
        nms_distance_m: duplicates have grasp points closer than this.
        nms_angle_deg: and approach vectors, and opening vectors up to sign, closer than this.
        max_grasps: return at most this many grasps (None: all).
        rank_by: what orders the grasps, best first (and which of a group of duplicates NMS
            keeps): ``"score"`` (the predicted quality, as the paper ranks), ``"category_prob"``,
            ``"product"`` (score x category_prob) or ``"confidence"`` (category_prob x the
            rotation bins' probability that r is valid; = category_prob for a regressed r).
        symmetry_passes: the network runs on this many turned or mirrored copies of each
            window (``nn/symmetries.py``: identity, half turn, quarter turns, then the
            same mirrored) and its outputs, mapped back, are averaged (1: one pass).
        rotation_alternatives: each point's this many most probable rotation bins are built
            into grasps, most probable first, and the point keeps the first that passes the
            depth, collision and ground filters (``inference/alternatives.py``; 1: the head's bin
            alone; no effect on a regressed r).
        rank_height_weight_per_m: added to that key per metre of the grasp point's height
            above the ground: the top of a pile first (0: the key alone).
        demote_unseen_below: grasps with a fingertip over space the camera never saw (no
            cloud point below it within ``unseen_below_radius_m``: ``inference/support.py``)
            come after all the others, in their own order.
        unseen_below_radius_m: that radius in the ground plane.
        seed: seeds the resampling and the geometry subset.
        device: torch device of the network.
        min_points: a cloud of fewer points is refused: too few to be a scene (a ground and
            something on it); a depth image of a table gives tens of thousands.
        min_extent_m: a cloud whose xy extent is below this is refused: smaller than any
            grasp's footprint, it cannot show an object on a ground.
        ground_tolerance_m: no returned grasp has a gripper box corner more than this below
            the ground plane (a cloud without ground points cannot stop fingers there).
        max_extent_m: a cloud larger than this along some axis looks like millimetres.
        max_median_abs_z_m: a cloud whose median |z| exceeds this looks like millimetres.
        max_median_height_m: a cloud whose median z exceeds this is not in the scene frame
            (e.g. camera-frame depths); None disables the check.
        workspace_radius_m: a centroid farther than this from the origin is not in the scene
            frame.
        geometry_method: ``"kdtree"`` or ``"dense"`` (the all-pairs reference).
        refine_normals: replace each predicted approach vector n by the cloud's local plane
            normal (PCA within ``normal_radius_m``) when that fit is flat and within
            ``normal_max_angle_deg`` of the prediction (``inference/normals.py``; a departure
            from the paper, which uses the regressed n: set False for it).
        normal_radius_m: neighbourhood radius of that fit.
        normal_max_angle_deg: larger disagreements keep the network's n.
        refine_rotation: rotate each r about n to the rotation, within a window around the
            network's, whose closing region in the observed cloud scores best (fingers that
            descend beside the object, pads on surfaces facing them; ``inference/rotation.py``).
            Off by default: with the shipped model it cuts the opening-vector error from 24 to
            14 deg but did not raise clutter-removal success (docs/inference.md).
        rotation: that local search (window, step, score weights).
        workspace: how a cloud is read as ground, objects and network windows of the training
            size (``inference/workspace.py``); a cloud that fits one window is fed whole.
        crop_edges: continue the surfaces cut by the cloud's crop edges past them for eq. 4,
            the collisions and the width (``inference/crop_edges.py``), so that no finger is
            sent down into the unseen part of an object the crop cut.
        below_threshold_fallback: when no grasp passes ``category_threshold`` but objects
            stand on the ground, return the best grasps below it (ranked by score, at most
            ``max_candidates`` points standing on objects), marked ``below_threshold`` on the
            result; False returns the empty set (its ``note`` says why).
    """

    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig, metadata=spec())
    category_threshold: float = checked(0.5, ge=0, lt=1)
    # eq. 4 stops the fingers exactly at the first observed point: a graze that the analytic
    # check (and a real sensor's noise) counts as a collision. Stopping 3 mm short lifts the
    # positives of label (p, n, r) with eq.-4 depth from 41-44 % to 74-76 % on the YCB and
    # random_urdfs test views (docs/evaluation.md); clearance_m=0 restores eq. 4 as written.
    approach: ApproachConfig = field(
        default_factory=lambda: ApproachConfig(clearance_m=0.003), metadata=spec()
    )
    max_candidates: int | None = checked(1024, ge=1)
    geometry_max_points: int | None = checked(16384, ge=1)
    # the defaults are the best measured post-processing (docs/inference.md, "Defaults"): a
    # grasp whose fingers cannot descend 10 mm holds nothing (D_min of IV.A is 20 mm), blocked
    # and colliding grasps fail, duplicates crowd the list. paper() is the paper's.
    min_depth_m: float | None = checked(0.01)
    collision_check: bool = True
    collision_margin_m: float = checked(0.0, ge=0, unit="m")
    nms: bool = True
    nms_distance_m: float = checked(0.01, ge=0, unit="m")
    nms_angle_deg: float = checked(30.0, ge=0, le=180)
    max_grasps: int | None = checked(None, ge=1)
    # P_category x the chosen bin's probability: over 60 rounds per set it beat "score" with
    # the shipped model (novel success 85.0 against 81.8 %), and on the 1,125 test views its 5
    # best grasps are right 0.741 of the time against 0.660 (docs/model_card.md)
    rank_by: str = checked("confidence", choices=RANKINGS)
    # the half turn: on the 1,125 test views rotation validity 0.775 -> 0.782 and the release
    # planner's first 5 under the check 0.854 -> 0.864, clutter level (docs/model_card.md,
    # "Symmetry averaging"). Four (0.794 / 0.866) cost two more passes a window, which takes
    # a two-window 0.4 m cloud past the 0.5 s call budget on one core
    symmetry_passes: int = checked(2, ge=1, le=8)
    rotation_alternatives: int = checked(1, ge=1, le=12)
    rank_height_weight_per_m: float = checked(0.0, ge=0)
    demote_unseen_below: bool = False
    unseen_below_radius_m: float = checked(0.01, gt=0, unit="m")
    seed: int = 0
    device: str = "cpu"
    min_points: int = checked(32, ge=1)
    min_extent_m: float = checked(0.02, ge=0, unit="m")
    ground_tolerance_m: float = checked(0.003, ge=0, unit="m")
    max_extent_m: float = checked(10.0, gt=0, finite=False, unit="m")
    max_median_abs_z_m: float = checked(5.0, gt=0, finite=False, unit="m")
    max_median_height_m: float | None = 0.5
    workspace_radius_m: float = checked(1.0, gt=0, finite=False, unit="m")
    geometry_method: str = checked("kdtree", choices=("kdtree", "dense"))
    refine_normals: bool = True
    normal_radius_m: float = checked(0.004, gt=0, lt=0.1, unit="m")
    normal_max_angle_deg: float = 60.0
    # measured: a better r (24 -> 14 deg) but no more clutter successes; an option for now
    refine_rotation: bool = False
    rotation: RotationRefineConfig = field(default_factory=RotationRefineConfig, metadata=spec())
    workspace: WorkspaceConfig = field(default_factory=WorkspaceConfig, metadata=spec())
    crop_edges: CropEdgeConfig = field(default_factory=CropEdgeConfig, metadata=spec())
    below_threshold_fallback: bool = True

    @classmethod
    def paper(cls, **changes: Any) -> PredictorConfig:
        """The paper's post-processing (V, VI.A): the regressed n and r, eq. 4 as written
        (no clearance), no depth, collision or duplicate filtering, P_category > 0.573, ranked
        by score.

        Args:
            **changes: fields to replace (e.g. ``preprocess``).
        """
        values: dict[str, Any] = {
            "category_threshold": PAPER_CATEGORY_THRESHOLD,
            "approach": ApproachConfig(),
            "min_depth_m": None,
            "rank_by": "score",  # "grasp with maximum Q_c is executed" (VI.B)
            "collision_check": False,
            "nms": False,
            "refine_normals": False,
            "refine_rotation": False,
            "symmetry_passes": 1,  # one forward pass
        }
        return cls(**{**values, **changes})

    @classmethod
    def preset(cls, name: str, **changes: Any) -> PredictorConfig:
        """A named preset (:data:`PREDICTOR_PRESETS`): ``"default"`` (the best measured
        settings, this class's own defaults) or ``"paper"`` (:meth:`paper`).

        Raises:
            InferenceConfigError: an unknown name or field.
        """
        if name not in PREDICTOR_PRESETS:
            raise InferenceConfigError(
                f"unknown predictor preset {name!r}; valid: {sorted(PREDICTOR_PRESETS)}"
            )
        valid = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(changes) - valid)
        if unknown:
            raise InferenceConfigError(
                f"unknown PredictorConfig field(s) {unknown}; valid: {sorted(valid)}"
            )
        return cls(**changes) if name == "default" else cls.paper(**changes)


#: The named presets of :meth:`PredictorConfig.preset` (the CLI's ``predictor=NAME``).
PREDICTOR_PRESETS = ("default", "paper")
