"""The one training loop for every preset, on Hugging Face Accelerate.

Owns the run folder (resolved config, metrics log, checkpoints, exported policy), the optimizer,
the schedule, gradient clipping, EMA and exact resume. Knows the policy only through
`compute_loss(batch) -> (loss, metrics)` and `save_pretrained(dir)`, and the dataset only as a
torch Dataset with `stats`. The same code runs on one CPU and under `accelerate launch` on
several GPUs: the sampler shards by process, gradients sync through the prepared module.
"""

import dataclasses
import json
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, cast

import torch
from accelerate import Accelerator
from accelerate.utils import set_seed
from torch import nn
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from selvla.core import atomic
from selvla.core.constants import image_key
from selvla.core.errors import CheckpointError, DatasetError, InvalidValueError
from selvla.core.versioned import VERSION_KEY, read_versioned_json
from selvla.train import checkpoint
from selvla.train.config import TrainConfig
from selvla.train.ema import EMA
from selvla.train.sampler import ResumableSampler
from selvla.train.schedule import make_scheduler

if TYPE_CHECKING:
    # Only for annotations: importing the model at module load would pull in the whole stack.
    from selvla.model import Policy

RUN_FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
LOG_FILE = "log.jsonl"
POLICY_DIR = "policy"
"""The exported policy (EMA weights when EMA is on) that `selvla eval --run` loads."""

DatasetBuilder = Callable[[TrainConfig, Path], Any]
PolicyBuilder = Callable[[TrainConfig, dict[str, Any]], nn.Module]


class TrainablePolicy(Protocol):
    """What the loop calls on the policy besides nn.Module's own methods.

    `compute_loss(batch)`: batch is a collated `selvla.data.Dataset` sample dict (images
    uint8 [B, S, S, 3] per view, state [B, 7], action [B, H, 7], action_is_pad [B, H], ...);
    returns (the scalar loss to backpropagate, float metrics for the log).
    """

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]: ...

    def save_pretrained(self, directory: str | Path) -> Path: ...


def check_dataset(config: TrainConfig, data_path: Path) -> dict[str, Any]:
    """Fail before any work if the dataset is missing or lacks the requested label source.

    Returns what the run folder records about the data (episodes, label sources, seeds).
    """
    if not data_path.exists():
        raise DatasetError(f"dataset {data_path} does not exist; record one with `selvla collect`")
    from selvla.data import DatasetReader

    reader = DatasetReader(data_path)
    policy_config = config.policy_config()
    for view in policy_config.views:
        if view not in reader.views:
            raise DatasetError(
                f"dataset {data_path} lacks view {view!r} that policy {config.policy!r} reads; "
                f"it has: {', '.join(reader.views)}"
            )
        shape = reader.features[image_key(view)]["shape"]
        if tuple(shape[:2]) != (policy_config.dims.image_size,) * 2:
            raise DatasetError(
                f"dataset {data_path} has {view} images of {shape[0]}x{shape[1]} px, model size "
                f"{config.size!r} expects {policy_config.dims.image_size}x"
                f"{policy_config.dims.image_size}; collect with --image-size "
                f"{policy_config.dims.image_size} or choose another --size"
            )
    sources = list(reader.label_sources)
    if config.label_source is not None and config.label_source not in sources:
        raise DatasetError(
            f"dataset {data_path} has no label source {config.label_source!r} "
            f"(annotation.cameras.{config.label_source}) needed by labels={config.labels!r}; "
            f"it has: {', '.join(sources) or 'none'}. Add it with `selvla label`, or train with "
            "--labels no_labels"
        )
    episodes = list(reader.episodes)
    return {
        "path": str(data_path),
        "episodes": len(episodes),
        "label_sources": sources,
        "tasks": sorted({e.task_name for e in episodes}),
        "seeds": sorted({int(e.seed) for e in episodes}),
    }


def default_dataset(config: TrainConfig, data_path: Path) -> Any:
    from selvla.data import Dataset

    views = config.policy_config().views
    return Dataset(data_path, views=views, horizon=config.horizon, labels=config.label_source)


def default_policy(config: TrainConfig, stats: dict[str, Any]) -> nn.Module:
    from selvla.core.constants import ACTION, OBS_STATE
    from selvla.data.normalizer import Normalizer
    from selvla.model import Policy

    normalizer = Normalizer.from_stats(stats, modes={OBS_STATE: "mean_std", ACTION: "quantile"})
    return Policy(config.policy_config(), normalizer)


def load_base_policy(policy: nn.Module, base_run: Path) -> dict[str, int]:
    """Copy the weights `policy` shares with `base_run`'s policy (paper III-A: the routed
    policy starts from the base VLA; router, gates and fusion start fresh)."""
    from selvla.model import Policy, load_base_weights

    base_dir = base_run / POLICY_DIR
    if not base_dir.exists():
        raise CheckpointError(f"--init-from {base_run}: no exported policy at {base_dir}")
    # --init-from only makes sense for the real Policy (default_policy builds it).
    report = load_base_weights(cast(Policy, policy), Policy.from_pretrained(base_dir))
    return {key: len(names) for key, names in report.items()}


class _LossModule(nn.Module):
    """Routes `forward` to `compute_loss`, so that DDP's gradient sync (hooked on forward) works."""

    def __init__(self, policy: nn.Module) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        # nn.Module types submodule attributes as `Tensor | Module`; the policy's contract is the
        # protocol above.
        return cast(TrainablePolicy, self.policy).compute_loss(batch)


@dataclass
class TrainResult:
    run_dir: Path
    steps: int
    metrics: dict[str, float]
    seconds: float


def _to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def _float(value: Any) -> float:
    return float(value.detach()) if isinstance(value, torch.Tensor) else float(value)


def _check_run_folder(config: TrainConfig, out: Path, resume: bool) -> TrainConfig:
    saved_path = out / CONFIG_FILE
    if not resume:
        if checkpoint.latest(out) is not None or (out / POLICY_DIR).exists():
            raise InvalidValueError(
                f"run folder {out} already holds a run; pass --resume to continue it or choose "
                "another --out"
            )
        return config
    saved = read_versioned_json(saved_path, RUN_FORMAT_VERSION, "--resume: nothing to resume")
    saved_config = TrainConfig.from_dict(saved["train"])
    # Only the length of a run may change on resume; anything else would not be a resume.
    if saved_config.replace(steps=config.steps) != config:
        diff = [
            k
            for k, v in config.to_dict().items()
            if k != "steps" and saved_config.to_dict()[k] != v
        ]
        raise InvalidValueError(f"--resume: config differs from the saved run in {diff}")
    return config


def train(
    config: TrainConfig,
    data_path: str | Path,
    out_dir: str | Path,
    *,
    resume: bool = False,
    build_dataset: DatasetBuilder = default_dataset,
    build_policy: PolicyBuilder = default_policy,
    check_data: Callable[[TrainConfig, Path], dict[str, Any]] = check_dataset,
    stop_after: int | None = None,
    progress: bool = True,
) -> TrainResult:
    """Train `config` on the dataset at `data_path` into the run folder `out_dir`.

    `resume=True` continues from the newest checkpoint and ends in the same state an
    uninterrupted run would reach. `stop_after` ends the call after that many total steps
    (checkpointing there) without finishing the schedule: the tests use it to simulate
    an interruption. Every check that can fail runs before the dataset is loaded.
    """
    data_path, out = Path(data_path), Path(out_dir)
    config = _check_run_folder(config, out, resume)
    latest = checkpoint.latest(out) if resume else None
    if latest is not None and checkpoint.check(latest)["step"] > config.steps:
        raise InvalidValueError(
            f"--resume: {out} is already at step {checkpoint.check(latest)['step']}, past "
            f"steps={config.steps}; ask for at least that many steps"
        )
    if config.init_from is not None:
        base = Path(config.init_from)
        if not (base / POLICY_DIR).exists():
            raise CheckpointError(f"--init-from {base}: no exported policy at {base / POLICY_DIR}")
    data_info = check_data(config, data_path)
    started = time.perf_counter()

    accelerator = Accelerator()
    set_seed(config.seed)
    dataset = build_dataset(config, data_path)
    if len(dataset) < config.batch_size:
        raise DatasetError(
            f"dataset {data_path} has {len(dataset)} samples, fewer than batch_size="
            f"{config.batch_size}"
        )
    policy = build_policy(config, dataset.stats)
    init_info = None
    if config.init_from is not None:
        init_info = load_base_policy(policy, Path(config.init_from))
        if config.lora:
            from selvla.model import apply_lora

            # LoRA targets the real Policy's backbone and action expert, as --init-from does.
            policy = apply_lora(cast("Policy", policy), rank=config.lora_rank) or policy
    params = [p for p in policy.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(
        params, lr=config.lr, betas=config.betas, weight_decay=config.weight_decay
    )
    scheduler = make_scheduler(
        optimizer,
        warmup_steps=config.warmup_steps,
        total_steps=config.steps,
        min_ratio=config.min_lr_ratio,
    )
    sampler = ResumableSampler(
        len(dataset), config.seed, accelerator.process_index, accelerator.num_processes
    )
    loader = DataLoader(
        dataset,
        batch_size=config.batch_size,
        sampler=sampler,
        drop_last=True,
        num_workers=config.num_workers,
        # Its own generator, so that opening an iterator never draws from the global RNG that
        # the policy's flow-matching noise uses; otherwise a resumed run would diverge.
        generator=torch.Generator().manual_seed(config.seed),
    )
    module = _LossModule(policy)
    module, optimizer = accelerator.prepare(module, optimizer)
    # After `prepare` has moved the policy: the averages live on the weights' device.
    ema = EMA(policy, config.ema_decay) if config.ema_decay > 0 else None

    step, epoch, batch_in_epoch = 0, 0, 0
    if latest is not None:
        state = checkpoint.load(latest, policy)
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        if ema is not None:
            ema.load_state_dict(state["ema"])
        checkpoint.set_rng_state(state["rng"])
        step, epoch, batch_in_epoch = state["step"], state["epoch"], state["batch_in_epoch"]

    if accelerator.is_main_process:
        record = {
            VERSION_KEY: RUN_FORMAT_VERSION,
            "train": config.to_dict(),
            "label_source": config.label_source,
            "routing_loss_weight": config.routing_loss_weight,
            "image_size": _image_size(dataset, config),
            "data": data_info,
            "init": init_info,
            "policy_config": _policy_config(policy),
            "trainable_parameters": sum(p.numel() for p in params),
            "parameters": sum(p.numel() for p in policy.parameters()),
            "processes": accelerator.num_processes,
        }
        atomic.write_json(out / CONFIG_FILE, record)
        _truncate_log(out / LOG_FILE, step)

    def batches() -> Iterator[dict[str, Any]]:
        nonlocal epoch, batch_in_epoch
        while True:
            sampler.load_state_dict(
                {"epoch": epoch, "position": batch_in_epoch * config.batch_size}
            )
            yield from loader
            epoch, batch_in_epoch = epoch + 1, 0

    end = config.steps if stop_after is None else min(config.steps, stop_after)
    bar = tqdm(
        total=config.steps,
        initial=step,
        desc=f"train {config.policy}",
        disable=not (progress and accelerator.is_main_process),
        dynamic_ncols=True,
    )
    metrics: dict[str, float] = {}
    module.train()
    stream = batches()
    while step < end:
        batch = _to_device(next(stream), accelerator.device)
        loss, raw_metrics = module(batch)
        accelerator.backward(loss)
        grad_norm = (
            accelerator.clip_grad_norm_(params, config.grad_clip) if config.grad_clip > 0 else None
        )
        optimizer.step()
        scheduler.step()
        optimizer.zero_grad(set_to_none=True)
        if ema is not None:
            ema.update(policy)
        step, batch_in_epoch = step + 1, batch_in_epoch + 1

        metrics = {"loss": _float(loss), **{k: _float(v) for k, v in raw_metrics.items()}}
        metrics["lr"] = _float(scheduler.get_last_lr()[0])
        if grad_norm is not None:
            metrics["grad_norm"] = _float(grad_norm)
        bar.update(1)
        bar.set_postfix(_postfix(metrics), refresh=False)
        if accelerator.is_main_process and (step % config.log_every == 0 or step == end):
            _append_log(out / LOG_FILE, {"step": step, "epoch": epoch, **metrics})
        if step % config.checkpoint_every == 0 or step == end:
            accelerator.wait_for_everyone()
            if accelerator.is_main_process:
                state = {
                    "step": step,
                    "epoch": epoch,
                    "batch_in_epoch": batch_in_epoch,
                    "optimizer": optimizer.state_dict(),
                    "scheduler": scheduler.state_dict(),
                    "ema": ema.state_dict() if ema is not None else None,
                    "rng": checkpoint.rng_state(),
                }
                checkpoint.save(out, step, policy, state, config.keep_checkpoints)
    bar.close()

    if step >= config.steps and accelerator.is_main_process:
        export_policy(policy, ema, out / POLICY_DIR)
    accelerator.wait_for_everyone()
    return TrainResult(out, step, metrics, time.perf_counter() - started)


def export_policy(policy: nn.Module, ema: EMA | None, path: Path) -> None:
    """Save the policy (with EMA weights when EMA is on) for `selvla eval` and `--init-from`."""
    if ema is not None:
        backup = {k: v.detach().clone() for k, v in policy.state_dict().items()}
        ema.copy_to(policy)
    tmp = path.with_name(f".{path.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    cast(TrainablePolicy, policy).save_pretrained(tmp)
    shutil.rmtree(path, ignore_errors=True)
    tmp.replace(path)
    if ema is not None:
        policy.load_state_dict(backup)


_SHOWN = ("loss", "loss_action", "loss_routing", "router_accuracy", "lr")


def _postfix(metrics: dict[str, float]) -> dict[str, str]:
    short = {"loss_action": "act", "loss_routing": "route", "router_accuracy": "r_acc"}
    return {short.get(k, k): f"{metrics[k]:.3g}" for k in _SHOWN if k in metrics}


def _append_log(path: Path, row: dict[str, Any]) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(row) + "\n")


def _truncate_log(path: Path, step: int) -> None:
    """Drop log lines past the resumed step, so a resumed run's log reads as one run."""
    if not path.exists():
        return
    rows = [line for line in path.read_text().splitlines() if line.strip()]
    kept = [line for line in rows if json.loads(line).get("step", 0) <= step]
    atomic.write_text(path, "".join(line + "\n" for line in kept))


def _image_size(dataset: Any, config: TrainConfig) -> int | None:
    try:
        return int(dataset[0][image_key(config.policy_config().views[0])].shape[0])
    except (KeyError, IndexError, AttributeError, TypeError):
        return None


def _policy_config(policy: nn.Module) -> Any:
    cfg = getattr(policy, "config", None)
    if cfg is None:
        return None
    # is_dataclass is also true of a dataclass type; asdict needs an instance.
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return dataclasses.asdict(cfg)
    return str(cfg)


def read_run(run_dir: str | Path) -> dict[str, Any]:
    """The resolved config a run folder records; a clear error if it is not a finished run."""
    run = Path(run_dir)
    record = read_versioned_json(
        run / CONFIG_FILE, RUN_FORMAT_VERSION, "train it with `selvla train`"
    )
    if not (run / POLICY_DIR).exists():
        raise CheckpointError(f"run {run}: no exported policy yet (training unfinished?)")
    return record
