"""Resumable training checkpoints: weights, optimizer, scheduler, EMA, RNG and data position.

Layout of one checkpoint, written to a temporary folder and renamed into place so that a crash
mid-write never leaves a half checkpoint that `--resume` would trust:

    checkpoints/step_000500/checkpoint.json     format version, step (read before anything heavy)
    checkpoints/step_000500/model.safetensors   every parameter and buffer of the policy
    checkpoints/step_000500/training_state.pt   optimizer, scheduler, EMA, RNG states, data order
    checkpoints/latest                          name of the newest complete checkpoint

Knows nothing of the policy's structure beyond `state_dict()`.
"""

import os
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn

from selvla.core import atomic, strict_json
from selvla.core.errors import CheckpointError
from selvla.core.versioned import VERSION_KEY, read_versioned_json

CHECKPOINT_FORMAT_VERSION = 1
CHECKPOINTS_DIR = "checkpoints"
LATEST = "latest"


def rng_state() -> dict[str, Any]:
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _tensors(module: nn.Module) -> dict[str, torch.Tensor]:
    # safetensors refuses shared or non-contiguous storage; a clone per tensor is cheap here.
    return {k: v.detach().cpu().contiguous().clone() for k, v in module.state_dict().items()}


def save(
    run_dir: Path, step: int, model: nn.Module, training_state: dict[str, Any], keep: int
) -> Path:
    """Write checkpoint `step` atomically, point `latest` at it, keep the newest `keep`."""
    root = run_dir / CHECKPOINTS_DIR
    root.mkdir(parents=True, exist_ok=True)
    name = f"step_{step:06d}"
    final = root / name
    tmp = root / f".{name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    save_file(_tensors(model), str(tmp / "model.safetensors"))
    torch.save(training_state, tmp / "training_state.pt")
    meta = {VERSION_KEY: CHECKPOINT_FORMAT_VERSION, "step": step}
    (tmp / "checkpoint.json").write_text(strict_json.dumps(meta) + "\n")
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    atomic.write_text(root / LATEST, name + "\n")
    for old in sorted(p for p in root.glob("step_*") if p.is_dir())[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def latest(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of a run, validated; None if the run has none."""
    pointer = run_dir / CHECKPOINTS_DIR / LATEST
    if not pointer.exists():
        return None
    path = run_dir / CHECKPOINTS_DIR / pointer.read_text().strip()
    check(path)
    return path


def check(path: Path) -> dict[str, Any]:
    """Read a checkpoint's metadata; raise `CheckpointError` if missing or of another version."""
    meta = read_versioned_json(path / "checkpoint.json", CHECKPOINT_FORMAT_VERSION)
    for name in ("model.safetensors", "training_state.pt"):
        if not (path / name).exists():
            raise CheckpointError(f"checkpoint {path}: missing {name}")
    return meta


def load(path: Path, model: nn.Module) -> dict[str, Any]:
    """Load weights into `model` (strictly: the run must rebuild the same structure) and return
    the training state."""
    check(path)
    try:
        model.load_state_dict(load_file(str(path / "model.safetensors")), strict=True)
    except RuntimeError as error:
        raise CheckpointError(f"checkpoint {path} does not match the policy: {error}") from error
    # Our own file (RNG states hold numpy objects), so the full unpickler is needed.
    return torch.load(path / "training_state.pt", weights_only=False)
