"""The reference config that override checks compare against, composed once per process.

``check_overrides`` composes the primary config with the config-group choices only (no key
overrides) to learn which keys the config files define and what kind of value each holds.
Composing costs 0.4-0.8 s, and the same reference serves every check with the same choices:
the test suite asks for it dozens of times, a Hydra multirun sweep once per job in one process.
The cache key is the config search path, the config name and the group choices, so a different
config folder or experiment composes its own. The cached config is read-only: the checks only
read it, and a caller that wrote to it would change every later check.
"""

from __future__ import annotations

import functools
import logging

from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)


def reference_config(config_name: str | None, overrides: list[str]) -> DictConfig | None:
    """The config ``config_name`` composed with ``overrides`` (group choices) in the current
    Hydra context, or None outside one (then the caller skips its check).
    """
    if config_name is None:
        return None
    from hydra.core.global_hydra import GlobalHydra

    if not GlobalHydra.instance().is_initialized():
        return None
    sources = tuple(
        (s.provider, s.path) for s in GlobalHydra.instance().config_loader().get_sources()
    )
    return _compose(sources, config_name, tuple(overrides))


@functools.lru_cache(maxsize=32)
def _compose(
    sources: tuple[tuple[str, str], ...], config_name: str, overrides: tuple[str, ...]
) -> DictConfig | None:
    from hydra import compose

    try:
        cfg = compose(config_name=config_name, overrides=list(overrides))
    except Exception as exc:  # noqa: BLE001 (a reference that does not compose: skip the check)
        log.debug("cannot compose %s to check added keys: %s", config_name, exc)
        return None
    OmegaConf.set_readonly(cfg, True)
    return cfg
