"""Network weights from checkpoint files into a training's module: ``init_weights`` and the
distillation teacher of ``lit.distill`` (used by train.py and by the Hydra-free
``pipelines/plain.py`` alike, so this module imports no Hydra).
"""

from __future__ import annotations

import copy
import logging
from pathlib import Path
from typing import Any

from graspnet2.exceptions import Graspnet2Error
from graspnet2.pipelines.config import ConfigError

log = logging.getLogger(__name__)


def load_net_weights(net: Any, path: str | Path, key: str) -> int:
    """Load the network weights of checkpoint ``path`` into ``net``; the tensor count.

    Raises:
        ConfigError: naming ``key`` (the config key that gave ``path``) for an unreadable
            file, or one whose network is not ``net``'s.
    """
    from graspnet2.inference.checkpoint import load_checkpoint_file

    try:
        state = load_checkpoint_file(path)["state_dict"]
    except (Graspnet2Error, KeyError, TypeError) as exc:
        raise ConfigError(f"{key}={path}: not a graspnet2 checkpoint ({exc})") from exc
    weights = {k.removeprefix("net."): v for k, v in state.items() if k.startswith("net.")}
    try:
        net.load_state_dict(weights)
    except RuntimeError as exc:
        raise ConfigError(
            f"{key}={path}: its network is not this run's model ({exc}); "
            "give the model group it was trained with"
        ) from exc
    return len(weights)


def attach_distill_teacher(module: Any) -> None:
    """With ``lit.distill.weight > 0``: a copy of the module's network with the weights of
    ``distill.teacher_checkpoint``, frozen, as the distillation teacher (the same on a fresh
    start and on a resume, whatever ``ckpt_path`` restores into the student).

    Raises:
        ConfigError: the network has no rotation-bin head (the term distils bins), or the
            teacher's file is unreadable or of another network.
    """
    distill = getattr(module, "hparams", {}).get("distill")
    if distill is None or distill.weight == 0:
        return
    head = getattr(getattr(getattr(module.net, "config", None), "head", None), "rotation_bins", 0)
    if not head:
        raise ConfigError(
            "lit.distill.weight > 0 distils rotation bins, but this network regresses r: "
            "use model=bins (or lit.distill.weight=0)"
        )
    teacher = copy.deepcopy(module.net)
    key = "lit.distill.teacher_checkpoint"
    count = load_net_weights(teacher, distill.teacher_checkpoint, key)
    module.attach_teacher(teacher)
    log.info(
        "distill: teacher %s (%d tensors), %d passes, weight %g",
        distill.teacher_checkpoint,
        count,
        distill.passes,
        distill.weight,
    )
