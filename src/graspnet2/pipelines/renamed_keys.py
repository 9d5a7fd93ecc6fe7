"""Config groups that were renamed: the old names fail with a pointer to the new ones, and
settings recorded on disk under an old name are read under the new one."""

from __future__ import annotations

from typing import Any

from graspnet2.pipelines.config import ConfigError

#: Config groups (and their keys) that were renamed, old name -> new name. The old name on a
#: command line or in a user's config is an error naming the new one: Hydra would otherwise say
#: only that no such key exists, and a ``planner:`` node in a user config would be ignored, so
#: labels would silently be made with the defaults. Settings that outputs on disk recorded
#: under an old name are read under the new one (renamed_record), so they stay resumable.
RENAMED_KEYS = {"planner": "labelling"}
_WHY_RENAMED = {
    "planner": "label generation; the evaluated grasp policies are the 'grasp_planner' group",
}


def _renamed(old: str, where: str, fix: str) -> ConfigError:
    new = RENAMED_KEYS[old]
    return ConfigError(
        f"{where}: the config group {old!r} is now {new!r} ({_WHY_RENAMED[old]}); {fix}"
    )


def check_renamed_overrides(overrides: list[str]) -> None:
    """ConfigError for a command-line override of a renamed group or key (``planner=paper``,
    ``planner.num_points=60``, ``+planner=...``), naming the override to write instead."""
    for override in overrides:
        body = override.lstrip("+~")
        prefix = override[: len(override) - len(body)]
        key = body.split("=", 1)[0]
        head = key.replace("/", ".").split(".", 1)[0].split("@", 1)[0]
        if head in RENAMED_KEYS:
            fixed = prefix + RENAMED_KEYS[head] + body[len(head) :]
            raise _renamed(head, override, f"write {fixed}")


def check_renamed_keys(cfg: Any) -> None:
    """ConfigError for a renamed group's old key in a composed config (a user's config file or
    experiment that still sets ``planner:``)."""
    for old, new in RENAMED_KEYS.items():
        if old in cfg:
            raise _renamed(old, f"the config sets {old!r}", f"rename that node to {new!r}")


def renamed_record(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` (settings read back from disk) with renamed keys under their new names."""
    record = dict(record)
    for old, new in RENAMED_KEYS.items():
        if old in record and new not in record:
            record[new] = record.pop(old)
    return record
