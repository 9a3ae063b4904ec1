"""The builders `train` uses by default: SelVLA's LeRobot dataset and `Policy`, `--init-from`,
and the routed pi0 of `--init-from-pi0`.

The loop in `selvla.train.trainer` takes its dataset and policy from builder functions, so that
the tests can train a stand-in; this module is where the real ones live, and the only part of
`selvla.train` that knows `selvla.data`'s layout, `selvla.model`'s Policy or `selvla.model.pi0`.
"""

from pathlib import Path
from typing import Any, cast

import torch
from torch import nn

from selvla.core.constants import ACTION, OBS_PRIVILEGED, image_key
from selvla.core.delta_actions import DELTA_ACTION
from selvla.core.errors import CheckpointError, DatasetError
from selvla.data import Dataset, DatasetReader
from selvla.data.layout import PRIVILEGED_NAME
from selvla.data.normalizer import DEFAULT_MODES, Normalizer
from selvla.model import Policy, apply_lora, load_base_weights
from selvla.train.config import TrainConfig
from selvla.train.run_folder import check_base_run


def check_dataset(config: TrainConfig, data_path: Path) -> dict[str, Any]:
    """Fail before any work if the dataset is missing or lacks a view, the requested label
    source or, for a privileged policy, the hidden variable (`observation.privileged`).

    Returns what the run folder records about the data (episodes, label sources, seeds, and
    the name of the privileged signal when the frames carry it).
    """
    if not data_path.exists():
        raise DatasetError(f"dataset {data_path} does not exist; record one with `selvla collect`")
    reader = DatasetReader(data_path)
    policy_config = config.policy_config()
    for view in policy_config.views:
        if view not in reader.views:
            raise DatasetError(
                f"dataset {data_path} lacks view {view!r} that policy {config.policy!r} reads; "
                f"it has: {', '.join(reader.views)}"
            )
        shape = reader.features[image_key(view)]["shape"]
        # pi0 resizes every view to its own side, as LeRobot's pi0 does.
        resized = config.init_from_pi0 is not None
        if not resized and tuple(shape[:2]) != (policy_config.dims.image_size,) * 2:
            raise DatasetError(
                f"dataset {data_path} has {view} images of {shape[0]}x{shape[1]} px, model size "
                f"{config.size!r} expects {policy_config.dims.image_size}x"
                f"{policy_config.dims.image_size}; collect with --image-size "
                f"{policy_config.dims.image_size} or choose another --size"
            )
    if policy_config.privileged and not reader.has_privileged:
        what = (
            "holds the episode's hidden bit, not the hidden variable as sensed at each frame"
            if reader.privileged_outdated
            else f"has no {OBS_PRIVILEGED!r} feature (the task's hidden variable)"
        )
        raise DatasetError(
            f"dataset {data_path} {what}, which policy {config.policy!r} reads (older "
            "collections); re-collect it with `selvla collect` (--overwrite, or another --out)"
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
        "privileged": PRIVILEGED_NAME if reader.has_privileged else None,
    }


def default_dataset(config: TrainConfig, data_path: Path) -> Any:
    """The LeRobot dataset at `data_path`, cut to the views and horizon the policy reads."""
    views = config.policy_config().views
    return Dataset(data_path, views=views, horizon=config.horizon, labels=config.label_source)


def default_policy(config: TrainConfig, stats: dict[str, Any]) -> nn.Module:
    """A fresh `Policy` of `config`, normalising with the dataset's `stats` (a delta-action
    policy's relative chunks with quantiles, as the absolute actions); with `init_from_pi0`,
    `pi0_policy`'s routed pi0."""
    if config.init_from_pi0 is not None:
        return pi0_policy(config, stats)
    policy_config = config.policy_config()
    modes = dict(DEFAULT_MODES)
    if policy_config.delta_actions:
        modes[DELTA_ACTION] = DEFAULT_MODES[ACTION]
    return Policy(policy_config, Normalizer.from_stats(stats, modes=modes))


def load_base_policy(policy: nn.Module, base_run: Path) -> dict[str, int]:
    """Copy the weights `policy` shares with `base_run`'s policy (paper III-A: the routed
    policy starts from the base VLA; router, gates and fusion start fresh)."""
    base_dir = check_base_run(base_run)
    # --init-from only makes sense for the real Policy (default_policy builds it).
    report = load_base_weights(cast(Policy, policy), Policy.from_pretrained(base_dir))
    return {key: len(names) for key, names in report.items()}


def init_from_base(
    policy: nn.Module, base_run: Path, *, lora_rank: int | None
) -> tuple[nn.Module, dict[str, int]]:
    """`policy` started from `base_run`'s weights, wrapped in LoRA adapters of `lora_rank` unless
    that is None; and what `load_base_policy` copied."""
    init_info = load_base_policy(policy, base_run)
    if lora_rank is not None:
        # LoRA targets the real Policy's backbone and action expert, as --init-from does.
        policy = apply_lora(cast(Policy, policy), rank=lora_rank) or policy
    return policy, init_info


def check_pi0_start(config: TrainConfig) -> None:
    """Fail before any work if `init_from_pi0`'s file is missing or its tokenizer unreadable."""
    from selvla.model.pi0 import load_tokenizer

    assert config.init_from_pi0 is not None and config.tokenizer is not None  # TrainConfig checks
    if not Path(config.init_from_pi0).is_file():
        raise CheckpointError(
            f"pi0 checkpoint {config.init_from_pi0} is not a file: pass a LeRobot pi0 "
            "model.safetensors (PI0Policy.save_pretrained's, or a converted hub checkpoint's)"
        )
    load_tokenizer(config.tokenizer)


def gpu_recipe(config: TrainConfig) -> bool:
    """Whether the run trains pi0 on a GPU: then in bf16 autocast, with gradient checkpointing
    (pi0 is 3.3B parameters; on a CPU both would only cost time)."""
    return config.init_from_pi0 is not None and torch.cuda.is_available()


def mixed_precision(config: TrainConfig) -> str | None:
    """Accelerate's mixed_precision: "bf16" under `gpu_recipe`, else None (Accelerate's own
    default, which `accelerate launch --mixed_precision` sets)."""
    return "bf16" if gpu_recipe(config) else None


def pi0_policy(config: TrainConfig, stats: dict[str, Any]) -> nn.Module:
    """The routed pi0 loaded from `config.init_from_pi0` (router and fusion from their init), its
    inputs read with `config.tokenizer` and normalised with the dataset's `stats` (SelVLA's
    modes), trained with the preset's λ and focal constants; LoRA with `lora`, and gradient
    checkpointing under `gpu_recipe`."""
    from selvla.model.pi0 import (
        Pi0Inputs,
        Pi0LossConfig,
        Pi0Policy,
        Pi0RoutingConfig,
        RoutedPi0Model,
        apply_pi0_lora,
        load_pi0,
    )

    assert config.init_from_pi0 is not None and config.tokenizer is not None  # TrainConfig checks
    policy_config = config.policy_config()
    routing = Pi0RoutingConfig(
        views=policy_config.views,
        anchor_view=policy_config.anchor_view,
        router=policy_config.router,
        router_activation=policy_config.router_activation,
        router_temperature=policy_config.router_temperature,
        skip_threshold=policy_config.skip_threshold,
    )
    model = load_pi0(config.init_from_pi0, routing=routing, horizon=config.horizon)
    assert isinstance(model, RoutedPi0Model)  # routing given: always routed
    normalizer = Normalizer.from_stats(stats, modes=dict(DEFAULT_MODES))
    inputs = Pi0Inputs(model.config, routing, config.tokenizer, normalizer)
    loss = Pi0LossConfig(
        routing_weight=config.routing_loss_weight,
        focal_alpha=policy_config.focal_alpha,
        focal_gamma=policy_config.focal_gamma,
        time_beta=policy_config.time_beta,
    )
    if config.lora:
        apply_pi0_lora(model, rank=config.lora_rank)
    model.gradient_checkpointing = gpu_recipe(config)
    return Pi0Policy(model, inputs, loss)
