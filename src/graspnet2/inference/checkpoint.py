"""Rebuilding the trained network from a Lightning checkpoint (safely: weights_only by default).

What a checkpoint must provide:

* weights: ``checkpoint["state_dict"]`` as Lightning writes it, with the network's parameters
  under ``net.`` (the LightningModule holds the network as ``self.net``); a bare state dict of
  the network (no prefix) is accepted too, and torch.compile's ``_orig_mod.`` is stripped.
* the network config, from the first of:

  1. ``checkpoint["hyper_parameters"]["net_config"]``: ``GraspNetConfig.to_dict()`` (or a
     ``GraspNetConfig``), e.g. saved by the LightningModule's ``save_hyperparameters``;
  2. ``checkpoint["hyper_parameters"]["model"]``: the same structure (the Hydra ``model:`` node);
  3. a sidecar ``config.yaml`` with a ``model:`` node, next to the checkpoint or one folder up:
     ``train.py`` writes ``<run_dir>/config.yaml`` and the checkpoints under
     ``<run_dir>/checkpoints/``.

  The preprocessing (``hyper_parameters["preprocess"]`` or ``data.config.preprocess`` of the
  sidecar) and the gripper (``gripper``) are read from the same places when present, so that
  inference uses the scale and point count the network was trained with; so is
  ``hyper_parameters["category_threshold"]``, the default threshold of the predictor.

``torch.load`` runs with ``weights_only=True`` (no arbitrary code from the file); graspnet2's own
config dataclasses and enums, and paths, are allow-listed. ``trusted=True`` falls back to a
full unpickle, for files you made yourself.
"""

from __future__ import annotations

import dataclasses
import enum
import importlib
import logging
import pathlib
import pickle
import re
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from graspnet2.data.transforms import PreprocessConfig
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.inference.errors import CheckpointError
from graspnet2.plain import to_plain

log = logging.getLogger(__name__)

#: Sidecar config files looked for, relative to the checkpoint's folder.
SIDECAR_CANDIDATES = ("config.yaml", "../config.yaml")


@dataclass(frozen=True, eq=False)
class LoadedNetwork:
    """A network rebuilt from a checkpoint and what else the checkpoint said.

    Attributes:
        net: the network in eval mode, on the CPU.
        net_config: the plain-dict network config it was built from.
        preprocess: the training preprocessing, when recorded.
        gripper: the training gripper, when recorded.
        config_source: where the network config came from (for messages and logs).
        category_threshold: ``hyper_parameters["category_threshold"]`` when recorded (the
            LightningModule's metric threshold, or a calibrated one in a release file).
    """

    net: nn.Module
    net_config: dict[str, Any]
    preprocess: PreprocessConfig | None
    gripper: GripperSpec | None
    config_source: str
    category_threshold: float | None = None


#: Plain-data classes a checkpoint may hold besides tensors and builtins (Lightning
#: hyper-parameters often hold a path).
_SAFE_BASE: tuple[type, ...] = (
    pathlib.PosixPath,
    pathlib.WindowsPath,
    pathlib.PurePosixPath,
    pathlib.PureWindowsPath,
)
_UNSUPPORTED = re.compile(r"GLOBAL ([\w.]+) was not an allowed global")


def _graspnet2_data_class(qualified: str) -> type | None:
    """The graspnet2 dataclass or enum named ``module.Class``, else None (never imported for
    other packages).
    """
    module_name, _, name = qualified.rpartition(".")
    if not module_name.startswith("graspnet2."):
        return None
    try:
        obj = getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError):
        return None
    if isinstance(obj, type) and (dataclasses.is_dataclass(obj) or issubclass(obj, enum.Enum)):
        return obj
    return None


def load_checkpoint_file(path: str | Path, trusted: bool = False) -> Any:
    """``torch.load`` of a checkpoint onto the CPU, ``weights_only`` unless ``trusted``.

    graspnet2's own dataclasses and enums (configs saved as Lightning hyper-parameters) are
    allow-listed as the file names them; anything else makes an untrusted load fail.

    Raises:
        CheckpointError: missing or unreadable file, or (untrusted) objects that are not plain
            data.
    """
    path = Path(path)
    if path.is_dir():
        inside = sorted(p.name for p in path.glob("*.ckpt"))[:5]
        raise CheckpointError(
            f"checkpoint {path} is a folder, not a checkpoint file"
            + (f"; it holds {inside}: name one of them" if inside else "")
        )
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    check_checkpoint_format(path)
    # classes are callables; the list type is safe_globals' (lists are invariant)
    allowed: list[Callable[..., Any] | tuple[Callable[..., Any], str]] = list(_SAFE_BASE)
    while True:
        try:
            with torch.serialization.safe_globals(allowed):
                return torch.load(path, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError as exc:
            match = _UNSUPPORTED.search(str(exc))
            cls = _graspnet2_data_class(match.group(1)) if match else None
            if cls is not None and cls not in allowed:
                allowed.append(cls)
                continue
            if trusted:
                break
            if match is None and "Unsupported global" not in str(exc):
                # not an object weights_only refuses: the pickle itself is damaged, and a full
                # unpickle would not help (so trust_checkpoint is not suggested)
                reason = str(exc).strip().splitlines()[-1]
                raise CheckpointError(
                    f"cannot read checkpoint {path}: it is damaged or not a checkpoint ({reason})"
                ) from exc
            lines = [ln.strip() for ln in str(exc).splitlines() if "Unsupported global" in ln]
            reason = lines[0] if lines else str(exc).strip().splitlines()[-1]
            raise CheckpointError(
                f"checkpoint {path} holds objects that weights_only loading refuses ({reason}). "
                "If you trust the file, load it with trusted=True (CLI: trust_checkpoint=true)"
            ) from exc
        except (RuntimeError, OSError, EOFError, ValueError) as exc:
            raise CheckpointError(f"cannot read checkpoint {path}: {exc}") from exc
    log.warning("loading %s with weights_only=False (trusted)", path)
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc}") from exc


def check_checkpoint_format(path: Path) -> None:
    """Refuse a file that is not in a format ``torch.save`` writes, saying what it looks like.

    ``torch.save`` writes a zip archive holding ``<name>/data.pkl`` (the legacy format: a raw
    pickle, first byte 0x80). Anything else would reach the unpickler and fail with a message
    about pickling, or with advice to load it unsafely.

    Raises:
        CheckpointError: an empty file, another zip archive, a cut-off zip, text, HTML, a
            Git LFS pointer or other bytes.
    """
    with open(path, "rb") as handle:
        head = handle.read(64)
    if not head:
        raise CheckpointError(
            f"checkpoint {path} is empty (0 bytes): a copy or download cut short?"
        )
    if zipfile.is_zipfile(path):
        try:
            with zipfile.ZipFile(path) as archive:
                names = archive.namelist()
        except (zipfile.BadZipFile, OSError) as exc:
            raise CheckpointError(f"checkpoint {path} is a damaged zip archive: {exc}") from exc
        if not any(n == "data.pkl" or n.endswith("/data.pkl") for n in names):
            raise CheckpointError(
                f"{path} is a zip archive but not a PyTorch checkpoint (no data.pkl; it holds "
                f"{names[:5]}{' ...' if len(names) > 5 else ''}: an .npz or another export?)"
            )
        return
    if head[:1] == b"\x80":  # a pickle: the legacy torch.save format
        return
    if head.startswith(b"PK"):
        raise CheckpointError(
            f"checkpoint {path} is a zip archive whose end is missing: the file was cut short "
            "(an interrupted copy or download?)"
        )
    text = head.lstrip().lower()
    if text.startswith(b"version https://git-lfs"):
        what = "a Git LFS pointer, not the file itself (run `git lfs pull`)"
    elif text.startswith((b"<!doctype", b"<html")):
        what = "an HTML page (a download link that returned a web page?)"
    elif text.startswith(b"\x93numpy"):
        what = "a NumPy .npy array"
    else:
        what = f"not a PyTorch checkpoint (it starts with {head[:16]!r})"
    raise CheckpointError(
        f"{path} is {what}; expected a .ckpt written by torch.save or Lightning (train.py "
        "writes them under outputs/<run_name>/runs/<time>/checkpoints/)"
    )


def _read_sidecar(path: Path) -> tuple[dict[str, Any], Path] | None:
    import yaml

    for rel in SIDECAR_CANDIDATES:
        candidate = (path.parent / rel).resolve()
        if candidate.is_file():
            try:
                data = yaml.safe_load(candidate.read_text())
            except (OSError, yaml.YAMLError) as exc:
                raise CheckpointError(f"cannot read {candidate}: {exc}") from exc
            if isinstance(data, dict) and isinstance(data.get("model"), dict):
                return data, candidate
    return None


def _preprocess_from(values: Any) -> PreprocessConfig | None:
    if isinstance(values, PreprocessConfig):
        return values
    if not isinstance(values, dict):
        return None
    known = {f.name for f in dataclasses.fields(PreprocessConfig)}
    try:
        return PreprocessConfig(**{k: v for k, v in values.items() if k in known})
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"the recorded preprocessing {values} is invalid: {exc}") from exc


def _gripper_from(values: Any) -> GripperSpec | None:
    if isinstance(values, GripperSpec):
        return values
    if not isinstance(values, dict):
        return None
    values = {k: v for k, v in values.items() if k != "_target_"}
    try:
        return GripperSpec.from_plain(values)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"the recorded gripper {values} is invalid: {exc}") from exc


def network_state_dict(checkpoint: Any) -> dict[str, torch.Tensor]:
    """The network's parameters from a Lightning checkpoint (``net.`` prefix stripped) or from
    a bare state dict.
    """
    state = checkpoint.get("state_dict", checkpoint) if isinstance(checkpoint, dict) else None
    if not isinstance(state, dict) or not state:
        raise CheckpointError("the checkpoint holds no state_dict")
    if any(k.startswith("net.") for k in state):
        state = {k[len("net.") :]: v for k, v in state.items() if k.startswith("net.")}
    return {k.replace("_orig_mod.", ""): v for k, v in state.items()}


def load_network(
    path: str | Path,
    *,
    trusted: bool = False,
    net_config: Any | None = None,
) -> LoadedNetwork:
    """Rebuild ``graspnet2.nn.GraspNet`` from a checkpoint (see the module docstring).

    Args:
        path: the ``.ckpt`` file.
        trusted: allow a full (code-executing) unpickle when weights_only loading refuses.
        net_config: a ``GraspNetConfig`` or its dict, used instead of the recorded one.

    Returns:
        The network in eval mode and the recorded preprocessing and gripper.

    Raises:
        CheckpointError: unreadable file, no network config anywhere, or weights that do not
            match the config.
    """
    path = Path(path)
    checkpoint = load_checkpoint_file(path, trusted=trusted)
    found = checkpoint.get("hyper_parameters") if isinstance(checkpoint, dict) else None
    # a dict, Lightning's AttributeDict or an OmegaConf node: whatever maps keys to values
    hparams: Any = found if hasattr(found, "get") else {}
    sidecar = _read_sidecar(path)
    values, source = _network_config_values(path, hparams, sidecar, net_config)
    if values is None:
        raise _no_network_config(path, checkpoint)
    net, config = _build_network(path, checkpoint, values, source)
    preprocess, gripper, threshold = _training_settings(hparams, sidecar)
    log.info("rebuilt the network from %s (config: %s)", path, source)
    return LoadedNetwork(net, config.to_dict(), preprocess, gripper, source, threshold)


def _network_config_values(
    path: Path,
    hparams: Any,
    sidecar: tuple[dict[str, Any], Path] | None,
    net_config: Any | None,
) -> tuple[Any, str]:
    """(plain network config or None, where it came from): argument, hyper-parameters, sidecar."""
    source = "the net_config argument"
    values = to_plain(net_config, use_to_dict=True) if net_config is not None else None
    if values is None:
        for key in ("net_config", "model"):
            if hparams.get(key) is not None:
                values, source = (
                    to_plain(hparams[key], use_to_dict=True),
                    f"{path.name}: hyper_parameters[{key!r}]",
                )
                break
    if values is None and sidecar is not None:
        values, source = sidecar[0]["model"], str(sidecar[1])
    return values, source


def _no_network_config(path: Path, checkpoint: Any) -> CheckpointError:
    """The error for a checkpoint without a network config: a baseline's, or one that lacks it."""
    baseline: Any = checkpoint.get("baseline") if isinstance(checkpoint, dict) else None
    if hasattr(baseline, "get"):
        kind = str(baseline.get("net_kind", "a baseline"))
        return CheckpointError(
            f"{path} is a {kind} baseline checkpoint (a grasp classifier of the sampling "
            f"baselines), not a graspnet2 network: evaluate it as a planner, "
            f"python evaluate.py grasp_planner={kind} grasp_planner.checkpoint={path} "
            "(docs/baselines.md)"
        )
    return CheckpointError(
        f"{path} does not say how to rebuild its network: expected "
        "checkpoint['hyper_parameters']['net_config'] (GraspNetConfig.to_dict()) or a "
        f"config.yaml with a 'model:' node at {path.parent / 'config.yaml'} or "
        f"{path.parent.parent / 'config.yaml'} (train.py writes <run_dir>/config.yaml); "
        "or pass net_config=GraspNetConfig.from_yaml('conf/model/<name>.yaml')"
    )


def _build_network(path: Path, checkpoint: Any, values: Any, source: str) -> tuple[nn.Module, Any]:
    """(the network in eval mode with the checkpoint's weights, its ``GraspNetConfig``)."""
    from graspnet2.nn import GraspNet, GraspNetConfig, NetworkConfigError

    try:
        config = GraspNetConfig.from_plain(values)
    except NetworkConfigError as exc:
        raise CheckpointError(f"the network config from {source} is invalid: {exc}") from exc

    net = GraspNet(config)
    state = network_state_dict(checkpoint)
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(
            f"the weights in {path} do not fit the network config from {source}: {exc}"
        ) from exc
    net.eval()
    return net, config


def _training_settings(
    hparams: Any, sidecar: tuple[dict[str, Any], Path] | None
) -> tuple[PreprocessConfig | None, GripperSpec | None, float | None]:
    """The recorded preprocessing, gripper and category threshold (None where not recorded)."""
    data_node = (sidecar[0].get("data") or {}).get("config") or {} if sidecar else {}
    preprocess = _preprocess_from(hparams.get("preprocess")) or _preprocess_from(
        data_node.get("preprocess") if isinstance(data_node, dict) else None
    )
    gripper = _gripper_from(hparams.get("gripper")) or (
        _gripper_from(sidecar[0].get("gripper")) if sidecar else None
    )
    threshold = hparams.get("category_threshold")
    threshold = float(threshold) if isinstance(threshold, (int, float)) else None
    return preprocess, gripper, threshold
