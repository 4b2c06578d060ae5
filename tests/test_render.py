"""Contact sheets: what the picture of a closed part shows."""

import numpy as np
import trimesh
from PIL import Image

from sculpt_cli.render import contact_sheet


def _holes_inside(png) -> float:
    """Fraction of the pixels well inside the part's silhouette that show the white background."""
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    part = (img < 245).any(axis=2)
    ys, xs = np.nonzero(part)
    cy, cx = ys.mean(), xs.mean()
    radius = np.sqrt(part.sum() / np.pi)
    yy, xx = np.mgrid[:img.shape[0], :img.shape[1]]
    inner = (yy - cy) ** 2 + (xx - cx) ** 2 < (0.8 * radius) ** 2
    return float((~part & inner).sum() / inner.sum())


def test_a_mesh_over_the_face_limit_is_drawn_whole(tmp_path):
    # a closed ball of 5,120 faces drawn with at most 1,000: a random fifth of its faces, as
    # drawn before, let the background show through half of the disk
    ball = trimesh.creation.icosphere(subdivisions=4)
    out = contact_sheet([(ball.vertices, ball.faces)], tmp_path / "sheet.png", max_faces=1000)
    assert _holes_inside(out) < 0.001
    whole = contact_sheet([(ball.vertices, ball.faces)], tmp_path / "whole.png")
    assert _holes_inside(whole) < 0.001
