"""Making frames printable: validation, simplification and file export (thin wrappers over
manifold3d and fast-simplification)."""

from .solid import SolidCheck, check_solid, refine_to_faces, simplify_solid
from .export import place_on_bed, write_mesh
from .intersect import self_intersections
from .repair import RepairRecord, make_printable, winding_remesh

__all__ = [
    "SolidCheck",
    "check_solid",
    "simplify_solid",
    "refine_to_faces",
    "place_on_bed",
    "write_mesh",
    "self_intersections",
    "RepairRecord",
    "make_printable",
    "winding_remesh",
]
