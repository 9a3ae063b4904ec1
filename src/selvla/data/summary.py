"""What `selvla data info` prints: episodes, frames, views, label sources, per-task counts, and
the scale the policy's normaliser gives each state and action dimension (floored or not).

Reads only metadata and the data table (no video decoding), so it is instant on any size.
"""

from collections import Counter
from typing import Any

from selvla.core.constants import image_key
from selvla.data.normalizer import scale_report
from selvla.data.reader import DatasetReader


def scales(reader: DatasetReader) -> list[dict[str, Any]]:
    """`scale_report` of the dataset's stats under the policy's default modes and floors, one
    JSON-able row per feature dimension, named as the dataset names it."""
    rows = []
    for row in scale_report(reader.stats):
        names = reader.features.get(row.feature, {}).get("names") or []
        name = names[row.dim] if row.dim < len(names) else str(row.dim)
        rows.append(
            {
                "feature": row.feature,
                "name": name,
                "mode": row.mode,
                "data_scale": row.data_scale,
                "floor": row.floor,
                "floored": row.floored,
            }
        )
    return rows


def summary(reader: DatasetReader) -> dict[str, Any]:
    """A JSON-able description of the dataset."""
    per_task: Counter[str] = Counter()
    frames: Counter[str] = Counter()
    for episode in reader.episodes:
        per_task[episode.task_name] += 1
        frames[episode.task_name] += episode.length
    shapes = {view: reader.features[image_key(view)]["shape"] for view in reader.views}
    codecs = {
        view: reader.features[image_key(view)].get("info", {}).get("video.codec", "image")
        for view in reader.views
    }
    return {
        "path": str(reader.root),
        "codebase_version": reader.info["codebase_version"],
        "fps": reader.fps,
        "episodes": len(reader.episodes),
        "frames": reader.num_frames,
        "seconds": reader.num_frames / reader.fps,
        "views": {view: {"shape": shapes[view], "codec": codecs[view]} for view in reader.views},
        "label_sources": list(reader.label_sources),
        "tasks": {task: {"episodes": per_task[task], "frames": frames[task]} for task in per_task},
        "prompts": reader.tasks,
        "scales": scales(reader),
    }


def format_summary(info: dict[str, Any]) -> str:
    lines = [
        f"dataset      {info['path']}  (LeRobot {info['codebase_version']}, {info['fps']} fps)",
        f"episodes     {info['episodes']}",
        f"frames       {info['frames']}  ({info['seconds']:.1f} s)",
        "views        "
        + ", ".join(
            f"{view} {'×'.join(map(str, v['shape'][:2]))} {v['codec']}"
            for view, v in info["views"].items()
        ),
        f"label srcs   {', '.join(info['label_sources']) or '(none)'}",
        "per task",
    ]
    width = max((len(t) for t in info["tasks"]), default=0)
    for task, counts in info["tasks"].items():
        lines.append(
            f"  {task:<{width}}  {counts['episodes']:>5} episodes  {counts['frames']:>7} frames"
        )
    lines.append(
        "scales       policy normaliser, raw units (→ floor where the data spread is below it)"
    )
    features = dict.fromkeys(row["feature"] for row in info["scales"])
    for feature in features:
        rows = [row for row in info["scales"] if row["feature"] == feature]
        cells = [
            f"{row['name']} {row['data_scale']:.2g}"
            + (f" → {row['floor']:g}" if row["floored"] else "")
            for row in rows
        ]
        lines.append(f"  {feature} ({rows[0]['mode']}): " + ", ".join(cells))
    return "\n".join(lines)
