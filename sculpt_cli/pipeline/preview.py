"""``preview``: contact sheets and GIFs of blend frames."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import InputError, OutputError, UsageError
from ..geometry import load_mesh
from ..geometry.io import SUPPORTED_INPUT


def _frame_label(path: Path) -> str:
    m = re.search(r"frame_(\d+)", path.stem)
    return f"frame {int(m.group(1))}" if m else path.stem


def collect(inputs: Sequence[str | os.PathLike]) -> list[Path]:
    """Mesh files named by ``inputs`` (folders contribute their mesh files, sorted)."""
    files: list[Path] = []
    for item in map(Path, inputs):
        if item.is_dir():
            found = sorted(p for p in item.iterdir() if p.suffix.lower() in SUPPORTED_INPUT)
            if not found:
                raise InputError(f"{item}: no mesh files in this folder")
            files += found
        else:
            files.append(item)
    return files


def preview_files(inputs, out, *, gif=None, columns: int = 4, force: bool = False) -> list[Path]:
    """Render the meshes in ``inputs`` into the PNG ``out`` (and a GIF); return the paths."""
    from ..render import animation, contact_sheet

    if Path(out).suffix.lower() != ".png":
        raise UsageError(f"--out {out}: the contact sheet is a PNG; name it .png")
    if gif and Path(gif).suffix.lower() != ".gif":
        raise UsageError(f"--gif {gif}: name it .gif")
    if columns < 1:
        raise UsageError(f"--columns must be at least 1, got {columns}")
    files = collect(inputs)
    for target in [out] + ([gif] if gif else []):
        if Path(target).exists() and not force:
            raise OutputError(f"{target}: already exists; pass --force to overwrite")
    meshes = []
    for f in files:
        m = load_mesh(f).mesh
        meshes.append((np.asarray(m.vertices), np.asarray(m.faces)))
    labels = [_frame_label(f) for f in files]
    written = [contact_sheet(meshes, out, labels, columns=columns)]
    if gif:
        written.append(animation(meshes, gif, labels))
    return written
