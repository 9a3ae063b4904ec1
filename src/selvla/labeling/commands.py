"""What each `selvla label` sub-command does to a dataset folder: run, compare, perturb, prompt.

These functions are the library side of the CLI (tests and notebooks call them too). They read
with `selvla.data.DatasetReader`, write with `selvla.data.add_label_source`, and put the run's
cache, report and resolved config under `<dataset>/meta/selvla_labeling/<source>/`.
"""

import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from selvla.core import atomic
from selvla.core.constants import PHASE, camera_label_key
from selvla.core.errors import DatasetError, InvalidValueError, check_name
from selvla.labeling.backend import LabelBackend
from selvla.labeling.cache import ChunkCache
from selvla.labeling.metrics import compare_labels
from selvla.labeling.oracle_backend import OracleBackend
from selvla.labeling.perturb import episode_rng, perturb_labels
from selvla.labeling.pipeline import (
    ChunkLabeler,
    EpisodeLabels,
    LabelConfig,
    LabelingError,
    check_failures,
    label_episodes,
    summarise,
)
from selvla.labeling.workflow import Workflow, builtin_names, builtin_workflow, load_workflow

RUNS_DIR = "meta/selvla_labeling"


def run_dir(dataset: Path, source: str) -> Path:
    """Where a labeling run into `source` keeps its cache, report and config."""
    return Path(dataset) / RUNS_DIR / source


def open_reader(dataset: str | Path) -> Any:
    from selvla.data import DatasetReader  # the data part loads torch; only when needed

    return DatasetReader(dataset)


def resolve_workflows(reader: Any, paths: list[str] | None) -> dict[str, Workflow]:
    """Workflows for every task of the dataset: from `paths` if given, else the shipped ones."""
    tasks = {e.task_name for e in reader.episodes}
    if paths:
        workflows = {wf.task: wf for wf in (load_workflow(p) for p in paths)}
    else:
        shipped = builtin_names()
        for task in sorted(tasks):
            if task not in shipped:
                raise InvalidValueError(
                    f"dataset task {task!r} has no shipped workflow (shipped: "
                    f"{', '.join(shipped)}); pass --workflow FILE.yaml, written like "
                    "selvla/labeling/workflows/battery_sorting.yaml"
                )
        workflows = {name: builtin_workflow(name) for name in tasks}
    if len(workflows) > 1:
        for task in sorted(tasks):
            check_name("workflow for dataset task", task, workflows)
    return workflows


def dataset_labels(reader: Any, source: str) -> dict[int, np.ndarray]:
    """episode index → float32[T, V] labels of a source present in the dataset."""
    check_name("label source", source, reader.label_sources)
    key = camera_label_key(source)
    return {e.index: np.asarray(reader.column(key, e.index), np.float32) for e in reader.episodes}


def make_oracle(reader: Any, workflows: dict[str, Workflow]) -> OracleBackend:
    if PHASE not in reader.data.column_names:
        raise DatasetError(f"{reader.root}: no {PHASE} column, so no oracle to answer from")
    return OracleBackend(lambda e: reader.column(PHASE, e), workflows)


def label_dataset(
    dataset: str | Path,
    backend: LabelBackend,
    config: LabelConfig,
    workflows: list[str] | None = None,
    source: str = "vlm",
    overwrite: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Label every episode, write `annotation.cameras.<source>`, return the run report.

    Raises `LabelingError` (writing nothing) when more than `config.max_failed_fraction` of
    the chunks have no valid answer; a rerun resumes from the cache.
    """
    started = time.perf_counter()
    reader = open_reader(dataset)
    if source in reader.label_sources and not overwrite:
        raise DatasetError(
            f"{reader.root}: label source {source!r} exists; pass --overwrite to replace it"
        )
    resolved = resolve_workflows(reader, workflows)
    out = run_dir(reader.root, source)
    atomic.write_json(
        out / "config.json",
        {
            "backend": backend.name,
            "model": backend.model,
            "source": source,
            "label": config.to_json(),
            "workflows": {task: wf.to_dict() for task, wf in resolved.items()},
        },
    )
    backend.preflight()
    cache = ChunkCache(out / "cache.jsonl")
    labeler = ChunkLabeler(backend, resolved, config, cache)
    bar = tqdm(total=len(reader.episodes), desc=f"label {source}", unit="ep", disable=not progress)
    results: list[EpisodeLabels] = label_episodes(
        reader, labeler, on_episode=lambda _: bar.update(1)
    )
    bar.close()
    summary = summarise(results)
    report: dict[str, Any] = {
        "dataset": str(reader.root),
        "source": source,
        "backend": backend.name,
        "model": backend.model,
        "cache": str(cache.path),
        **summary,
    }
    try:
        check_failures(
            summary,
            config.max_failed_fraction,
            f"Report: {out / 'report.json'}; a rerun resumes from {cache.path}",
        )
    except LabelingError:
        report["written"] = False
        atomic.write_json(out / "report.json", report)
        raise
    from selvla.data import add_label_source

    labels = {r.index: r.labels for r in results}
    add_label_source(reader.root, source, labels, overwrite=overwrite)
    if PHASE in reader.data.column_names:
        truth = {r.index: reader.column(PHASE, r.index) for r in results}
        frames = sum(len(t) for t in truth.values())
        hits = sum(int((truth[r.index] == r.phases).sum()) for r in results)
        report["phase_frame_accuracy"] = hits / frames if frames else None
    for reference in ("oracle",):
        if reference in reader.label_sources and reference != source:
            reference_labels = dataset_labels(reader, reference)
            report[f"vs_{reference}"] = compare_labels(reference_labels, labels, fps=reader.fps)
    report["written"] = True
    report["wall_s"] = round(time.perf_counter() - started, 3)
    atomic.write_json(out / "report.json", report)
    return report


def compare_sources(dataset: str | Path, ref: str, hyp: str) -> dict[str, Any]:
    """`selvla label compare`: quality of label source `hyp` against `ref`."""
    reader = open_reader(dataset)
    for name in (ref, hyp):
        check_name("label source", name, reader.label_sources)
    result = compare_labels(
        dataset_labels(reader, ref), dataset_labels(reader, hyp), fps=reader.fps
    )
    return {"ref": ref, "hyp": hyp, **result}


def perturb_source(
    dataset: str | Path,
    source: str,
    out: str,
    flip: float,
    shift_s: float,
    seed: int = 0,
    overwrite: bool = False,
) -> dict[str, Any]:
    """`selvla label perturb`: write `annotation.cameras.<out>` = noisy copy of `source`."""
    if shift_s < 0:
        raise InvalidValueError(f"--shift must be ≥ 0 seconds, got {shift_s}")
    if out == source:
        raise InvalidValueError(f"--out {out!r} must differ from --source")
    reader = open_reader(dataset)
    clean = dataset_labels(reader, source)
    if out in reader.label_sources and not overwrite:
        raise DatasetError(f"{reader.root}: label source {out!r} exists; pass --overwrite")
    shift = round(shift_s * reader.fps)
    noisy = {e: perturb_labels(x, flip, shift, episode_rng(seed, e)) for e, x in clean.items()}
    from selvla.data import add_label_source

    add_label_source(reader.root, out, noisy, overwrite=overwrite)
    result = compare_labels(clean, noisy, fps=reader.fps)
    record = {
        "source": source,
        "out": out,
        "flip": flip,
        "shift_s": shift_s,
        "shift_frames": shift,
        "seed": seed,
        "vs_source": result,
    }
    atomic.write_json(run_dir(reader.root, out) / "perturb.json", record)
    return record


def chunk_prompt(
    dataset: str | Path,
    episode: int,
    chunk_index: int,
    workflows: list[str] | None = None,
    template_dir: Path | None = None,
    save_images: Path | None = None,
    config: LabelConfig | None = None,
) -> tuple[str, str]:
    """`selvla label prompt`: the (system, user) text of one chunk, with an empty history."""
    from selvla.core.constants import OBS_STATE
    from selvla.labeling.chunking import build_chunk_inputs
    from selvla.labeling.pipeline import workflow_for
    from selvla.labeling.prompt import PromptBuilder

    config = config or LabelConfig(template_dir=template_dir)
    reader = open_reader(dataset)
    meta = reader.episode(episode)
    workflow = workflow_for(meta.task_name, resolve_workflows(reader, workflows))
    frames = {v: reader.frames(episode, v) for v in config.chunking.views}
    state = reader.column(OBS_STATE, episode)
    chunks = build_chunk_inputs(
        episode, meta.length, state[:, config.gripper_index], config.chunking, frames
    )
    if not 0 <= chunk_index < len(chunks):
        raise InvalidValueError(
            f"episode {episode} has chunks 0..{len(chunks) - 1}, got --chunk-index {chunk_index}"
        )
    chunk = chunks[chunk_index]
    if save_images is not None:
        for frame, jpeg in zip(chunk.frames, chunk.images, strict=True):
            atomic.write_bytes(Path(save_images) / f"ep{episode:04d}_frame{frame:04d}.jpg", jpeg)
    builder = PromptBuilder(workflow, config.chunking.views, config.template_dir, reader.fps)
    return builder.render(chunk, meta.prompt, [])
