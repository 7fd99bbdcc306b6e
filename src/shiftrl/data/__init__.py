"""Transition data: the dataset type, collection from environments, ``.npz`` and Minari I/O."""

from shiftrl.data.collect import (
    ObservingPolicy,
    ParallelCollector,
    Policy,
    RandomPolicy,
    ReseedablePolicy,
    collect,
    scalar_info_keys,
)
from shiftrl.data.dataset import FORMAT_VERSION, TransitionDataset

__all__ = [
    "FORMAT_VERSION",
    "ObservingPolicy",
    "ParallelCollector",
    "Policy",
    "RandomPolicy",
    "ReseedablePolicy",
    "TransitionDataset",
    "collect",
    "scalar_info_keys",
]
