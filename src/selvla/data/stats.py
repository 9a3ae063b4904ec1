"""Feature statistics in LeRobot's format: min, max, mean, std, count and q01…q99.

Numeric features get per-dimension statistics of shape [D]; camera features get per-channel
statistics of shape [3, 1, 1] on pixels scaled to [0, 1], as LeRobot computes them. Knows nothing
of files: callers pass arrays and get dicts of arrays (or JSON-able lists) back.
"""

from typing import Any

import numpy as np

from selvla.data.layout import QUANTILES, quantile_name

Stats = dict[str, np.ndarray]
"""One feature's statistics: stat name → array."""


def numeric_stats(values: np.ndarray) -> Stats:
    """values: [N] or [N, D] → stats of shape [D] ([1] for a scalar feature)."""
    if values.ndim == 1:
        values = values[:, None]
    data = values.astype(np.float64)
    stats = {
        "min": data.min(axis=0),
        "max": data.max(axis=0),
        "mean": data.mean(axis=0),
        "std": data.std(axis=0),
        "count": np.array([len(data)]),
    }
    for q, value in zip(QUANTILES, np.quantile(data, QUANTILES, axis=0), strict=True):
        stats[quantile_name(q)] = value
    return stats


def image_stats(frames: np.ndarray) -> Stats:
    """frames: uint8[T, H, W, C] → per-channel stats of shape [C, 1, 1] on pixels / 255.

    Computed from a 256-bin histogram per channel, which for uint8 pixels is exact (quantiles
    equal numpy's linear interpolation) and far faster than sorting every pixel, so every frame
    is used. `count` is the number of frames, as in LeRobot.
    """
    channels = frames.shape[-1]
    pixels = frames.reshape(-1, channels)
    levels = np.arange(256, dtype=np.float64)
    per_channel: dict[str, list[float]] = {name: [] for name in ("min", "max", "mean", "std")}
    per_channel |= {quantile_name(q): [] for q in QUANTILES}
    for c in range(channels):
        histogram = np.bincount(pixels[:, c], minlength=256).astype(np.float64)
        n = histogram.sum()
        present = np.flatnonzero(histogram)
        mean = (histogram @ levels) / n
        per_channel["min"].append(present[0])
        per_channel["max"].append(present[-1])
        per_channel["mean"].append(mean)
        per_channel["std"].append(np.sqrt(max((histogram @ levels**2) / n - mean**2, 0.0)))
        cumulative = np.cumsum(histogram)
        for q in QUANTILES:
            position = q * (n - 1)
            low, high = np.floor(position), np.ceil(position)
            # The k-th smallest pixel (0-based) is the first level whose cumulative count > k.
            value_low = np.searchsorted(cumulative, low, side="right")
            value_high = np.searchsorted(cumulative, high, side="right")
            per_channel[quantile_name(q)].append(
                value_low + (value_high - value_low) * (position - low)
            )
    stats = {
        name: np.asarray(values, dtype=np.float64).reshape(channels, 1, 1) / 255.0
        for name, values in per_channel.items()
    }
    stats["count"] = np.array([len(frames)])
    return stats


def aggregate(per_episode: list[Stats]) -> Stats:
    """Combine per-episode stats of one feature: exact min/max/mean/std, count-weighted quantiles.

    Quantiles of a union are not a function of the parts' quantiles; the count-weighted mean of
    them is the approximation LeRobot uses too. Numeric features use `numeric_stats` on all rows
    instead, which is exact.
    """
    counts = np.array([float(s["count"][0]) for s in per_episode])
    weights = counts / counts.sum()

    def weighted(name: str) -> np.ndarray:
        stacked = np.stack([s[name] for s in per_episode])
        return np.tensordot(weights, stacked, axes=1)

    mean = weighted("mean")
    second_moment = sum(
        w * (s["std"] ** 2 + s["mean"] ** 2) for w, s in zip(weights, per_episode, strict=True)
    )
    result = {
        "min": np.min(np.stack([s["min"] for s in per_episode]), axis=0),
        "max": np.max(np.stack([s["max"] for s in per_episode]), axis=0),
        "mean": mean,
        "std": np.sqrt(np.maximum(second_moment - mean**2, 0.0)),
        "count": np.array([int(counts.sum())]),
    }
    for q in QUANTILES:
        result[quantile_name(q)] = weighted(quantile_name(q))
    return result


def to_json(stats: dict[str, Stats]) -> dict[str, dict[str, Any]]:
    """feature → stat → nested lists, the content of `meta/stats.json`."""
    return {
        feature: {name: np.asarray(value).tolist() for name, value in feature_stats.items()}
        for feature, feature_stats in stats.items()
    }


def from_json(content: dict[str, dict[str, Any]]) -> dict[str, Stats]:
    return {
        feature: {name: np.asarray(value) for name, value in feature_stats.items()}
        for feature, feature_stats in content.items()
    }
