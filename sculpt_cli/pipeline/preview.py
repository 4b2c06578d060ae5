"""``preview``: contact sheets and GIFs of blend frames."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import OutputError, UsageError
from ..geometry import load_mesh
from ..geometry.io import mesh_files


def _frame_label(path: Path) -> str:
    m = re.search(r"frame_(\d+)", path.stem)
    return f"frame {int(m.group(1))}" if m else path.stem


#: A mesh whose longest side is under this fraction of the largest one's is drawn scaled up to
#: it (and its label says by how much): files side by side that differ by an order of
#: magnitude are in different units (a blend's 100 mm frames beside its source and target in
#: their own units), and on one scale the small one is a dot.
SCALE_MISMATCH = 0.1


def _drawn_to_scale(meshes: list, labels: list[str]) -> tuple[list, list[str]]:
    """Meshes ``(vertices (V, 3), faces)`` on one scale, but those under
    :data:`SCALE_MISMATCH` of the largest scaled up to it about their centres."""
    sizes = [float(np.ptp(v, axis=0).max()) if len(v) else 0.0 for v, _ in meshes]
    largest = max(sizes, default=0.0)
    out_m, out_l = [], []
    for (v, f), size, label in zip(meshes, sizes, labels):
        if 0 < size < SCALE_MISMATCH * largest:
            k = largest / size
            c = (v.min(axis=0) + v.max(axis=0)) / 2.0
            v = c + (v - c) * k
            label = f"{label} (drawn {k:.3g}x)"
        out_m.append((v, f))
        out_l.append(label)
    return out_m, out_l


def preview_files(inputs, out, *, gif=None, columns: int = 4, force: bool = False) -> list[Path]:
    """Render the meshes in ``inputs`` into the PNG ``out`` (and a GIF); return the paths."""
    from ..render import animation, contact_sheet

    if Path(out).suffix.lower() != ".png":
        raise UsageError(f"--out {out}: the contact sheet is a PNG; name it .png")
    if gif and Path(gif).suffix.lower() != ".gif":
        raise UsageError(f"--gif {gif}: name it .gif")
    if columns < 1:
        raise UsageError(f"--columns must be at least 1, got {columns}")
    files = mesh_files(inputs)
    for target in [out] + ([gif] if gif else []):
        if Path(target).exists() and not force:
            raise OutputError(f"{target}: already exists; pass --force to overwrite")
    meshes = []
    for f in files:
        m = load_mesh(f).mesh
        meshes.append((np.asarray(m.vertices), np.asarray(m.faces)))
    meshes, labels = _drawn_to_scale(meshes, [_frame_label(f) for f in files])
    written = [contact_sheet(meshes, out, labels, columns=columns)]
    if gif:
        written.append(animation(meshes, gif, labels))
    return written
