"""The paper's attention figure (appendix A) and the episode video with the heat map overlaid.

Owns the key-frame picker (nine frames spread over the phases of an episode), the heat-map
overlay and the drawing: wrist images on top, the router's saliency over them below, the router
weights of the routed views under each frame. Each heat map is scaled to its own maximum (it
shows where the router looks, not how much; the title gives the map's peak in weight units).
Knows nothing of envs or policies; it is given arrays.
"""

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import colormaps
from PIL import Image

from selvla.core import atomic
from selvla.eval.video import annotate, write_video

KEY_FRAMES = 9
COLOURS = {"external": "tab:blue", "thermal": "tab:red", "tactile": "tab:green"}


def _segments(phases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) of each run of one phase, in time order."""
    bounds = np.flatnonzero(phases[1:] != phases[:-1]) + 1
    return np.r_[0, bounds], np.r_[bounds, len(phases)]


def pick_key_frames(phases: np.ndarray | list[str], count: int = KEY_FRAMES) -> np.ndarray:
    """Indices (sorted, distinct) of `count` frames spread over the phases of an episode.

    Every distinct phase gets a frame first (in its longest run; the longest phases first if
    there are more phases than frames), then the remaining frames go one by one to the run with
    the most frames per pick, and a run's picks sit at even spacing inside it. An episode of
    at most `count` frames gives all of them.
    """
    phases = np.asarray(phases)
    if len(phases) <= count:
        return np.arange(len(phases))
    starts, ends = _segments(phases)
    lengths = ends - starts
    picks = np.zeros(len(starts), dtype=int)
    longest: dict[str, int] = {}
    for s in np.argsort(-lengths, kind="stable"):
        longest.setdefault(str(phases[starts[s]]), int(s))
    for s in list(longest.values())[:count]:
        picks[s] = 1
    while picks.sum() < count:
        room = np.where(picks < lengths, lengths / (picks + 1), -1.0)
        picks[int(np.argmax(room))] += 1
    frames = [
        starts[s] + ((np.arange(n) + 0.5) * lengths[s] / n).astype(int)
        for s, n in enumerate(picks)
        if n
    ]
    return np.sort(np.concatenate(frames))


def overlay(image: np.ndarray, heat: np.ndarray, alpha: float = 0.55, scale: int = 4) -> np.ndarray:
    """uint8 [H·scale, W·scale, 3]: a heat map [H, W] (scaled to its maximum, jet) over the
    image in grey."""
    peak = float(heat.max())
    normalized = heat / peak if peak > 0 else np.zeros_like(heat)
    colour = colormaps["jet"](normalized)[..., :3] * 255
    grey = image.astype(np.float32).mean(-1, keepdims=True)
    blend = (1 - alpha) * grey + alpha * colour
    size = (image.shape[1] * scale, image.shape[0] * scale)
    return np.asarray(Image.fromarray(blend.clip(0, 255).astype(np.uint8)).resize(size))


def _weight_bars(ax, weights: np.ndarray, oracle: np.ndarray, views: tuple[str, ...]) -> None:
    x = np.arange(len(views))
    ax.bar(x, weights, color=[COLOURS.get(v, "0.5") for v in views])
    ax.bar(x, oracle, fill=False, edgecolor="k", lw=0.8, ls="--")
    ax.set_ylim(0, 1.05)
    ax.set_xticks(x, [v[:4] for v in views], fontsize=7)
    ax.tick_params(axis="y", labelsize=6)


def plot_key_frames(
    images: list[np.ndarray],
    heats: list[np.ndarray],
    weights: list[np.ndarray],
    oracle: list[np.ndarray],
    labels: list[str],
    views: tuple[str, ...],
    path: Path,
    title: str,
) -> Path:
    """The figure: one column per key frame; image [H, W, 3], its heat map [H, W], its router
    weights [K-1] (bars; the oracle labels dashed) and a label (phase, step)."""
    columns = len(images)
    fig, axes = plt.subplots(
        3, columns, figsize=(1.9 * columns, 5.2), squeeze=False,
        gridspec_kw={"height_ratios": [1, 1, 0.55]},
    )  # fmt: skip
    for c in range(columns):
        axes[0, c].imshow(images[c], interpolation="nearest")
        axes[0, c].set_title(labels[c], fontsize=8)
        axes[1, c].imshow(overlay(images[c], heats[c]))
        axes[1, c].set_title(f"peak {float(heats[c].max()):.2g}", fontsize=7)
        for r in (0, 1):
            axes[r, c].set_axis_off()
        _weight_bars(axes[2, c], weights[c], oracle[c], views)
    axes[0, 0].text(-0.15, 0.5, "wrist", transform=axes[0, 0].transAxes, rotation=90, va="center")
    axes[1, 0].text(
        -0.15, 0.5, "saliency", transform=axes[1, 0].transAxes, rotation=90, va="center"
    )
    fig.suptitle(f"{title}\nbars: router weights; dashed: oracle camera labels", fontsize=9)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=110)
    plt.close(fig)
    return path


def write_overlay_video(
    images: list[np.ndarray],
    heats: list[np.ndarray],
    weights: list[np.ndarray],
    oracle: list[np.ndarray],
    captions: list[str],
    path: Path,
    fps: int,
) -> Path:
    """The episode as a video: the wrist image beside its heat map, the router weights (bars)
    and the oracle labels (outlines) under them, a caption per frame."""
    frames = []
    for image, heat, w, o, caption in zip(images, heats, weights, oracle, captions, strict=True):
        heat_image = overlay(image, heat, scale=1)
        frames.append(annotate({"wrist": image, "saliency": heat_image}, w, o, caption, scale=4))
    return write_video(path, frames, fps=fps)


def _overall(overlap: dict[str, Any], region: str) -> float | None:
    """Lift of `region` over every frame of a per-phase summary (frame-weighted)."""
    cells = [regions[region] for regions in overlap.values() if region in regions]
    frames = sum(c["frames"] for c in cells)
    if not frames:
        return None
    mass = sum(c["mass"] * c["frames"] for c in cells) / frames
    area = sum(c["area"] * c["frames"] for c in cells) / frames
    return mass / area if area > 0 else None


def plot_scene_overlap(runs: dict[str, Any], path: Path, title: str) -> Path:
    """One row per task. Left: per phase, each run's saliency mass on the task-relevant
    geometry (bars) against the share of the image it covers (dots). Right: each region's
    lift (mass share / area share, all frames), log scale, 1 = no preference."""
    tasks = list(dict.fromkeys(t for run in runs.values() for t in run["tasks"]))
    fig, axes = plt.subplots(len(tasks), 2, figsize=(13, 3.0 * len(tasks)), squeeze=False,
                             gridspec_kw={"width_ratios": [2.2, 1]})  # fmt: skip
    width = 0.8 / max(1, len(runs))
    for r, task in enumerate(tasks):
        left, right = axes[r]
        for i, (label, run) in enumerate(runs.items()):
            overlap = run["tasks"].get(task, {}).get("scene_overlap", {})
            phases = [p for p, regions in overlap.items() if "relevant" in regions]
            x = np.arange(len(phases)) + (i - (len(runs) - 1) / 2) * width
            mass = [overlap[p]["relevant"]["mass"] for p in phases]
            area = [overlap[p]["relevant"]["area"] for p in phases]
            left.bar(x, mass, width, label=f"{label}: mass", color=f"C{i}")
            left.plot(x, area, "k.", ms=6, label="area" if i == 0 else None)
            left.set_xticks(np.arange(len(phases)), phases, fontsize=7, rotation=20)
            regions = [k for k in next(iter(overlap.values()), {}) if k != "relevant"]
            lifts = [_overall(overlap, k) or np.nan for k in regions]
            right.bar(np.arange(len(regions)) + (i - (len(runs) - 1) / 2) * width, lifts, width,
                      color=f"C{i}")  # fmt: skip
            right.set_xticks(np.arange(len(regions)), regions, fontsize=7, rotation=20)
        left.set_ylabel(f"{task}\nshare", fontsize=8)
        left.set_ylim(0, None)
        right.axhline(1.0, color="k", lw=0.7, ls=":")
        right.set_yscale("log")
        right.set_ylabel("lift (mass / area)", fontsize=8)
        if r == 0:
            left.legend(fontsize=7, loc="upper right")
            left.set_title("saliency mass on task-relevant geometry vs its image area", fontsize=9)
            right.set_title("lift per region", fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path
