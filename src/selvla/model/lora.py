"""The two-stage recipe (paper III-A): load a base policy's weights, then LoRA fine-tuning.

`load_base_weights` copies every module a base policy shares with a routed one (encoders, prompt
embedding, backbone, expert, and the fusion if both have it), strictly: a shared tensor whose
shape differs is an error. `apply_lora` inserts `peft` LoRA adapters into every linear layer of
the backbone and the action expert, freezes all base weights, and leaves the router, the gates
γ and the fusion projection fully trainable; `add_adapters` and `train_only` are its two steps,
which `selvla.model.pi0.lora` applies to pi0 too. Knows nothing of training loops.
"""

import re
from collections.abc import Iterable
from typing import TYPE_CHECKING

import torch
from peft import LoraConfig, inject_adapter_in_model
from torch import nn

from selvla.core.errors import CheckpointError, InvalidValueError

if TYPE_CHECKING:
    # Annotations only: the policy imports this module to re-apply adapters when it loads.
    from selvla.model.policy import Policy

LORA_TARGETS = ("backbone", "action_expert")
FULLY_TRAINED = ("router", "fusion")
"""Trained in full during fine-tuning: the router, the gates γ and the fusion projection."""

NEW_IN_ROUTED = ("router.", "fusion.", "image_encoder.view_embedding.")
"""Prefixes a base policy may lack: they start from their initialisation."""


def count_parameters(module: nn.Module, trainable_only: bool = False) -> int:
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


def add_adapters(module: nn.Module, targets: Iterable[str], rank: int, alpha: int) -> None:
    """Insert a LoRA adapter (rank, scale alpha / rank, no dropout) into each nn.Linear of
    `module` whose name (relative to `module`) is exactly one of `targets`: a full match, so
    that a name never also catches another module ending in it ("state_proj" is not
    "router.state_proj"). LoRA B starts at 0, so the module's function is unchanged."""
    names = list(targets)
    if not names:
        raise InvalidValueError(f"no linear layer to adapt in {type(module).__name__}")
    pattern = "|".join(re.escape(name) for name in names)
    config = LoraConfig(r=rank, lora_alpha=alpha, lora_dropout=0.0, target_modules=pattern)
    inject_adapter_in_model(config, module)


def train_only(model: nn.Module, fully_trained: Iterable[str]) -> None:
    """Freeze every parameter of `model` but the LoRA adapters' and those of the top-level
    modules named in `fully_trained`."""
    full = tuple(fully_trained)
    for name, param in model.named_parameters():
        param.requires_grad = "lora_" in name or name.split(".")[0] in full


def report_trainable(model: nn.Module, rank: int) -> None:
    trainable, total = count_parameters(model, True), count_parameters(model)
    print(
        f"LoRA rank {rank}: {trainable:,} trainable of {total:,} parameters "
        f"({100 * trainable / total:.2f}%)"
    )


def apply_lora(
    policy: "Policy", rank: int = 16, alpha: int | None = None, verbose: bool = True
) -> "Policy":
    """Insert LoRA (rank `rank`, scale alpha / rank, alpha defaults to rank) in place.

    Every nn.Linear under `policy.backbone` and `policy.action_expert` gets an adapter; every
    other parameter is frozen except the router's and the fusion's. Prints the trainable count
    when `verbose`. Returns the same policy.
    """
    if rank < 1:
        raise InvalidValueError(f"LoRA rank={rank} must be >= 1")
    if policy.lora is not None:
        raise InvalidValueError(f"policy already has LoRA adapters {policy.lora}")
    alpha = rank if alpha is None else alpha
    for name in LORA_TARGETS:
        module = getattr(policy, name)
        targets = [n for n, m in module.named_modules() if isinstance(m, nn.Linear)]
        add_adapters(module, targets, rank, alpha)
    train_only(policy, FULLY_TRAINED)
    policy.lora = {"rank": rank, "alpha": alpha}
    if verbose:
        report_trainable(policy, rank)
    return policy


def load_base_weights(policy: "Policy", base: "Policy") -> dict[str, list[str]]:
    """Copy `base`'s weights into every tensor `policy` shares with it.

    Tensors under router / fusion / view embeddings of views the base never saw may be absent
    from the base and keep their initialisation; any other tensor of `policy` must exist in the
    base with the same shape, else `CheckpointError` names it. Returns {"loaded", "new",
    "unused"} key lists ("unused" = base tensors `policy` has no place for).
    """
    if base.lora is not None or policy.lora is not None:
        raise CheckpointError("load base weights before apply_lora, from a policy without LoRA")
    ours, theirs = policy.state_dict(), base.state_dict()
    loaded: list[str] = []
    new: list[str] = []
    missing: list[str] = []
    for key, tensor in ours.items():
        if key not in theirs:
            (new if key.startswith(NEW_IN_ROUTED) else missing).append(key)
        elif theirs[key].shape != tensor.shape:
            raise CheckpointError(
                f"base tensor {key!r} has shape {list(theirs[key].shape)}, "
                f"the policy expects {list(tensor.shape)} (different model size or horizon?)"
            )
        else:
            loaded.append(key)
    if missing:
        raise CheckpointError(f"base policy lacks shared tensors {missing[:5]} ({len(missing)})")
    with torch.no_grad():
        for key in loaded:
            ours[key].copy_(theirs[key])
    unused = [key for key in theirs if key not in ours]
    return {"loaded": loaded, "new": new, "unused": unused}
