"""The routed pi0 as a trainable policy: batches of the data contract in, a loss or a chunk out.

Puts `inputs.Pi0Inputs` (images, prompt, normalised and padded vectors), `routed_model`
and `training_loss` behind the narrow interface the training loop knows (`compute_loss(batch)
-> (loss, metrics)`, `save_pretrained(dir)`), plus `predict_action_chunk` and `reset`.

A saved policy folder holds `model.safetensors` (every tensor of the policy: the model, LoRA
adapters included, and the normaliser), `config.json` (format version, pi0's sizes, the routing,
the LoRA settings, the normaliser's config, the loss config, the prompt length and the robot's
action dims) and `tokenizer/`, so that it reloads without the pi0 checkpoint or tokenizer it
started from. Knows nothing of training loops or datasets on disk.
"""

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file
from torch import nn

from selvla.core import atomic
from selvla.core.constants import ACTION, OBS_STATE, STATE_DIM
from selvla.core.errors import CheckpointError, InvalidValueError
from selvla.core.versioned import VERSION_KEY, read_versioned_json
from selvla.data.normalizer import Normalizer
from selvla.model.pi0.config import Pi0Config
from selvla.model.pi0.inputs import Pi0Inputs
from selvla.model.pi0.lora import apply_pi0_lora
from selvla.model.pi0.routed_model import RoutedPi0Model
from selvla.model.pi0.routing_config import Pi0RoutingConfig
from selvla.model.pi0.training_loss import Pi0LossConfig, routed_pi0_loss

FORMAT_VERSION = 1
"""Bumped whenever a folder written by older code would load into different behaviour."""
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
TOKENIZER_DIR = "tokenizer"
PI0_KEY = "pi0"
"""The `config.json` entry of pi0's sizes; `selvla.model.policy.load_policy` knows a pi0 folder
by it (it names the same key without importing this module, which needs `transformers`)."""
POLICY_NAME = "pi0"
"""`Pi0PolicyConfig.name`: what `selvla serve` names as the preset of a routed pi0."""


@dataclass(frozen=True)
class Pi0PolicyConfig:
    """What a caller of a `Pi0Policy` reads of it, with the meaning `selvla.model.PolicyConfig`
    gives the same names: the data contract's views and the robot's own sizes, not pi0's padded
    ones (those are `pi0`'s).

    Attributes:
        pi0: the model's sizes (padded state and action dims, SigLIP's image side, ...).
        routing: the views, the router and the skip threshold.
        action_dim / state_dim: A and the state's dims of the robot, before pi0's zero padding.
        name: named as the preset by `selvla serve`.
        privileged / previous_action: a routed pi0 reads neither (SelVLA's ceiling does).
    """

    pi0: Pi0Config
    routing: Pi0RoutingConfig
    action_dim: int
    state_dim: int
    name: str = POLICY_NAME
    privileged: bool = False
    previous_action: bool = False

    @property
    def views(self) -> tuple[str, ...]:
        """Every view the policy consumes, anchor first as the routing orders them."""
        return self.routing.views

    @property
    def anchor_view(self) -> str:
        return self.routing.anchor_view

    @property
    def routed_views(self) -> tuple[str, ...]:
        """The order of the router weights [B, K-1]."""
        return self.routing.routed_views

    @property
    def horizon(self) -> int:
        """H, actions per chunk."""
        return self.pi0.horizon

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "routing": self.routing.to_dict()}


class Pi0Policy(nn.Module):
    """A `RoutedPi0Model` with its preprocessing, normaliser and loss.

    Dims: B batch, H horizon, A the robot's action dims, K-1 routed views.
    """

    def __init__(
        self, model: RoutedPi0Model, inputs: Pi0Inputs, loss: Pi0LossConfig | None = None
    ) -> None:
        super().__init__()
        if inputs.normalizer is None or ACTION not in inputs.normalizer.shapes:
            raise InvalidValueError("a pi0 policy needs a normaliser with action statistics")
        self.model = model
        self.inputs = inputs
        self.normalizer: Normalizer = inputs.normalizer
        """The same module as `inputs.normalizer`, registered here so that it is saved and moved."""
        self.loss = loss or Pi0LossConfig()
        self.action_dim = self.normalizer.shapes[ACTION][0]

    @property
    def config(self) -> Pi0PolicyConfig:
        """The views and the robot's sizes; pi0's own sizes are `config.pi0`."""
        state = self.normalizer.shapes.get(OBS_STATE, (STATE_DIM,))
        return Pi0PolicyConfig(self.model.config, self.model.routing, self.action_dim, state[0])

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    def reset(self) -> None:
        """Start of an episode. The policy keeps no state between chunks."""

    def compute_loss(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        """batch: a collated `selvla.data.Dataset` sample dict (images uint8 [B, S, S, 3] per
        view, state [B, 7], action [B, H, 7], action_is_pad [B, H], task, camera labels
        [B, K-1] when supervised) → (L_flow + λ·L_focal, float metrics)."""
        return routed_pi0_loss(
            self.model, self.inputs.training_batch(batch, self.device), self.loss
        )

    @torch.no_grad()
    def predict_action_chunk(
        self, obs: Mapping[str, Any], noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """obs: the batch dict without actions (the keys pi0 does not read are ignored).

        noise: None (drawn from the global RNG over pi0's A_pad dims), [B, H, A_pad], or
        [B, H, A] as SelVLA's policy takes it (and `selvla serve` requests carry): the robot's
        dims, the padded dims starting from 0, so that the same noise gives the same chunk.
        Returns (actions [B, H, A] float32 in raw units, router weights [B, K-1]); routed
        views under the routing's skip threshold are not encoded."""
        observation = self.inputs.observation(obs, self.device)
        model = self.model
        prefix = model.route_prefix(observation, model.routing.skip_threshold, hard=True)
        shape = (len(observation.state), model.config.horizon, model.config.action_dim)
        if noise is None:
            noise = torch.randn(shape, device=self.device)
        elif tuple(noise.shape) == (*shape[:2], self.action_dim):
            noise = torch.nn.functional.pad(noise, (0, shape[2] - self.action_dim))
        elif tuple(noise.shape) != shape:
            raise InvalidValueError(
                f"noise: expected float{list(shape)} or float{[*shape[:2], self.action_dim]}, "
                f"got {list(noise.shape)}"
            )
        chunk = model.sample_from_prefix(
            prefix.tokens, prefix.valid, observation.state, noise.to(self.device)
        )
        return self.inputs.decode_actions(chunk, self.action_dim), prefix.weights

    def save_pretrained(self, directory: str | Path) -> Path:
        """Write model.safetensors, config.json and tokenizer/ into `directory`."""
        directory = Path(directory)
        state = {k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}
        with atomic.atomic_path(directory / WEIGHTS_FILE) as tmp:
            save_file(state, str(tmp), metadata={VERSION_KEY: str(FORMAT_VERSION)})
        self.inputs.tokenizer.save_pretrained(str(directory / TOKENIZER_DIR))
        loss = dataclasses.asdict(self.loss)
        atomic.write_json(
            directory / CONFIG_FILE,
            {
                VERSION_KEY: FORMAT_VERSION,
                PI0_KEY: dataclasses.asdict(self.model.config),
                "routing": self.model.routing.to_dict(),
                "lora": self.model.lora,
                "normalizer": self.normalizer.config(),
                "loss": {**loss, "time_beta": list(self.loss.time_beta)},
                "prompt_tokens": self.inputs.prompt_tokens,
            },
        )
        return directory

    @classmethod
    def from_pretrained(
        cls, directory: str | Path, device: str | torch.device = "cpu"
    ) -> "Pi0Policy":
        """Rebuild a policy that `save_pretrained` wrote, LoRA adapters included."""
        directory = Path(directory)
        config_path, weights_path = directory / CONFIG_FILE, directory / WEIGHTS_FILE
        meta = read_versioned_json(config_path, FORMAT_VERSION)
        if not weights_path.is_file():
            raise CheckpointError(f"pi0 policy file {weights_path} is missing")
        config = Pi0Config(**meta[PI0_KEY])
        model = RoutedPi0Model(config, Pi0RoutingConfig.from_dict(meta["routing"]))
        if meta["lora"]:
            apply_pi0_lora(model, verbose=False, **meta["lora"])
        normalizer = Normalizer.from_config(meta["normalizer"])
        inputs = Pi0Inputs(
            config, model.routing, directory / TOKENIZER_DIR, normalizer, meta["prompt_tokens"]
        )
        loss = Pi0LossConfig(**{**meta["loss"], "time_beta": tuple(meta["loss"]["time_beta"])})
        policy = cls(model, inputs, loss)
        try:
            policy.load_state_dict(load_file(str(weights_path)))
        except RuntimeError as error:  # a missing, unexpected or reshaped tensor
            raise CheckpointError(
                f"{weights_path} does not match {config_path}: {error}"
            ) from error
        return policy.to(device)
