"""Mesh input/output, cleaning, normalisation, sampling and surface metrics.

Shape letters used in docstrings throughout sculpt:

- ``V``: vertices of a mesh, ``F``: its triangles, ``E``: its unique edges;
- ``N``: points of a point set (samples, a batch), ``M``: points of a second set;
- ``T``: learned interpolation steps (frames).
"""

from .io import SUPPORTED_INPUT, LoadedMesh, load_mesh, mesh_from_arrays, write_atomic
from .clean import CleanReport, clean_mesh
from .normalize import Frame, normalize_frame
from .sampling import sample_surface
from .metrics import (
    area_change_fraction,
    edge_distortion,
    flipped_face_fraction,
    frame_distortions,
    surface_chamfer,
)

__all__ = [
    "SUPPORTED_INPUT",
    "LoadedMesh",
    "load_mesh",
    "mesh_from_arrays",
    "write_atomic",
    "CleanReport",
    "clean_mesh",
    "Frame",
    "normalize_frame",
    "sample_surface",
    "surface_chamfer",
    "flipped_face_fraction",
    "area_change_fraction",
    "edge_distortion",
    "frame_distortions",
]
