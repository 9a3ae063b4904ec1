"""The figure of the decision map (`results/decision_map.png`): per task, the probe accuracy of
every view at the start of every stage, the stages that decide, and the oracle rule's views.

Knows only the map's JSON layout (`selvla.sim.decisions.task_map`), nothing of the simulator.
"""

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from selvla.core import atomic


def _panel(ax: Any, task: str, entry: dict[str, Any]) -> Any:
    stages = entry["stages"]
    inputs = list(stages[0]["probe_start"])
    accuracy = np.array(
        [
            [np.nan if s["probe_start"][n] is None else s["probe_start"][n] for s in stages]
            for n in inputs
        ]
    )
    image = ax.imshow(accuracy, vmin=0.5, vmax=1.0, cmap="viridis", aspect="auto")
    for j, stage in enumerate(stages):
        oracle = entry["phases"][stage["phase"]]["oracle"]
        for i, name in enumerate(inputs):
            if name in oracle:
                ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="red", lw=1.5))
        goal = stage["goal_mm"]
        label = f"{goal:.0f}" if goal is not None else "-"
        ax.text(j, -0.9, label + (" *" if stage["decides"] else ""), ha="center", fontsize=6)
    ax.set_yticks(range(len(inputs)), inputs, fontsize=7)
    ax.set_xticks(range(len(stages)), [s["phase"][:5] for s in stages], fontsize=6, rotation=60)
    ax.set_ylim(len(inputs) - 0.5, -1.4)
    ax.set_title(
        f"{task}: probe accuracy at each stage's start (red: oracle rule); "
        "top: goal divergence mm (* decides)",
        fontsize=8,
    )
    return image


def write_figure(decision_map: dict[str, Any], path: str | Path) -> Path:
    """Draw every task's panel into one PNG at `path`."""
    tasks = [t for t in decision_map if not t.startswith("_")]
    figure, axes = plt.subplots(len(tasks), 1, figsize=(9, 3.2 * len(tasks)), squeeze=False)
    figure.subplots_adjust(hspace=0.75)
    image = None
    for ax, task in zip(axes[:, 0], tasks, strict=True):
        image = _panel(ax, task, decision_map[task])
    if image is not None:
        figure.colorbar(image, ax=axes[:, 0].tolist(), shrink=0.6, label="held-out accuracy")
    path = Path(path)
    with atomic.atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=130, format="png", bbox_inches="tight")
    plt.close(figure)
    return path
