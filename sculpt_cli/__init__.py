"""sculpt: printable in-between sculptures from two meshes, by learned interpolation.

The public API (the CLI is a thin layer over it)::

    from sculpt_cli import blend, BlendConfig
    result = blend("airplane.obj", "chair.obj", "blends/", BlendConfig())
"""

__version__ = "0.1.0"

from .config import BlendConfig, ExportConfig, FitConfig
from .errors import InputError, OutputError, PathError, SculptError, UsageError

#: Public names imported on first use, so ``import sculpt_cli`` (and every ``sculpt``
#: command, ``--help`` included) does not pay for torch, trimesh and manifold3d until a
#: command needs them: ``sculpt --help`` took 2.5 s with eager imports, 1.5 s of it torch.
_LAZY = {
    "load_mesh": ".geometry",
    "surface_chamfer": ".geometry",
    "blend": ".pipeline.blend",
    "BlendResult": ".pipeline.blend",
    "fit_flow": ".pipeline.fit",
    "FitResult": ".pipeline.fit",
    "check_solid": ".printable",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "__version__",
    "BlendConfig",
    "ExportConfig",
    "FitConfig",
    "SculptError",
    "InputError",
    "OutputError",
    "PathError",
    "UsageError",
    "load_mesh",
    "surface_chamfer",
    "blend",
    "BlendResult",
    "fit_flow",
    "FitResult",
    "check_solid",
]
