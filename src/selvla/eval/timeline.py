"""Router-timeline plots: per-step router weights against the oracle labels and the phase.

Owns only the figure (matplotlib, Agg backend, so it runs headless). Knows nothing of envs or
policies; it is given arrays.
"""

from pathlib import Path
from typing import TypedDict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from selvla.core import atomic
from selvla.core.constants import FPS, PHASES, ROUTED_VIEWS

COLOURS = {"external": "tab:blue", "thermal": "tab:red", "tactile": "tab:green"}


class TimelineEpisode(TypedDict):
    """One logged episode as `plot_timelines` reads it."""

    weights: np.ndarray  # [T, V-1] router weights (NaN where the policy has no router)
    oracle: np.ndarray  # [T, V-1] in {0, 1}
    phase: np.ndarray  # [T] indices into PHASES
    seed: int


def plot_timelines(
    episodes: list[TimelineEpisode],
    path: Path,
    *,
    title: str,
    views: tuple[str, ...] = ROUTED_VIEWS,
) -> Path:
    """One row per episode: router weight of each routed view (lines) over the oracle labels
    (shaded), with the phase changes marked; the x axis in seconds.

    Each episode dict holds "weights" [T, V-1] (NaN where the policy has no router), "oracle"
    [T, V-1] in {0, 1}, "phase" [T] indices into PHASES, and "seed".
    """
    rows = max(1, len(episodes))
    fig, axes = plt.subplots(
        rows, len(views), figsize=(3.2 * len(views), 1.9 * rows), squeeze=False, sharex="row"
    )
    for r, episode in enumerate(episodes):
        t = np.arange(len(episode["oracle"])) / FPS
        changes = np.flatnonzero(np.diff(episode["phase"])) + 1
        for c, view in enumerate(views):
            ax = axes[r, c]
            ax.fill_between(
                t, 0, episode["oracle"][:, c], step="post", color="0.85", label="oracle"
            )
            weights = episode["weights"][:, c]
            if np.isfinite(weights).any():
                ax.plot(t, weights, color=COLOURS.get(view, "k"), lw=1.2, label="router")
            for k in changes:
                ax.axvline(t[k], color="0.5", lw=0.5, ls=":")
            ax.set_ylim(-0.05, 1.05)
            if r == 0:
                ax.set_title(view, fontsize=9)
            if c == 0:
                ax.set_ylabel(f"seed {int(episode['seed'])}", fontsize=8)
            if r == rows - 1:
                ax.set_xlabel("time [s]", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0, -1].legend(fontsize=7, loc="upper right")
    if episodes:
        # The phase sequence of the first episode, once: per-axes text would widen the layout.
        first = episodes[0]["phase"]
        starts = [0, *(np.flatnonzero(np.diff(first)) + 1)] if len(first) else []
        title += "\n" + " → ".join(PHASES[int(first[k])] for k in starts)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path
