"""`selvla bench label`: what the labeling pipeline costs without a VLM, and the oracle end to end.

Writes `results/label_speed.json` with two measurements:
- overhead: frames → ready requests (chunk bounds, K samples, views tiled, JPEG encoding, prompt
  rendering with a 3-chunk history, schema, prompt hash), in chunks/s, for 64 px frames as
  recorded and upscaled to 448 px high (what a VLM would be sent); frames come decoded already.
- oracle end to end on a dataset (default: the 150-episode simulator dataset, `--dataset`): a
  fresh `selvla label run --backend oracle` (read, chunk, answer, validate, decode, write, report)
  in seconds, for T = 30, for a stride of 10 and with a phase asked per image, with the labels'
  agreement with the per-frame oracle: the ceiling that chunked labeling puts on any VLM.
"""

import argparse
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from selvla.core.bench import format_table, write_results
from selvla.core.constants import FPS
from selvla.labeling.cache import ChunkCache
from selvla.labeling.chunking import ChunkConfig, build_chunk_inputs
from selvla.labeling.pipeline import ChunkLabeler, LabelConfig
from selvla.labeling.prompt import HistoryEntry
from selvla.labeling.workflow import builtin_workflow


class NoBackend:
    name, model, needs_images, max_concurrency = "none", "none", True, 1

    def preflight(self) -> None:
        return None

    def complete(self, request: Any) -> str:
        raise NotImplementedError


def overhead(
    episodes: list[dict[str, np.ndarray]], config: ChunkConfig, repeats: int
) -> dict[str, Any]:
    """Chunks/s from decoded frames to rendered requests over `episodes`, best of `repeats`."""
    workflow = builtin_workflow("battery_sorting")
    labeler = ChunkLabeler(
        NoBackend(),
        {workflow.task: workflow},
        LabelConfig(chunking=config),
        ChunkCache(Path("/nonexistent/never-written.jsonl")),
    )
    history = [
        HistoryEntry(i, 30 * i, 30 * i + 30, "approaching", "moving left " * 4) for i in range(3)
    ]
    best_total, best_images = np.inf, np.inf
    chunks, jpeg_bytes = 0, 0.0
    for _ in range(repeats):
        total = images = 0.0
        chunks, size = 0, 0
        for e, frames in enumerate(episodes):
            length = len(next(iter(frames.values())))
            start = time.perf_counter()
            inputs = build_chunk_inputs(e, length, np.linspace(0, 1, length), config, frames)
            images_done = time.perf_counter()
            for chunk in inputs:
                labeler.request(workflow, chunk, "Put the normal battery on the conveyor.", history)
            total += time.perf_counter() - start
            images += images_done - start
            chunks += len(inputs)
            size += sum(len(j) for c in inputs for j in c.images)
        jpeg_bytes = size / chunks
        best_total, best_images = min(best_total, total), min(best_images, images)
    return {
        "episodes": len(episodes),
        "chunks": chunks,
        "chunks_per_s": chunks / best_total,
        "ms_per_chunk": 1000 * best_total / chunks,
        "ms_per_chunk_images": 1000 * best_images / chunks,
        "ms_per_chunk_prompt": 1000 * (best_total - best_images) / chunks,
        "image_height": config.image_height,
        "jpeg_bytes_per_chunk": jpeg_bytes,
    }


def oracle_run(dataset: Path, config: LabelConfig, source: str) -> dict[str, Any]:
    from selvla.labeling import commands

    shutil.rmtree(commands.run_dir(dataset, source), ignore_errors=True)  # fresh, not resumed
    reader = commands.open_reader(dataset)
    start = time.perf_counter()
    backend = commands.make_oracle(reader, commands.resolve_workflows(reader, None))
    report = commands.label_dataset(
        dataset, backend, config, source=source, overwrite=True, progress=False
    )
    seconds = time.perf_counter() - start
    vs = report["vs_oracle"]
    return {
        "seconds": seconds,
        "episodes": report["episodes"],
        "frames": report["frames"],
        "chunks": report["chunks"],
        "phase_disagreements": report["phase_disagreements"],
        "phase_frame_accuracy": report["phase_frame_accuracy"],
        "camera_frame_accuracy": vs["frame_accuracy"],
        "camera_f1": {v: m["f1"] for v, m in vs["cameras"].items()},
        "boundary_error_s_mean": vs["boundary_error_s"]["mean"],
        "order_violations": vs["order_violations"],
    }


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="selvla bench label", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--dataset",
        type=Path,
        help="the 150-episode dataset (selvla collect --task all --episodes 50)",
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=12, help="episodes timed for overhead")
    args = parser.parse_args(argv)

    rng = np.random.default_rng(0)
    views = ("wrist", "external")
    if args.dataset:
        from selvla.labeling import commands

        reader = commands.open_reader(args.dataset)
        picks = range(0, len(reader.episodes), max(1, len(reader.episodes) // args.episodes))
        episodes = [
            {v: np.ascontiguousarray(reader.frames(e, v)) for v in views}
            for e in list(picks)[: args.episodes]
        ]
    else:
        episodes = [
            {v: rng.integers(0, 255, (150, 64, 64, 3), dtype=np.uint8) for v in views}
            for _ in range(args.episodes)
        ]
    payload: dict[str, Any] = {"overhead": {}, "frames_source": str(args.dataset or "random 64x64")}
    rows = []
    for height in (None, 448):
        result = overhead(episodes, ChunkConfig(image_height=height), args.repeats)
        name = f"{height or 64} px"
        payload["overhead"][name] = result
        rows.append(
            [
                f"overhead, {name}",
                result["chunks_per_s"],
                result["ms_per_chunk_images"],
                result["ms_per_chunk_prompt"],
            ]
        )
    print(format_table(["frames → ready requests", "chunks/s", "ms images", "ms prompt"], rows))

    if args.dataset:
        runs = {
            "T30": LabelConfig(),
            "T30_stride10": LabelConfig(chunking=ChunkConfig(stride=10)),
            "T30_per_image": LabelConfig(per_image_phases=True),
        }
        payload["oracle_end_to_end"] = {}
        rows = []
        for name, config in runs.items():
            result = oracle_run(args.dataset, config, f"bench_{name.lower()}")
            payload["oracle_end_to_end"][name] = result
            rows.append(
                [
                    name,
                    result["episodes"],
                    result["chunks"],
                    result["seconds"],
                    result["phase_frame_accuracy"],
                    result["camera_frame_accuracy"],
                    result["boundary_error_s_mean"],
                ]
            )
        print()
        print(
            format_table(
                [
                    "oracle run",
                    "episodes",
                    "chunks",
                    "seconds",
                    "phase acc",
                    "camera acc",
                    "boundary s",
                ],
                rows,
            )
        )
        payload["fps"] = FPS
    path = write_results("label_speed", payload)
    print(f"\nwrote {path}")
    return 0
