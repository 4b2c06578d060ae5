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


def _part_fraction(png, columns: int, panel: int) -> float:
    """Fraction of one panel's pixels that show the part (not the white background)."""
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    w = img.shape[1] // columns
    part = (img[:, panel * w:(panel + 1) * w] < 245).any(axis=2)
    return float(part[: int(0.85 * part.shape[0])].mean())  # above the label


def test_files_in_different_units_are_each_drawn_large_enough_to_see(tmp_path):
    """A blend's 100 mm frame beside its source in the source's own units (a 2-unit ball):
    on one scale the ball was a dot; it is drawn scaled up to the frame, and says by how much.
    Parts within an order of magnitude keep one scale, so a series' sizes stay comparable."""
    from sculpt_cli.pipeline.preview import preview_files

    ball = trimesh.creation.icosphere(subdivisions=3)
    big, small, half = ball.copy(), ball.copy(), ball.copy()
    big.apply_scale(50.0)  # 100 mm across
    half.apply_scale(25.0)  # 50 mm: the same units, drawn to the same scale
    for name, m in (("a_frame.stl", big), ("b_source.obj", small), ("c_half.stl", half)):
        m.export(tmp_path / name)
    files = [tmp_path / n for n in ("a_frame.stl", "b_source.obj", "c_half.stl")]
    out = tmp_path / "sheet.png"
    preview_files(files, out, columns=3)
    frame, source, halfsize = (_part_fraction(out, 3, i) for i in range(3))
    assert source > 0.5 * frame  # drawn as large as the frame, not as a dot
    assert 0.15 * frame < halfsize < 0.4 * frame  # half the size: a quarter of the area
    from sculpt_cli.pipeline.preview import _drawn_to_scale

    _, labels = _drawn_to_scale([(big.vertices, big.faces), (small.vertices, small.faces),
                                 (half.vertices, half.faces)], ["frame", "source", "half"])
    assert labels == ["frame", "source (drawn 50x)", "half"]


def test_dollar_signs_in_file_names_are_drawn_as_text(tmp_path):
    # matplotlib read "a$\frac$b" as TeX: preview stopped with an internal ParseSyntaxException,
    # and "$x_1^2$.stl" was labelled with a typeset formula
    from typer.testing import CliRunner

    from sculpt_cli.cli import app

    ball = trimesh.creation.icosphere(subdivisions=2)
    files = [tmp_path / "a$\\frac$b.stl", tmp_path / "$x_1^2$.stl"]
    for f in files:
        ball.export(f)
    r = CliRunner().invoke(app, ["preview", *map(str, files), "--out", str(tmp_path / "sheet.png")])
    assert r.exit_code == 0, r.output
    assert Image.open(tmp_path / "sheet.png").size[0] > 0
