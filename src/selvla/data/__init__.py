"""Datasets in the LeRobotDataset v3.0 layout: writing, reading, labels and the torch loader.

Takes `selvla.core.episode.Episode` objects in and gives torch samples out; knows nothing of the
simulator's internals or of models. `Dataset` (and so torch) is imported only when first used,
so `selvla data info` and the labeling part stay quick to start.
"""

from typing import TYPE_CHECKING, Any

from selvla.data.labels import add_label_source
from selvla.data.reader import DatasetReader, EpisodeInfo
from selvla.data.writer import DatasetWriter, WriterConfig

if TYPE_CHECKING:
    from selvla.data.dataset import Dataset

__all__ = [
    "Dataset",
    "DatasetReader",
    "DatasetWriter",
    "EpisodeInfo",
    "WriterConfig",
    "add_label_source",
]


def __getattr__(name: str) -> Any:
    if name == "Dataset":
        from selvla.data.dataset import Dataset

        return Dataset
    raise AttributeError(f"module 'selvla.data' has no attribute {name!r}")
