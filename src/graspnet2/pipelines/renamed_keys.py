"""Config groups and keys that were renamed: the old names fail with a pointer to the new ones,
and settings recorded on disk under an old name are read under the new one.
"""

from __future__ import annotations

import re
from typing import Any

from graspnet2.pipelines.config import ConfigError

#: Config groups and keys that were renamed, old name -> new name (a dotted path for a key
#: inside a node, renamed within that node). The old name on a command line or in a user's
#: config is an error naming the new one: Hydra would otherwise say only that no such key
#: exists, and a ``planner:`` node in a user config would be ignored, so labels would silently
#: be made with the defaults. Settings that outputs on disk recorded under an old name are read
#: under the new one (renamed_record), so they stay resumable.
RENAMED_KEYS = {
    "planner": "labelling",
    "grasp_planner.label_planner": "grasp_planner.labelling",
    # the cascade's classifier settings moved into its classifier stage (conf/rerank/)
    "grasp_planner.classifier_checkpoint": "grasp_planner.rerank.classifier_checkpoint",
    "grasp_planner.classifier_weight": "grasp_planner.rerank.classifier_weight",
}
#: The cascade's ``top_k`` moved with them; a name other planners may use, so it is moved only
#: in a recorded cascade node (an override of it is an unknown key that lists ``rerank``).
_CASCADE_TARGET = "graspnet2.baselines.cascade.CascadePlanner.from_checkpoints"
_CASCADE_STAGE = "the cascade's classifier stage, the 'rerank' group that predict.py applies too"
_WHY_RENAMED = {
    "planner": "label generation; the evaluated grasp policies are the 'grasp_planner' group",
    "grasp_planner.label_planner": (
        "the label oracle's label-generation settings, the 'labelling' group placed there"
    ),
    "grasp_planner.classifier_checkpoint": _CASCADE_STAGE,
    "grasp_planner.classifier_weight": _CASCADE_STAGE,
}


def _renamed(old: str, where: str, fix: str) -> ConfigError:
    new = RENAMED_KEYS[old]
    what = "key" if "." in old else "group"
    return ConfigError(
        f"{where}: the config {what} {old!r} is now {new!r} ({_WHY_RENAMED[old]}); {fix}"
    )


def _rename_path(path: str) -> tuple[str, str | None]:
    """``path`` (``a.b.c`` or a group path ``a/b``) with its renamed head written under the new
    name, and the old name it had (None: nothing renamed).
    """
    parts = re.split(r"[./]", path)
    for old, new in RENAMED_KEYS.items():
        head = old.split(".")
        if parts[: len(head)] == head:
            length = sum(len(p) for p in head) + len(head) - 1  # the head and its separators
            return new + path[length:], old
    return path, None


def check_renamed_overrides(overrides: list[str]) -> None:
    """ConfigError for a command-line override of a renamed group or key (``planner=paper``,
    ``planner.num_points=60``, ``+planner=...``, ``grasp_planner.label_planner.d_min_m=0.02``,
    ``labelling@grasp_planner.label_planner=paper``), naming the override to write instead.
    """
    for override in overrides:
        body = override.lstrip("+~")
        prefix = override[: len(override) - len(body)]
        key, eq, value = body.partition("=")
        group, at, package = key.partition("@")
        group, old = _rename_path(group)
        package, old_package = _rename_path(package) if at else (package, None)
        first = old or old_package
        if first is not None:
            fixed = prefix + group + at + package + eq + value
            raise _renamed(first, override, f"write {fixed}")


def _node(cfg: Any, path: list[str]) -> Any:
    """The node of ``cfg`` at ``path`` (keys), or None where there is none."""
    for key in path:
        if not hasattr(cfg, "__contains__") or isinstance(cfg, str) or key not in cfg:
            return None
        cfg = cfg[key]
    return cfg


def check_renamed_keys(cfg: Any) -> None:
    """ConfigError for a renamed group's or key's old name in a composed config (a user's config
    file or experiment that still sets ``planner:``).
    """
    for old, new in RENAMED_KEYS.items():
        *parent, last = old.split(".")
        node = _node(cfg, parent)
        if node is not None and not isinstance(node, str) and last in node:
            raise _renamed(old, f"the config sets {old!r}", f"rename that node to {new!r}")


def renamed_record(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` (settings read back from disk) with renamed keys under their new names; the
    record read is not changed.
    """
    record = dict(record)
    for old, new in RENAMED_KEYS.items():
        *parent, last = old.split(".")
        node = _copied_path(record, parent, create=False)
        if node is None or last not in node:
            continue
        value = node.pop(last)  # before the new path is copied: it may run through this node
        *new_parent, new_last = new.split(".")
        target = _copied_path(record, new_parent, create=True)
        if target is not None:
            target.setdefault(new_last, value)
    planner = record.get("grasp_planner")
    if isinstance(planner, dict) and planner.get("_target_") == _CASCADE_TARGET:
        stage = planner.get("rerank")
        if "top_k" in planner and isinstance(stage, dict):
            stage.setdefault("top_k", planner.pop("top_k"))
    if "objects" in record:  # an object set recorded as ``kind: X``
        record["objects"] = targets_for_kinds(record["objects"], "objects")
    return record


def _copied_path(record: dict[str, Any], path: list[str], create: bool) -> dict[str, Any] | None:
    """The node of ``record`` at ``path``, each dict on the way copied (never the record read)
    and, with ``create``, made where absent; None where the path holds no dict.
    """
    node = record
    for key in path:
        if key not in node and create:
            node[key] = {}
        if not isinstance(node.get(key), dict):
            return None
        node[key] = dict(node[key])
        node = node[key]
    return node


#: Config nodes that named their object with ``kind: X`` (a registry in the code) now name it
#: with ``_target_`` (and ``_partial_: true`` where it is built later): group -> kind -> target.
KIND_TARGETS: dict[str, dict[str, str]] = {
    "grasp_planner": {
        "network": "graspnet2.eval.NetworkPlanner.from_checkpoint",
        "highest_point": "graspnet2.baselines.highest_point.HighestPointPlanner",
        "gqcnn": "graspnet2.baselines.planners.GQCNNPlanner.from_checkpoint",
        "pointnetgpd": "graspnet2.baselines.planners.PointNetGPDPlanner.from_checkpoint",
        "label_oracle": "graspnet2.eval.oracle.LabelOraclePlanner.from_settings",
    },
    "objects": {
        "random_urdfs": "graspnet2.objects.RandomUrdfsConfig",
        "mesh_folder": "graspnet2.objects.MeshFolderConfig",
    },
}
#: Groups whose objects are built later (in worker processes): their nodes are partial.
_PARTIAL_GROUPS = frozenset({"grasp_planner"})


def check_kind_node(values: Any, where: str, group: str | None = None) -> None:
    """ConfigError for a node that still names its object with ``kind: X`` (a user's config
    from before ``_target_``), naming the ``_target_`` to write instead.

    Args:
        values: the node, as plain values.
        where: its key in messages (``grasp_planner``, ``clutter.known_objects[1]``).
        group: its table in :data:`KIND_TARGETS` (default: the head of ``where``).
    """
    if not isinstance(values, dict) or "kind" not in values or "_target_" in values:
        return
    kind = values["kind"]
    group = group or where.split(".", 1)[0]
    targets = KIND_TARGETS.get(group, {})
    target = targets.get(str(kind))
    partial = " and '_partial_: true'" if group in _PARTIAL_GROUPS else ""
    fix = (
        f"replace 'kind: {kind}' with '_target_: {target}'{partial}"
        if target
        else f"known kinds were {sorted(targets)} (their targets: {sorted(targets.values())})"
    )
    raise ConfigError(
        f"{where}: 'kind: {kind}' is no longer read: a config node names the class that builds "
        f"its object with _target_; {fix} (or choose the group's file, e.g. {group}=NAME)"
    )


def targets_for_kinds(record: Any, group: str) -> Any:
    """A recorded ``group`` node (settings on disk from before ``_target_``) with its
    ``kind: X`` written as the ``_target_`` that replaced it; other values as they are.
    """
    if not isinstance(record, dict) or "kind" not in record or "_target_" in record:
        return record
    values = dict(record)
    target = KIND_TARGETS.get(group, {}).get(str(values.pop("kind")))
    if not target:
        return record
    partial = {"_partial_": True} if group in _PARTIAL_GROUPS else {}
    return {"_target_": target, **partial, **values}
