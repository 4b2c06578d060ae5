"""Making frames printable: validation, simplification and file export (thin wrappers over
manifold3d and fast-simplification)."""

from .solid import SolidCheck, check_solid, simplify_solid
from .export import place_on_bed, write_mesh

__all__ = ["SolidCheck", "check_solid", "simplify_solid", "place_on_bed", "write_mesh"]
