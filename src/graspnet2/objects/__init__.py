"""Object meshes for grasp planning and simulation: loading, repair, validation and object sets."""

from graspnet2.objects.errors import InvalidMeshError, ObjectSetError
from graspnet2.objects.mesh import (
    MAX_LONGEST_SIDE_M,
    MIN_LONGEST_SIDE_M,
    ObjectMesh,
    convex_pieces,
    fraction_wider_than_opening,
    prepare_mesh,
    repair_mesh,
    validate_mesh,
    weld_convex_pieces,
    wider_than_opening,
)
from graspnet2.objects.sets import (
    MeshFolderConfig,
    MeshFolderObjectSet,
    ObjectSet,
    ObjectSetConfig,
    RandomUrdfsConfig,
    RandomUrdfsObjectSet,
    load_valid_objects,
    object_set_from_record,
)
from graspnet2.objects.size_fit import SizeFitConfig, fit_to_gripper

__all__ = [
    "MAX_LONGEST_SIDE_M",
    "MIN_LONGEST_SIDE_M",
    "InvalidMeshError",
    "MeshFolderConfig",
    "MeshFolderObjectSet",
    "ObjectMesh",
    "ObjectSet",
    "ObjectSetConfig",
    "ObjectSetError",
    "RandomUrdfsConfig",
    "RandomUrdfsObjectSet",
    "SizeFitConfig",
    "convex_pieces",
    "fit_to_gripper",
    "fraction_wider_than_opening",
    "load_valid_objects",
    "object_set_from_record",
    "prepare_mesh",
    "repair_mesh",
    "validate_mesh",
    "weld_convex_pieces",
    "wider_than_opening",
]
