"""Controlled label noise: random flips and shifted boundaries (how good must a labeler be?).

Shifting moves every boundary between label segments by a uniform random offset in [-S, S]
frames (boundaries that cross collapse the segment between them); flipping then inverts each
(frame, camera) bit with probability P. The noise is a function of (seed, episode index) only, so
a rerun, or a run over a subset of episodes, reproduces it. It works on arrays.
"""

import numpy as np

from selvla.core.errors import InvalidValueError


def perturb_labels(
    labels: np.ndarray, flip: float, shift: int, rng: np.random.Generator
) -> np.ndarray:
    """Noisy copy of labels float32[T, V] in {0, 1}.

    Args:
        labels: the clean labels of one episode.
        flip: probability of inverting each (frame, camera) bit, in [0, 1].
        shift: maximum boundary displacement in frames, ≥ 0.
        rng: the source of randomness.
    """
    if not 0.0 <= flip <= 1.0:
        raise InvalidValueError(f"flip probability must lie in [0, 1], got {flip}")
    if shift < 0:
        raise InvalidValueError(f"shift must be ≥ 0 frames, got {shift}")
    labels = np.asarray(labels, np.float32)
    if labels.ndim != 2:
        raise InvalidValueError(f"labels must be float32[T, V], got {list(labels.shape)}")
    n = len(labels)
    out = labels.copy()
    if shift and n > 1:
        boundaries = np.flatnonzero(np.any(labels[1:] != labels[:-1], axis=1)) + 1
        keep = np.ones(n, bool)
        keep[1:] = np.any(labels[1:] != labels[:-1], axis=1)
        values = labels[keep]  # the label vector of each segment, in order
        moved = boundaries + rng.integers(-shift, shift + 1, size=len(boundaries))
        moved = np.sort(np.clip(moved, 1, n - 1))
        out = values[np.searchsorted(moved, np.arange(n), side="right")]
    if flip:
        mask = rng.random(out.shape) < flip
        out = np.where(mask, 1.0 - out, out).astype(np.float32)
    return out


def episode_rng(seed: int, episode_index: int) -> np.random.Generator:
    """The noise generator of one episode, independent of which other episodes are perturbed."""
    return np.random.default_rng([seed, episode_index])
