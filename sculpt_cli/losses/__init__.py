"""Training losses: Chamfer distance, the neighbourhood (edge-length) term, the
folding / area-change term on sampled faces, and the pacing term of the frames."""

from .chamfer import chamfer_distance, chamfer_distance_bruteforce
from .folding import fold_area_loss, fold_area_loss_bruteforce
from .neighbourhood import neighbourhood_loss
from .pace import pace_loss
from .volume import volume_loss

__all__ = ["chamfer_distance", "chamfer_distance_bruteforce", "neighbourhood_loss", "fold_area_loss",
           "fold_area_loss_bruteforce", "pace_loss", "volume_loss"]
