"""Label generation's own grasps, as sources of the agreement study (docs/evaluation.md).

The agreement of a label check with execution matters most on the grasps label generation
makes, so the study judges two privileged sources beside the planners:

* ``label_positives``: the view's label grasps (``SceneSample.grasps``: the candidates that
  passed the dataset's label check and the scene collision check), a random subset;
* ``label_candidates``: label generation's candidates before any check, drawn the way single
  object planning makes them (:func:`graspnet2.labelling.single_object.plan_object`): a
  surface point with its outward normal, one of the N_r rotations about it, at the deepest
  collision-free approach distance of that rotation when it is deeper than D_min. Most are
  negatives of every check; they are the population the check sorts.

Both read the true scene (object meshes and poses), like the label oracle.
"""

from __future__ import annotations

import numpy as np
import trimesh

from graspnet2.data.schema import SceneSample
from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.single_object import sweep_samples
from graspnet2.labelling.sweep import ApproachSweep, SweepConfig, opening_vectors
from graspnet2.objects import ObjectMesh
from graspnet2.validation import checked, frozen_config

#: the names of the two sources in study records
POSITIVES = "label_positives"
CANDIDATES = "label_candidates"
_FIELDS = ("points", "approach", "opening", "depth")


@frozen_config(ValueError, prefix="LabelCandidateConfig.")
class LabelCandidateConfig:
    """How many label grasps a view contributes.

    Attributes:
        positives_per_view: label grasps drawn per view (all when fewer).
        candidates_per_view: unchecked candidates drawn per view.
        points_per_object: surface points swept per object to draw candidates from.
        num_rotations: N_r of label generation's sweep.
        d_min_m: D_min: shallower rotations are no candidate.
        sweep: the collision sweep's resolution (the labelling's ``sweep``).
    """

    positives_per_view: int = checked(10, ge=0)
    candidates_per_view: int = checked(10, ge=0)
    points_per_object: int = checked(30, ge=1)
    num_rotations: int = checked(36, ge=1)
    d_min_m: float = 0.010
    sweep: SweepConfig = SweepConfig()

    @classmethod
    def from_labelling(cls, labelling: dict, **changes: int) -> LabelCandidateConfig:
        """The sweep settings of a grasp database's ``meta["labelling"]``."""
        return cls(
            num_rotations=int(labelling["num_rotations"]),
            d_min_m=float(labelling["d_min_m"]),
            sweep=SweepConfig(**labelling.get("sweep", {})),
            **changes,
        )


def object_candidates(
    obj: ObjectMesh,
    gripper: GripperSpec,
    config: LabelCandidateConfig,
    rng: np.random.Generator,
) -> GraspBatch:
    """One candidate per swept surface point that has a rotation deeper than D_min (object
    frame): a random such rotation at its deepest collision-free depth.
    """
    mesh: trimesh.Trimesh = obj.mesh
    points, faces = trimesh.sample.sample_surface(
        mesh, config.points_per_object, seed=int(rng.integers(2**31))
    )
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(mesh.face_normals[faces], dtype=np.float64)
    dense = sweep_samples(mesh, config.sweep, rng)
    sweep = ApproachSweep(gripper, config.num_rotations, config.sweep)
    keep, opening, depth = [], [], []
    for i in range(len(points)):
        d = sweep.deepest(dense, points[i], normals[i])
        valid = np.flatnonzero(d > config.d_min_m)
        if not len(valid):
            continue
        k = int(rng.choice(valid))
        keep.append(i)
        opening.append(opening_vectors(normals[i], sweep.angles[k : k + 1])[0])
        depth.append(d[k])
    if not keep:
        return GraspBatch.create(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), 0.0)
    return GraspBatch.create(points[keep], normals[keep], np.asarray(opening), np.asarray(depth))


def _as_set(batch: GraspBatch, gripper: GripperSpec) -> GraspSet:
    # no confidence: every grasp of a source is studied, in the order drawn
    K = len(batch)
    return GraspSet.create(
        batch.points,
        batch.approach,
        batch.opening,
        batch.depth,
        gripper.max_opening_m,
        np.zeros(K),
        np.full(K, 0.5),
    )


def label_sources(
    sample: SceneSample,
    objects: list[ObjectMesh],
    T_world_obj: np.ndarray,
    gripper: GripperSpec,
    config: LabelCandidateConfig,
    rng: np.random.Generator,
) -> dict[str, GraspSet]:
    """The view's label positives and unchecked label candidates (world frame).

    Args:
        sample: the view (its ``grasps`` are the label positives).
        objects: its object models, in ``sample.object_names`` order.
        T_world_obj: (M, 4, 4) the poses the candidates are placed at (the settled scene).
        gripper: the labels' gripper.
        config: how many of each.
        rng: the only source of randomness.
    """
    g = sample.grasps
    take = rng.permutation(len(g["points"]))[: config.positives_per_view]
    positives = GraspBatch.create(
        g["points"][take], g["approach"][take], g["opening"][take], g["depth"][take]
    )
    drawn = [
        object_candidates(obj, gripper, config, rng).transformed(T_world_obj[i])
        for i, obj in enumerate(objects)
    ]
    pool = GraspBatch(*(np.concatenate([getattr(b, f) for b in drawn]) for f in _FIELDS))
    pick = rng.permutation(len(pool))[: config.candidates_per_view]
    return {POSITIVES: _as_set(positives, gripper), CANDIDATES: _as_set(pool[pick], gripper)}
