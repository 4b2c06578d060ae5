"""Training losses: Chamfer distance, the neighbourhood (edge-length) term, and the
folding / area-change term on sampled faces."""

from .chamfer import chamfer_distance, chamfer_distance_bruteforce
from .folding import fold_area_loss, fold_area_loss_bruteforce
from .neighbourhood import neighbourhood_loss

__all__ = ["chamfer_distance", "chamfer_distance_bruteforce", "neighbourhood_loss", "fold_area_loss",
           "fold_area_loss_bruteforce"]
