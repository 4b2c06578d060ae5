"""sculpt checkpoints: weights plus everything needed to trust and reuse them.

A checkpoint is a ``torch.save`` of plain containers and tensors only, so it loads with
``torch.load(weights_only=True)``: no arbitrary object is ever unpickled.

Keys: ``format`` (``"sculpt-checkpoint"``), ``format_version``, ``sculpt_version``,
``config`` (the resolved training config as a dict), ``model`` (state dict), ``optimizer``,
``iteration``, ``history``, ``data`` (training files and sha256), ``validation``.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from ..errors import InputError
from ..geometry.io import write_atomic

FORMAT = "sculpt-checkpoint"
#: Bumped when the meaning of a checkpoint's contents changes; older files are refused.
FORMAT_VERSION = 1


def save_checkpoint(path: str | os.PathLike, payload: dict) -> Path:
    """Write ``payload`` (plain data and tensors) atomically with the format header."""
    from .. import __version__

    body = {"format": FORMAT, "format_version": FORMAT_VERSION, "sculpt_version": __version__, **payload}
    path = Path(path)
    with write_atomic(path) as tmp:
        torch.save(body, tmp)
    return path


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """Read a sculpt checkpoint safely.

    Raises:
        InputError: missing file, not a torch file, not a sculpt checkpoint, or written by
            an incompatible version.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such checkpoint" if not path.exists() else f"{path}: not a file")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds here
        text = str(exc)
        if "Weights only load failed" in text:
            why = "it holds Python objects besides tensors and plain data; refusing to unpickle them"
        else:
            why = "not a torch file"
        raise InputError(f"{path}: not a sculpt checkpoint ({why})") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"{path}: not a sculpt checkpoint (no '{FORMAT}' header)")
    if data.get("format_version") != FORMAT_VERSION:
        raise InputError(
            f"{path}: checkpoint format {data.get('format_version')} was written by sculpt "
            f"{data.get('sculpt_version')}; this sculpt reads format {FORMAT_VERSION}; retrain it"
        )
    for key in ("config", "model"):
        if key not in data:
            raise InputError(f"{path}: damaged sculpt checkpoint (no '{key}')")
    return data
