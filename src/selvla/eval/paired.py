"""Paired comparison of two policies evaluated on the same seeds.

Every policy meets the same evaluation layouts (seed by seed), so the difference of two success
rates is best judged trial by trial: the per-seed difference removes the layout's own
difficulty, which unpaired intervals (Wilson per policy) leave in. Knows nothing else.
"""

from collections.abc import Mapping

import numpy as np

from selvla.core.errors import InvalidValueError


def paired_difference(
    ours: Mapping[str, float],
    theirs: Mapping[str, float],
    resamples: int = 10_000,
    seed: int = 0,
) -> dict[str, float | int | list[float]]:
    """Mean of `ours[k] - theirs[k]` over the shared trial keys, with a percentile bootstrap
    95% interval (trials resampled with replacement).

    ours, theirs: trial key (e.g. "task/seed") → that trial's score (e.g. the share of its
    sub-tasks done). Both must hold exactly the same keys.
    Returns {"mean", "ci95": [low, high], "trials"}.
    """
    if set(ours) != set(theirs):
        only = sorted(set(ours) ^ set(theirs))
        raise InvalidValueError(f"paired trials must match; not in both: {only[:5]}")
    if not ours:
        raise InvalidValueError("paired_difference needs at least one trial")
    keys = sorted(ours)
    diff = np.array([ours[k] - theirs[k] for k in keys], dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = diff[rng.integers(0, len(diff), (resamples, len(diff)))].mean(axis=1)
    low, high = np.quantile(means, [0.025, 0.975])
    return {"mean": float(diff.mean()), "ci95": [float(low), float(high)], "trials": len(diff)}
