"""Which leaf keys differ between two settings records, for the resume refusals' messages.

A resumable output folder (grasp databases, scene shards) records the settings that made it;
a resume with other settings is refused. Naming only the top-level key (``generator``) leaves
the user to diff two nested JSON records by hand, so the refusal also names the dotted leaf
keys and both values (``generator.transfer.fallback_rotations: (absent) -> True``).
"""

from __future__ import annotations

from typing import Any

#: Shown for a key that one of the two records lacks (an option added or removed since).
ABSENT = "(absent)"

#: Leaves listed in a message; a change of many keys (another config group) names this many.
MAX_LISTED = 8


def changed_leaves(was: Any, now: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """The (dotted key, old value, new value) of every leaf that differs, in key order.

    Dicts are walked key by key; anything else (lists included) is compared whole, since a
    list of objects or cameras has no stable names to walk by.
    """
    if not (isinstance(was, dict) and isinstance(now, dict)):
        return [] if was == now else [(prefix or "(root)", was, now)]
    out: list[tuple[str, Any, Any]] = []
    for key in sorted(set(was) | set(now), key=str):
        name = f"{prefix}.{key}" if prefix else str(key)
        if key not in was or key not in now:
            out.append((name, was.get(key, ABSENT), now.get(key, ABSENT)))
        else:
            out.extend(changed_leaves(was[key], now[key], name))
    return out


def describe_changes(was: Any, now: Any) -> str:
    """``'a.b: 1 -> 2; c: (absent) -> True'``: the changed leaves for an error message, at most
    :data:`MAX_LISTED` of them and a count of the rest.
    """
    leaves = changed_leaves(was, now)
    text = "; ".join(
        f"{key}: {_shown(old)} -> {_shown(new)}" for key, old, new in leaves[:MAX_LISTED]
    )
    if len(leaves) > MAX_LISTED:
        text += f"; and {len(leaves) - MAX_LISTED} more"
    return text


def _shown(value: Any) -> str:
    return ABSENT if value is ABSENT else repr(value)
