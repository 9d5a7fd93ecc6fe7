"""Object sets from config: ``objects`` nodes (conf/objects/*.yaml, evaluate's
``clutter.known_objects`` entries) name their settings class with ``_target_``
(:class:`graspnet2.objects.RandomUrdfsConfig`, :class:`graspnet2.objects.MeshFolderConfig`); the
settings are frozen dataclasses, so they travel to worker processes, where
``settings.object_set()`` lists and loads the objects. A new object set is its settings class
(with ``object_set()``), the set class, and one YAML file.
"""

from __future__ import annotations

from typing import Any

from graspnet2.objects import ObjectSetConfig
from graspnet2.pipelines.config import ConfigError, instantiate_node, to_container
from graspnet2.pipelines.renamed_keys import check_kind_node


def object_settings(node: Any, where: str = "objects") -> ObjectSetConfig:
    """The settings of the object set of an ``objects`` node.

    Raises:
        ConfigError: an old ``kind:`` node, an unknown key, a value of the wrong type or a
            ``_target_`` that is not object-set settings.
        ObjectSetError: a value the settings refuse.
    """
    values = dict(to_container(node) or {})
    check_kind_node(values, where, "objects")
    settings = instantiate_node(values, where)
    if not isinstance(settings, ObjectSetConfig):
        raise ConfigError(
            f"{where}._target_={values['_target_']!r} builds a {type(settings).__name__}, not "
            "object-set settings (a class with object_set(), e.g. "
            "graspnet2.objects.RandomUrdfsConfig)"
        )
    return settings
