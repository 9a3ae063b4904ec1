"""The torch training set: one sample per recorded frame, with the action chunk that follows it.

Decodes every video once (through the reader's frame cache) and builds samples by indexing
arrays; action chunks come from a precomputed [N, H] index array with `action_is_pad` past the
episode end. Knows nothing of models: a sample is the batch contract of `selvla.core.constants`.
"""

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from selvla.core.constants import (
    ACTION,
    ACTION_IS_PAD,
    CAMERA_LABELS,
    EPISODE_INDEX,
    FRAME_INDEX,
    OBS_PREVIOUS_ACTION,
    OBS_PRIVILEGED,
    OBS_STATE,
    PHASE,
    TASK,
    TASK_INDEX,
    VIEWS,
    camera_label_key,
    image_key,
    image_mask_key,
)
from selvla.core.delta_actions import DELTA_ACTION, to_delta
from selvla.core.errors import DatasetError, InvalidValueError, check_name
from selvla.data.reader import DatasetReader
from selvla.data.stats import Stats, numeric_stats


def chunk_indices(episode_ends: np.ndarray, rows: np.ndarray, horizon: int) -> np.ndarray:
    """For each row, the rows of the next `horizon` steps, clipped to its episode's last row.

    episode_ends: int64[N] exclusive end row of each row's episode; rows: int64[N].
    Returns int64[N, H]; `indices >= ends` before clipping marks the padded steps.
    """
    steps = rows[:, None] + np.arange(horizon)[None, :]
    return np.minimum(steps, episode_ends[:, None] - 1)


class Dataset(torch.utils.data.Dataset):
    """A LeRobot v3.0 dataset as torch samples.

    Args:
        path: dataset root.
        views: camera views to load, each one of the dataset's views.
        horizon: H, the action-chunk length.
        labels: camera-label source to return as `annotation.cameras` (None: no labels).
        episodes: restrict to these episode indices (e.g. a train/validation split).
        cache_dir: decoded-frame cache; "auto" = `<path>/.selvla_cache`, None = memory only.

    One sample (B is added by the default collate):
        image_key(view): uint8[H_img, W_img, 3]; image_mask_key(view): bool[] (False = missing,
        image zeroed); observation.state: float32[7]; observation.privileged: float32[1] (the
        simulator's hidden variable, when the dataset records it); observation.previous_action:
        float32[7] (the previous frame's action, the state at an episode's first frame: what a
        closed loop knows it executed); action: float32[H, 7];
        action_is_pad: bool[H]; task: str; annotation.cameras: float32[3] (when labels);
        annotation.phase, episode_index, frame_index: int64[].
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        views: Sequence[str] = VIEWS,
        horizon: int = 16,
        labels: str | None = "oracle",
        episodes: Sequence[int] | None = None,
        cache_dir: str | Path | None = "auto",
    ):
        if horizon < 1:
            raise InvalidValueError(f"horizon must be ≥ 1, got {horizon}")
        self.reader = DatasetReader(path, cache_dir=cache_dir)
        reader = self.reader
        self.views = tuple(check_name("view", v, reader.views) for v in views)
        if labels is not None:
            labels = check_name("label source", labels, reader.label_sources)
        self.labels = labels
        self.horizon = horizon
        n = reader.num_frames

        self._state = self._float_column(OBS_STATE, n)
        self._privileged = (
            self._float_column(OBS_PRIVILEGED, n).reshape(n, 1) if reader.has_privileged else None
        )
        self._action = self._float_column(ACTION, n)
        self._phase = reader.column(PHASE).astype(np.int64)
        self._episode = reader.column(EPISODE_INDEX).astype(np.int64)
        self._frame = reader.column(FRAME_INDEX).astype(np.int64)
        task_index = reader.column(TASK_INDEX).astype(np.int64)
        tasks = reader.tasks
        if task_index.size and (task_index.min() < 0 or task_index.max() >= len(tasks)):
            raise DatasetError(f"{reader.root}: task_index outside meta/tasks.parquet")
        self._prompts = [tasks[i] for i in task_index.tolist()]
        self._labels = (
            self._float_column(camera_label_key(labels), n) if labels is not None else None
        )
        self._images = {view: reader.view_frames(view) for view in self.views}
        self._masks = {view: self._mask_column(view, n) for view in self.views}

        ends = np.empty(n, dtype=np.int64)
        starts = np.zeros(n, dtype=bool)
        for e in reader.episodes:
            ends[e.dataset_from_index : e.dataset_to_index] = e.dataset_to_index
            starts[e.dataset_from_index : e.dataset_from_index + 1] = True
        self._previous_action = np.where(
            starts[:, None], self._state, np.roll(self._action, 1, axis=0)
        ).astype(np.float32)
        rows = np.arange(n, dtype=np.int64)
        self._chunks = chunk_indices(ends, rows, horizon)
        self._is_pad = (rows[:, None] + np.arange(horizon)[None, :]) >= ends[:, None]
        if episodes is None:
            self._rows = rows
        else:
            wanted = [reader.episode(int(i)) for i in episodes]
            self._rows = np.concatenate(
                [np.arange(e.dataset_from_index, e.dataset_to_index) for e in wanted]
                or [np.zeros(0, np.int64)]
            )
        self._delta_stats: Stats | None = None

    @property
    def stats(self) -> dict[str, Stats]:
        """LeRobot stats dict: feature → {"min", "max", "mean", "std", "count", "q01", ...};
        plus `action.delta` (`selvla.core.delta_actions`): the stats of every frame's action
        chunk relative to its state, padded steps left out, over the whole dataset."""
        if self._delta_stats is None:
            delta = to_delta(self._action[self._chunks], self._state)  # [N, H, 7]
            self._delta_stats = numeric_stats(delta[~self._is_pad])
        return {**self.reader.stats, DELTA_ACTION: self._delta_stats}

    @property
    def fps(self) -> int:
        return self.reader.fps

    def __len__(self) -> int:
        return len(self._rows)

    def __getitem__(self, item: int) -> dict[str, Any]:
        if not -len(self) <= item < len(self):
            raise IndexError(f"sample {item} out of range for {len(self)} samples")
        row = int(self._rows[item])
        sample: dict[str, Any] = {}
        for view in self.views:
            frames = self._images[view]
            available = bool(self._masks[view][row])
            if available:
                image = np.array(frames.frame(row))
            else:
                image = np.zeros(frames.frame_shape, dtype=np.uint8)
            sample[image_key(view)] = torch.from_numpy(image)
            sample[image_mask_key(view)] = torch.tensor(available)
        chunk = self._chunks[row]
        sample[OBS_STATE] = torch.from_numpy(self._state[row].copy())
        sample[OBS_PREVIOUS_ACTION] = torch.from_numpy(self._previous_action[row].copy())
        if self._privileged is not None:
            sample[OBS_PRIVILEGED] = torch.from_numpy(self._privileged[row].copy())
        sample[ACTION] = torch.from_numpy(self._action[chunk])
        sample[ACTION_IS_PAD] = torch.from_numpy(self._is_pad[row].copy())
        sample[TASK] = self._prompts[row]
        if self._labels is not None:
            sample[CAMERA_LABELS] = torch.from_numpy(self._labels[row].copy())
        sample[PHASE] = torch.tensor(self._phase[row])
        sample[EPISODE_INDEX] = torch.tensor(self._episode[row])
        sample[FRAME_INDEX] = torch.tensor(self._frame[row])
        return sample

    def _float_column(self, key: str, n: int) -> np.ndarray:
        values = np.ascontiguousarray(self.reader.column(key), dtype=np.float32)
        if len(values) != n:
            raise DatasetError(
                f"{self.reader.root}: column {key!r} has {len(values)} rows, not {n}"
            )
        return values

    def _mask_column(self, view: str, n: int) -> np.ndarray:
        """Per-frame availability: a recorded image-mask column, else all True."""
        key = image_mask_key(view)
        if key in self.reader.data.column_names:
            return self.reader.column(key).astype(bool).reshape(n)
        return np.ones(n, dtype=bool)
