"""Datasets in the LeRobotDataset v3.0 layout: writing, reading, labels and the torch loader.

Takes `selvla.core.episode.Episode` objects in and gives torch samples out; knows nothing of the
simulator's internals or of models.
"""

from selvla.data.dataset import Dataset
from selvla.data.labels import add_label_source
from selvla.data.reader import DatasetReader, EpisodeInfo
from selvla.data.writer import DatasetWriter, WriterConfig

__all__ = [
    "Dataset",
    "DatasetReader",
    "DatasetWriter",
    "EpisodeInfo",
    "WriterConfig",
    "add_label_source",
]
