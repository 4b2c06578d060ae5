"""Training losses: Chamfer distance and the neighbourhood (edge-length) term."""

from .chamfer import chamfer_distance, chamfer_distance_bruteforce
from .neighbourhood import neighbourhood_loss

__all__ = ["chamfer_distance", "chamfer_distance_bruteforce", "neighbourhood_loss"]
