"""`selvla bench data`: collection speed, loader throughput and bytes on disk.

Collects `--episodes` expert episodes per task with the real simulator into a temporary dataset
(64×64, 4 views), then measures the torch loader at batch 64 with a warm frame cache, and the
dataset size per 1000 frames. Also sizes the same camera frames stored three ways (h264, lossless
h264, PNG image features) to justify the default. Writes `results/data_speed.json`.

With `--workers N`, the same collection is timed again with N expert processes (`selvla
collect --workers`), the ratio measured in one run.

Targets (issue 3): 50 episodes × 3 tasks in ≤ 20 min in all; loader ≥ 2,000 samples/s.
"""

import argparse
import io
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from selvla.core.bench import format_table, write_results
from selvla.core.constants import VIEWS
from selvla.data import Dataset, DatasetReader, layout, video
from selvla.data.collect import CollectPlan, collect
from selvla.data.sim_expert import SimExpert
from selvla.data.writer import DatasetWriter, WriterConfig

COLLECT_TARGET_S = 20 * 60 / 150
LOADER_TARGET = 2000


def folder_mb(root: Path) -> float:
    files = [p for p in root.rglob("*") if p.is_file() and layout.CACHE_DIR not in p.parts]
    return sum(p.stat().st_size for p in files) / 2**20


def time_collect(out: Path, episodes: int, image_size: int) -> dict:
    from selvla.sim import TASK_NAMES

    expert_s = 0.0
    run_expert = SimExpert()

    def timed_expert(*args, **kwargs):
        nonlocal expert_s
        start = time.perf_counter()
        episode = run_expert(*args, **kwargs)
        expert_s += time.perf_counter() - start
        return episode

    finalize_s = 0.0
    original_finalize = DatasetWriter.finalize

    def timed_finalize(self, *args, **kwargs):
        nonlocal finalize_s
        start = time.perf_counter()
        result = original_finalize(self, *args, **kwargs)
        finalize_s += time.perf_counter() - start
        return result

    DatasetWriter.finalize = timed_finalize  # type: ignore[method-assign]
    try:
        plan = CollectPlan(tasks=TASK_NAMES, episodes_per_task=episodes)
        config = WriterConfig(image_size=(image_size, image_size))
        report = collect(out, plan, timed_expert, config, overwrite=True, progress=True)
    finally:
        DatasetWriter.finalize = original_finalize  # type: ignore[method-assign]
        run_expert.close()
    failed = sum(len(s) for s in report.failed_seeds.values())
    return {
        "tasks": list(TASK_NAMES),
        "episodes": report.episodes,
        "frames": report.frames,
        "failed_seeds": failed,
        "collect_s": report.seconds,
        "collect_s_per_episode": report.seconds / report.episodes,
        "expert_s_per_episode": expert_s / report.episodes,
        "write_s_per_episode": (report.seconds - expert_s - finalize_s) / report.episodes,
        "finalize_s": finalize_s,
        "projected_150_episodes_min": report.seconds / report.episodes * 150 / 60,
    }


def time_collect_workers(out: Path, episodes: int, image_size: int, workers: int) -> float:
    """Seconds per episode of the same collection run by `workers` expert processes."""
    from selvla.sim import TASK_NAMES

    expert = SimExpert()
    try:
        plan = CollectPlan(tasks=TASK_NAMES, episodes_per_task=episodes)
        config = WriterConfig(image_size=(image_size, image_size))
        report = collect(out, plan, expert, config, overwrite=True, workers=workers)
    finally:
        expert.close()
    return report.seconds / report.episodes


def time_loader(root: Path, batch_size: int, batches: int) -> dict:
    start = time.perf_counter()
    Dataset(root, views=VIEWS, horizon=16)  # decodes every video once into the cache
    cold_s = time.perf_counter() - start
    start = time.perf_counter()
    dataset = Dataset(root, views=VIEWS, horizon=16)
    open_s = time.perf_counter() - start
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=True)
    rates = []
    for _ in range(3):
        seen, start = 0, time.perf_counter()
        for i, batch in enumerate(loader):
            seen += len(batch["task"])
            if i + 1 >= batches:
                break
        rates.append(seen / (time.perf_counter() - start))
    return {
        "loader_samples_per_s": float(np.median(rates)),
        "loader_runs_samples_per_s": rates,
        "loader_batch_size": batch_size,
        "first_open_with_decode_s": cold_s,
        "warm_open_s": open_s,
    }


def storage_comparison(root: Path, episodes: int) -> dict:
    """MB per 1000 frames of the first episodes' cameras stored as h264, lossless h264 and PNG."""
    from PIL import Image

    reader = DatasetReader(root)
    chosen = range(min(episodes, len(reader.episodes)))
    frames = {v: np.concatenate([reader.frames(i, v) for i in chosen]) for v in VIEWS}
    n = len(frames[VIEWS[0]])
    sizes = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("h264", "h264-lossless"):
            total = 0
            for view, array in frames.items():
                path = Path(tmp) / f"{name}-{view}.mp4"
                video.encode_frames(path, array, reader.fps, layout.CODECS[name])
                total += path.stat().st_size
            sizes[f"{name}_camera_mb_per_1000_frames"] = total / 2**20 / n * 1000
    png = 0
    for array in frames.values():
        for frame in array:
            buffer = io.BytesIO()
            Image.fromarray(frame).save(buffer, format="PNG")
            png += buffer.tell()
    sizes["png_image_feature_camera_mb_per_1000_frames"] = png / 2**20 / n * 1000
    sizes["storage_comparison_frames"] = n
    return sizes


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="selvla bench data", description=__doc__)
    parser.add_argument("--episodes", type=int, default=50, help="episodes per task")
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--batches", type=int, default=60, help="batches per loader run")
    parser.add_argument("--keep", help="keep the collected dataset at this path")
    parser.add_argument(
        "--workers",
        type=int,
        nargs="*",
        default=[2],
        help="also time the same collection with this many expert processes (`collect "
        "--workers`); the ratio to one process is measured in this run",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    tmp = Path(tempfile.mkdtemp(prefix="selvla_bench_data_"))
    root = Path(args.keep) if args.keep else tmp / "ds"
    try:
        result = time_collect(root, args.episodes, args.image_size)
        result |= time_loader(root, 64, args.batches)
        result["dataset_mb"] = folder_mb(root)
        result["mb_per_1000_frames"] = result["dataset_mb"] / result["frames"] * 1000
        result |= storage_comparison(root, episodes=6)
        by_workers = {1: result["collect_s_per_episode"]}
        for n in args.workers:
            by_workers[n] = time_collect_workers(tmp / f"w{n}", args.episodes, args.image_size, n)
        result["collect_s_per_episode_by_workers"] = by_workers
        result["collect_speedup_by_workers"] = {n: by_workers[1] / s for n, s in by_workers.items()}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    result["image_size"] = args.image_size
    result["views"] = list(VIEWS)
    result["targets"] = {
        "collect_s_per_episode": COLLECT_TARGET_S,
        "loader_samples_per_s": LOADER_TARGET,
    }
    rows = [
        ["collect_s_per_episode", result["collect_s_per_episode"], f"≤ {COLLECT_TARGET_S:.1f}"],
        ["  expert (sim) s/episode", result["expert_s_per_episode"], ""],
        ["  write (encode) s/episode", result["write_s_per_episode"], ""],
        ["  finalize s (once)", result["finalize_s"], ""],
        ["projected 150 episodes, min", result["projected_150_episodes_min"], "≤ 20"],
        *(
            [f"  {n} workers: s/episode ({by_workers[1] / s:.2f}x)", s, ""]
            for n, s in by_workers.items()
            if n > 1
        ),
        ["loader_samples_per_s (b=64)", result["loader_samples_per_s"], f"≥ {LOADER_TARGET}"],
        ["first open + decode, s", result["first_open_with_decode_s"], ""],
        ["mb_per_1000_frames", result["mb_per_1000_frames"], ""],
        ["  cameras h264", result["h264_camera_mb_per_1000_frames"], ""],
        ["  cameras lossless h264", result["h264-lossless_camera_mb_per_1000_frames"], ""],
        ["  cameras PNG features", result["png_image_feature_camera_mb_per_1000_frames"], ""],
    ]
    print(f"{result['episodes']} episodes, {result['frames']} frames, {args.image_size}px")
    print(format_table(["metric", "value", "target"], rows))
    print(f"wrote {write_results('data_speed', result)}")
    return 0
