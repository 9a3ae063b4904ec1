"""The one training loop for every preset, on Hugging Face Accelerate.

Owns the optimizer, the schedule, gradient clipping, EMA and exact resume. `train` reads in four
parts: `preflight` (every check that can fail, before any data is loaded), `TrainState.build`
(then `TrainState.restore` on resume), `train_step` per batch, and `TrainState.save` at each
checkpoint. The run folder's layout and records belong to `selvla.train.run_folder`.

Knows the policy only through `compute_loss(batch) -> (loss, metrics)` and `save_pretrained(dir)`,
and the dataset only as a torch Dataset with `stats`: both come from builder functions, SelVLA's
own (`selvla.train.builders`) by default. The same code runs on one CPU and under
`accelerate launch` on several GPUs: the sampler shards by process, gradients sync through the
prepared module.
"""

import dataclasses
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, cast

import torch
from accelerate import Accelerator
from accelerate.utils import set_seed
from torch import nn
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from selvla.core import atomic
from selvla.core.constants import image_key
from selvla.core.errors import DatasetError
from selvla.core.versioned import VERSION_KEY
from selvla.train import checkpoint
from selvla.train.builders import (
    check_dataset,
    check_pi0_start,
    default_dataset,
    default_policy,
    init_from_base,
    mixed_precision,
)
from selvla.train.config import TrainConfig
from selvla.train.ema import EMA
from selvla.train.run_folder import (
    CONFIG_FILE,
    LOG_FILE,
    POLICY_DIR,
    RUN_FORMAT_VERSION,
    append_log,
    check_base_run,
    check_run_folder,
    exported_at,
    truncate_log,
)
from selvla.train.sampler import ResumableSampler
from selvla.train.schedule import make_scheduler

DatasetBuilder = Callable[[TrainConfig, Path], Any]
PolicyBuilder = Callable[[TrainConfig, dict[str, Any]], nn.Module]
DataCheck = Callable[[TrainConfig, Path], dict[str, Any]]


class TrainablePolicy(Protocol):
    """What the loop calls on the policy besides nn.Module's own methods.

    `compute_loss(batch)`: batch is a collated `selvla.data.Dataset` sample dict (images
    uint8 [B, S, S, 3] per view, state [B, 7], action [B, H, 7], action_is_pad [B, H], ...);
    returns (the scalar loss to backpropagate, float metrics for the log).
    """

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]: ...

    def save_pretrained(self, directory: str | Path) -> Path: ...


def preflight(
    config: TrainConfig, data_path: Path, run_dir: Path, *, resume: bool, check_data: DataCheck
) -> tuple[Path | None, dict[str, Any]]:
    """Every check of a run that can fail, before any dataset is loaded or weight built.

    Returns the checkpoint to resume from (None for a fresh run, or a resumed one that has no
    checkpoint yet) and what `check_data` records about the dataset.
    """
    resume_from = check_run_folder(config, run_dir, resume=resume)
    if config.init_from is not None:
        check_base_run(Path(config.init_from))
    if config.init_from_pi0 is not None:
        check_pi0_start(config)
    return resume_from, check_data(config, data_path)


def _build_optimizer(
    config: TrainConfig, params: list[nn.Parameter]
) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LambdaLR]:
    """AdamW over `params` and its warm-up cosine schedule over the run's `steps`."""
    optimizer = torch.optim.AdamW(
        params, lr=config.lr, betas=config.betas, weight_decay=config.weight_decay
    )
    scheduler = make_scheduler(
        optimizer,
        warmup_steps=config.warmup_steps,
        total_steps=config.steps,
        min_ratio=config.min_lr_ratio,
    )
    return optimizer, scheduler


def _build_loader(
    config: TrainConfig, dataset: Any, accelerator: Accelerator
) -> tuple[ResumableSampler, DataLoader]:
    """This process's shard of the resumable data order, and the loader drawing from it."""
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
    return sampler, loader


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
class TrainState:
    """Everything a run changes as it trains, and the counters that place it in the data.

    `step` counts optimizer steps; `epoch` and `batch_in_epoch` say where the next batch comes
    from. The sampler is set from them before each fresh loader iterator (DataLoader workers read
    ahead, so only the consumer knows how far it got), which is what makes resume exact.

    Attributes:
        config: the run's resolved train config.
        accelerator: device placement, gradient sync and the main-process flag.
        policy: the policy being trained (unwrapped; what checkpoints and the export hold).
        module: the policy prepared for `accelerator` (forward = `compute_loss`).
        params: the trainable parameters (all of them, or the LoRA adapters).
        optimizer, scheduler: AdamW and its warm-up cosine schedule.
        ema: moving average of `params`, None when `ema_decay` is 0.
        sampler, loader: the resumable data order and the loader drawing from it.
        init_info: what `--init-from` copied ({"loaded": n, "new": n, ...}), None without it.
        seconds_before: wall seconds the calls before this one spent reaching the restored
            checkpoint (0 for a fresh run; None when it comes from a checkpoint that did not
            count them). Steps redone after an interruption count once.
        started: `time.perf_counter()` when `build` began (the dataset load counts).
    """

    config: TrainConfig
    accelerator: Accelerator
    policy: nn.Module
    module: nn.Module
    params: list[nn.Parameter]
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LambdaLR
    ema: EMA | None
    sampler: ResumableSampler
    loader: DataLoader
    started: float
    init_info: dict[str, int] | None = None
    seconds_before: float | None = 0.0
    step: int = 0
    epoch: int = 0
    batch_in_epoch: int = 0

    @classmethod
    def build(
        cls,
        config: TrainConfig,
        data_path: Path,
        accelerator: Accelerator,
        build_dataset: DatasetBuilder,
        build_policy: PolicyBuilder,
    ) -> "TrainState":
        """Seed, then build the dataset, policy, optimizer, schedule, loader and EMA of step 0.

        The order fixes every random draw; a resumed run builds the same way, then `restore`s.
        """
        started = time.perf_counter()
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
            lora_rank = config.lora_rank if config.lora else None
            policy, init_info = init_from_base(policy, Path(config.init_from), lora_rank=lora_rank)
        params = [p for p in policy.parameters() if p.requires_grad]
        optimizer, scheduler = _build_optimizer(config, params)
        sampler, loader = _build_loader(config, dataset, accelerator)
        module, optimizer = accelerator.prepare(_LossModule(policy), optimizer)
        # After `prepare` has moved the policy: the averages live on the weights' device.
        ema = EMA(policy, config.ema_decay) if config.ema_decay > 0 else None
        return cls(
            config=config,
            accelerator=accelerator,
            policy=policy,
            module=module,
            params=params,
            optimizer=optimizer,
            scheduler=scheduler,
            ema=ema,
            sampler=sampler,
            loader=loader,
            started=started,
            init_info=init_info,
        )

    def restore(self, checkpoint_path: Path) -> None:
        """Continue from the checkpoint at `checkpoint_path`: weights, optimizer, schedule, EMA,
        counters and, last, the RNG streams (so nothing drawn while restoring shifts them)."""
        state = checkpoint.load(checkpoint_path, self.policy)
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        if self.ema is not None:
            self.ema.load_state_dict(state["ema"])
        self.step, self.epoch = state["step"], state["epoch"]
        self.batch_in_epoch = state["batch_in_epoch"]
        self.seconds_before = state.get("seconds")
        checkpoint.set_rng_state(state["rng"])

    def total_seconds(self) -> float | None:
        """Wall seconds spent reaching the current step, over every call that trained this run
        (None when an earlier call's are unknown)."""
        if self.seconds_before is None:
            return None
        return self.seconds_before + time.perf_counter() - self.started

    def checkpoint_state(self) -> dict[str, Any]:
        """What a checkpoint holds besides the weights; `restore` reads it back."""
        return {
            "step": self.step,
            "epoch": self.epoch,
            "batch_in_epoch": self.batch_in_epoch,
            "seconds": self.total_seconds(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "ema": self.ema.state_dict() if self.ema is not None else None,
            "rng": checkpoint.rng_state(),
        }

    def save(self, run_dir: Path) -> None:
        """Write the checkpoint of the current step into `run_dir` (main process, after all
        processes have finished the step)."""
        self.accelerator.wait_for_everyone()
        if self.accelerator.is_main_process:
            keep = self.config.keep_checkpoints
            checkpoint.save(run_dir, self.step, self.policy, self.checkpoint_state(), keep)

    def batches(self) -> Iterator[dict[str, Any]]:
        """Batches on the accelerator's device, from the counters' data position on, for ever.

        Counts each batch it hands out in `batch_in_epoch` and moves to the next epoch when the
        loader runs dry, so that a checkpoint's counters resume at the batch after its step.
        """
        while True:
            position = self.batch_in_epoch * self.config.batch_size
            self.sampler.load_state_dict({"epoch": self.epoch, "position": position})
            for batch in self.loader:
                self.batch_in_epoch += 1
                yield _to_device(batch, self.accelerator.device)
            self.epoch, self.batch_in_epoch = self.epoch + 1, 0

    def run_record(self, data_info: dict[str, Any]) -> dict[str, Any]:
        """What the run folder's config.json records (`run_folder.read_run` reads it back)."""
        return {
            VERSION_KEY: RUN_FORMAT_VERSION,
            "train": self.config.to_dict(),
            "label_source": self.config.label_source,
            "routing_loss_weight": self.config.routing_loss_weight,
            "image_size": _image_size(self.loader.dataset, self.config),
            "data": data_info,
            "init": self.init_info,
            "policy_config": _policy_config(self.policy),
            "trainable_parameters": sum(p.numel() for p in self.params),
            "parameters": sum(p.numel() for p in self.policy.parameters()),
            "processes": self.accelerator.num_processes,
        }


def train_step(state: TrainState, batch: dict[str, Any]) -> dict[str, float]:
    """One optimisation step on `batch`: loss, backward, clipping, update, schedule and EMA.

    Advances `state.step`; returns the step's metrics (the policy's loss terms, lr, and
    grad_norm when clipping is on).
    """
    loss, raw_metrics = state.module(batch)
    state.accelerator.backward(loss)
    clip = state.config.grad_clip
    grad_norm = state.accelerator.clip_grad_norm_(state.params, clip) if clip > 0 else None
    state.optimizer.step()
    state.scheduler.step()
    state.optimizer.zero_grad(set_to_none=True)
    if state.ema is not None:
        state.ema.update(state.policy)
    state.step += 1

    metrics = {"loss": _float(loss), **{k: _float(v) for k, v in raw_metrics.items()}}
    metrics["lr"] = _float(state.scheduler.get_last_lr()[0])
    if grad_norm is not None:
        metrics["grad_norm"] = _float(grad_norm)
    return metrics


@dataclass
class TrainResult:
    """What `train` returns: the run folder, the step reached, its metrics, the wall time of
    this call and, over every call that trained the run (resumes included), `total_seconds`
    (None when a checkpoint from before they were counted was resumed)."""

    run_dir: Path
    steps: int
    metrics: dict[str, float]
    seconds: float
    total_seconds: float | None


def train(
    config: TrainConfig,
    data_path: str | Path,
    out_dir: str | Path,
    *,
    resume: bool = False,
    build_dataset: DatasetBuilder = default_dataset,
    build_policy: PolicyBuilder = default_policy,
    check_data: DataCheck = check_dataset,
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
    resume_from, data_info = preflight(config, data_path, out, resume=resume, check_data=check_data)
    started = time.perf_counter()
    accelerator = Accelerator(mixed_precision=mixed_precision(config))
    state = TrainState.build(config, data_path, accelerator, build_dataset, build_policy)
    if resume_from is not None:
        state.restore(resume_from)
    if accelerator.is_main_process:
        atomic.write_json(out / CONFIG_FILE, state.run_record(data_info))
        truncate_log(out / LOG_FILE, state.step)
        _export_intermediate(state, out)  # a run stopped between checkpoint and export

    end = config.steps if stop_after is None else min(config.steps, stop_after)
    bar = _progress_bar(config, state.step, enabled=progress and accelerator.is_main_process)
    metrics: dict[str, float] = {}
    state.module.train()
    batches = state.batches()
    while state.step < end:
        metrics = train_step(state, next(batches))
        bar.update(1)
        bar.set_postfix(_postfix(metrics), refresh=False)
        last = state.step == end
        if accelerator.is_main_process and (state.step % config.log_every == 0 or last):
            append_log(out / LOG_FILE, {"step": state.step, "epoch": state.epoch, **metrics})
        if state.step % config.checkpoint_every == 0 or last:
            state.save(out)
        _export_intermediate(state, out)
    bar.close()

    if state.step >= config.steps and accelerator.is_main_process:
        export_policy(state.policy, state.ema, out / POLICY_DIR)
    accelerator.wait_for_everyone()
    return TrainResult(
        out, state.step, metrics, time.perf_counter() - started, state.total_seconds()
    )


def _export_intermediate(state: TrainState, out: Path) -> None:
    """Export the policy of the current step if `export_every` asks for it and it is not on disk
    yet (the final step's policy is `policy/`, exported at the end)."""
    every, step = state.config.export_every, state.step
    due = every and step % every == 0 and 0 < step < state.config.steps
    if due and state.accelerator.is_main_process and not exported_at(out, step).exists():
        export_policy(state.policy, state.ema, exported_at(out, step))


def export_policy(policy: nn.Module, ema: EMA | None, path: Path) -> None:
    """Save the policy (with EMA weights when EMA is on) for `selvla eval` and `--init-from`."""
    if ema is not None:
        backup = {k: v.detach().clone() for k, v in policy.state_dict().items()}
        ema.copy_to(policy)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    cast(TrainablePolicy, policy).save_pretrained(tmp)
    shutil.rmtree(path, ignore_errors=True)
    tmp.replace(path)
    if ema is not None:
        policy.load_state_dict(backup)


def _to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def _float(value: Any) -> float:
    return float(value.detach()) if isinstance(value, torch.Tensor) else float(value)


def _progress_bar(config: TrainConfig, step: int, *, enabled: bool) -> tqdm:
    return tqdm(
        total=config.steps,
        initial=step,
        desc=f"train {config.policy}",
        disable=not enabled,
        dynamic_ncols=True,
    )


_SHOWN = ("loss", "loss_action", "loss_routing", "router_accuracy", "lr")


def _postfix(metrics: dict[str, float]) -> dict[str, str]:
    short = {"loss_action": "act", "loss_routing": "route", "router_accuracy": "r_acc"}
    return {short.get(k, k): f"{metrics[k]:.3g}" for k in _SHOWN if k in metrics}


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
