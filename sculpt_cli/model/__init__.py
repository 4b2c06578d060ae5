"""The learned interpolation network: a Deep Sets encoder and T pointwise step MLPs."""

from .deepsets import DeepSetsEncoder
from .flow import InterpolationFlow, StepMLP

__all__ = ["DeepSetsEncoder", "InterpolationFlow", "StepMLP"]
