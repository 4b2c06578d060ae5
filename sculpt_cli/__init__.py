"""sculpt: printable in-between sculptures from two meshes, by learned interpolation.

The public API (the CLI is a thin layer over it)::

    from sculpt_cli import blend, BlendConfig
    result = blend("airplane.obj", "chair.obj", "blends/", BlendConfig())
"""

__version__ = "0.1.0"

from .config import BlendConfig, ExportConfig, FitConfig
from .errors import InputError, OutputError, SculptError, UsageError
from .geometry import load_mesh, surface_chamfer
from .pipeline.blend import BlendResult, blend
from .pipeline.fit import FitResult, fit_flow
from .printable import check_solid

__all__ = [
    "__version__",
    "BlendConfig",
    "ExportConfig",
    "FitConfig",
    "SculptError",
    "InputError",
    "OutputError",
    "UsageError",
    "load_mesh",
    "surface_chamfer",
    "blend",
    "BlendResult",
    "fit_flow",
    "FitResult",
    "check_solid",
]
