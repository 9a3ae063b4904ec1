"""The policy: encoders → (router + gated channel fusion | sequence concat) → backbone → expert.

Owns the wiring of the components, the narrow interface (`compute_loss`, `predict_action_chunk`,
`reset`) and checkpoints, and `load_policy`, which opens any exported policy folder for inference
(this policy's or a routed pi0's, `selvla.model.pi0`, imported only for such a folder). State
and actions are normalised here with the normaliser the policy carries in its checkpoint. Knows
nothing of datasets on disk, training loops or the simulator.
"""

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

import torch
from safetensors.torch import load_file, save_file
from torch import nn

from selvla.core import atomic
from selvla.core.constants import ACTION, OBS_STATE, TACTILE_VIEW
from selvla.core.delta_actions import DELTA_ACTION, from_delta, to_delta
from selvla.core.errors import CheckpointError, InvalidValueError
from selvla.core.versioned import VERSION_KEY, read_json, read_versioned_json
from selvla.data.normalizer import Normalizer
from selvla.model.action_expert import ActionExpert
from selvla.model.augmentation import RandomShift
from selvla.model.backbone import Backbone, KVCache
from selvla.model.camera_router import CameraRouter
from selvla.model.config import PolicyConfig
from selvla.model.flow_matching import euler_sample, interpolate, sample_time
from selvla.model.gated_fusion import GatedChannelFusion
from selvla.model.image_encoder import ImageEncoder
from selvla.model.lora import apply_lora
from selvla.model.losses import binary_focal_loss, flow_matching_loss, router_accuracy
from selvla.model.observation import Observation, parse_observation
from selvla.model.prompt_tokenizer import HashedWordTokenizer, PromptEmbedding

if TYPE_CHECKING:
    # Only the type checker imports pi0 here: it needs `transformers`, which this policy does not.
    from selvla.model.pi0.policy import Pi0Policy

FORMAT_VERSION = 1
"""Bumped whenever a checkpoint written by older code would load into different behaviour."""

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
POLICY_KEY = "policy"
"""The `config.json` entry of this policy's config: what `load_policy` knows its folders by."""
PI0_KEY = "pi0"
"""`selvla.model.pi0.policy.PI0_KEY`, the entry of a routed pi0's sizes, named again here so that
telling the folders apart imports no `transformers` (a test pins the two equal)."""


@dataclass
class Prefix:
    """What the backbone made of an observation.

    Attributes:
        cache: per-layer keys/values of the prefix.
        mask: [B, N_prefix] bool, False = padding (prompt padding, missing views in sequences).
        weights: [B, K-1] router weights after masking and skipping, or None without a router.
        logits: [B, K-1] router logits, or None.
        available: [B, K-1] bool, the routed views' sensor masks.
    """

    cache: KVCache
    mask: torch.Tensor
    weights: torch.Tensor | None
    logits: torch.Tensor | None
    available: torch.Tensor


class Policy(nn.Module):
    """A routed (or static-fusion baseline) flow-matching VLA policy."""

    def __init__(self, config: PolicyConfig, normalizer: Normalizer) -> None:
        super().__init__()
        if config.delta_actions and DELTA_ACTION not in normalizer.modes:
            raise InvalidValueError(
                f"a delta_actions policy normalises its chunks with {DELTA_ACTION!r} statistics "
                f"(selvla.data.Dataset.stats computes them); the normaliser has only "
                f"{sorted(normalizer.modes)}"
            )
        dims = config.dims
        self.config = config
        self.normalizer = normalizer
        self.tokenizer = HashedWordTokenizer(dims.vocab_size, dims.prompt_tokens)
        self.augmentation = RandomShift(config.random_shift)
        """Training-mode only; no parameters, so checkpoints do not depend on it."""
        self.tactile_augmentation = RandomShift(config.tactile_shift, col_pad=0)
        """The tactile view's further shift along the finger; training-mode only too."""
        self.image_encoder = ImageEncoder(dims, config.views)
        self.prompt_embedding = PromptEmbedding(dims.vocab_size, dims.prompt_tokens, dims.width)
        self.state_proj = nn.Linear(config.state_dim, dims.width)
        self.backbone = Backbone(dims)
        self.action_expert = ActionExpert(dims, config.horizon, config.action_dim)
        self.fusion = (
            GatedChannelFusion(len(config.routed_views), dims.width)
            if config.fusion == "channel"
            else None
        )
        self.router = CameraRouter(config) if config.has_router else None
        # Built last, so the other modules draw the same initial weights as rgb_only's. Its own
        # embedding rather than a wider state projection keeps state_proj rgb_only's shape.
        self.privileged_proj = nn.Linear(1, dims.width, bias=False) if config.privileged else None
        """The skill ceiling's hidden-variable embedding, added to the state token."""
        self.previous_action_proj = (
            nn.Linear(config.action_dim, dims.width, bias=False) if config.previous_action else None
        )
        """The previous executed action's embedding (normalised as actions), added likewise."""
        self.lora: dict[str, Any] | None = None
        """Set by `apply_lora`; recorded in checkpoints so that loading re-applies it."""

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    @property
    def num_prefix_tokens(self) -> int:
        """Tokens the backbone attends over: image tokens + prompt tokens + 1 state token."""
        dims = self.config.dims
        views = len(self.config.views) if self.config.fusion == "sequence" else 1
        return views * dims.tokens_per_view + dims.prompt_tokens + 1

    def reset(self) -> None:
        """Start of an episode. The policy keeps no state between chunks; kept for the interface."""

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    # ---- prefix ----------------------------------------------------------------------------

    def _view_tokens(
        self, obs: Observation, view: str, keep: torch.Tensor, hard: bool
    ) -> torch.Tensor:
        """Tokens [B, N, D] of `view`, zero for the samples where keep [B] is False.

        With `hard` those samples are not encoded at all; otherwise every sample is encoded and
        multiplied by 0 (the soft path). Both give the same tokens, since a view gated by 0 or
        a missing sensor contributes exactly zero.
        """
        images = obs.images[view]
        # Meta tensors (FLOP counting) carry no values to decide on: encode every sample.
        if not hard or keep.device.type == "meta" or bool(keep.all()):
            return self.image_encoder(images, view) * keep[:, None, None]
        dims = self.config.dims
        if not bool(keep.any()):
            return torch.zeros(
                (len(images), dims.tokens_per_view, dims.width), device=images.device
            )
        encoded = self.image_encoder(images[keep], view)  # dtype follows autocast, if any
        out = encoded.new_zeros((len(images), *encoded.shape[1:]))
        out[keep] = encoded
        return out

    def _sequence_images(self, obs: Observation, hard: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """Baselines: view tokens along the sequence → ([B, V*N, D], mask [B, V*N])."""
        n = self.config.dims.tokens_per_view
        masks = [obs.image_masks[v] for v in self.config.views]
        tokens = [
            self._view_tokens(obs, v, m, hard)
            for v, m in zip(self.config.views, masks, strict=True)
        ]
        # A missing view is zeroed and also hidden from attention, as openpi's image masks do.
        return torch.cat(tokens, dim=1), torch.cat([m[:, None].expand(-1, n) for m in masks], dim=1)

    def _channel_images(
        self, obs: Observation, prompt: torch.Tensor, prompt_mask: torch.Tensor,
        state: torch.Tensor, skip_threshold: float, hard: bool,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:  # fmt: skip
        """Router + gated channel fusion → (fused [B, N, D], weights [B, K-1], logits or None)."""
        cfg = self.config
        assert self.fusion is not None
        available = torch.stack([obs.image_masks[v] for v in cfg.routed_views], dim=1)
        tokens = {
            cfg.anchor_view: self._view_tokens(
                obs, cfg.anchor_view, obs.image_masks[cfg.anchor_view], hard
            )
        }
        if self.router is None:  # channel_concat: every available view at weight 1
            weights, logits = available.to(torch.float32), None
        else:
            read = self.router.reads_view
            if read not in tokens:
                tokens[read] = self._view_tokens(obs, read, obs.image_masks[read], hard)
            weights, logits = self.router(tokens[read], prompt, prompt_mask, state, available)
            if skip_threshold > 0:
                weights = torch.where(weights < skip_threshold, torch.zeros_like(weights), weights)
        for i, view in enumerate(cfg.routed_views):
            if view not in tokens:
                tokens[view] = self._view_tokens(
                    obs, view, (weights[:, i] > 0) & available[:, i], hard
                )
        routed = torch.stack(
            [tokens[v] * available[:, i, None, None] for i, v in enumerate(cfg.routed_views)], dim=1
        )
        return self.fusion(tokens[cfg.anchor_view], routed, weights), weights, logits

    def embed_prefix(
        self, obs: Observation, skip_threshold: float = 0.0, hard: bool = True
    ) -> Prefix:
        """Encode the views, fuse them, embed prompt and state, and run the backbone.

        A privileged policy adds `privileged_proj(±1)` (the hidden variable, 0 → −1, 1 → +1) to
        the state token [B, D]: the token count and everything else stay rgb_only's. A
        `previous_action` policy adds `previous_action_proj` of the normalised previous action
        [B, A] the same way.

        skip_threshold: routed views with a weight below it get weight 0. With `hard`, views
        whose weight is 0 (or whose sensor is missing) are not encoded at all; without it they
        are encoded and multiplied by 0, the soft path that hard skipping must reproduce.
        """
        cfg = self.config
        state = self.normalizer.normalize(OBS_STATE, obs.state)
        ids, prompt_mask = (t.to(self.device) for t in self.tokenizer(obs.prompts))
        prompt = self.prompt_embedding(ids)
        available = torch.stack([obs.image_masks[v] for v in cfg.routed_views], dim=1)
        weights = logits = None
        if cfg.fusion == "sequence":
            images, image_mask = self._sequence_images(obs, hard)
        else:
            images, weights, logits = self._channel_images(
                obs, prompt, prompt_mask, state, skip_threshold, hard
            )
            image_mask = torch.ones(images.shape[:2], dtype=torch.bool, device=images.device)
            if self.router is None:
                weights = None  # fixed ones are not router output
        state_token = self.state_proj(state)
        if self.privileged_proj is not None:
            assert obs.privileged is not None  # parse_observation requires it
            state_token = state_token + self.privileged_proj(2 * obs.privileged - 1)
        if self.previous_action_proj is not None:
            assert obs.previous_action is not None  # parse_observation requires it
            previous = self.normalizer.normalize(ACTION, obs.previous_action)
            state_token = state_token + self.previous_action_proj(previous)
        tokens = torch.cat([images, prompt, state_token[:, None]], dim=1)
        state_mask = torch.ones((len(state), 1), dtype=torch.bool, device=state.device)
        mask = torch.cat([image_mask, prompt_mask, state_mask], dim=1)
        return Prefix(self.backbone(tokens, mask), mask, weights, logits, available)

    # ---- interface -------------------------------------------------------------------------

    def compute_loss(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        """Training loss of one batch of the data contract.

        batch: images [B, S, S, 3] uint8 per view, state [B, 7], action [B, H, 7],
        action_is_pad [B, H], task list[str], camera labels [B, K-1] when the router is
        supervised (routing_loss_weight > 0), and observation.privileged [B, 1] for a
        privileged policy. Returns (L_action + λ·L_routing, float metrics).
        In training mode every view is randomly shifted first when `random_shift` > 0, and the
        tactile view along its rows when `tactile_shift` > 0; in eval mode (a validation loss)
        the images are used as they are.
        """
        cfg = self.config
        obs = parse_observation(batch, cfg, self.device, training=True)
        if self.training:
            obs.images = {view: self._augmented(view, x) for view, x in obs.images.items()}
        if cfg.has_router and cfg.routing_loss_weight > 0 and obs.camera_labels is None:
            raise InvalidValueError(
                f"routing_loss_weight={cfg.routing_loss_weight} needs camera labels in the batch "
                "(load the dataset with labels=...), or set routing_loss_weight=0 (no labels)"
            )
        assert obs.actions is not None
        prefix = self.embed_prefix(obs, hard=False)
        actions = self._encode_actions(obs.actions, obs.state)
        is_pad = obs.action_is_pad
        if is_pad is None:
            is_pad = torch.zeros(actions.shape[:2], dtype=torch.bool, device=actions.device)
        k = cfg.flow_samples  # each observation's prefix serves k noise and time draws
        cache = [(keys.repeat_interleave(k, 0), values.repeat_interleave(k, 0))
                 for keys, values in prefix.cache]  # fmt: skip
        actions, is_pad = actions.repeat_interleave(k, 0), is_pad.repeat_interleave(k, 0)
        noise = torch.randn_like(actions)
        t = sample_time(len(actions), cfg.time_beta, actions.device)
        noisy, target = interpolate(actions, noise, t)
        velocity = self.action_expert(noisy, t, cache, prefix.mask.repeat_interleave(k, 0))
        loss_action = flow_matching_loss(velocity, target, is_pad)
        loss = loss_action
        metrics = {"loss_action": float(loss_action.detach())}
        if prefix.weights is not None:
            for view, w in zip(cfg.routed_views, prefix.weights.mean(0).tolist(), strict=True):
                metrics[f"router_weight/{view}"] = w
        if prefix.weights is not None and obs.camera_labels is not None:
            kind = {"logits": prefix.logits} if cfg.router_activation == "sigmoid" else {
                "probs": prefix.weights}  # fmt: skip
            loss_routing = binary_focal_loss(
                obs.camera_labels, cfg.focal_alpha, cfg.focal_gamma, valid=prefix.available, **kind
            )
            if cfg.routing_loss_weight > 0:
                loss = loss + cfg.routing_loss_weight * loss_routing
            metrics["loss_routing"] = float(loss_routing.detach())
            metrics["router_accuracy"] = float(
                router_accuracy(prefix.weights, obs.camera_labels, prefix.available)
            )
        metrics["loss"] = float(loss.detach())
        return loss, metrics

    def _augmented(self, view: str, images: torch.Tensor) -> torch.Tensor:
        """One view's training images [B, S, S, 3], randomly shifted (each RandomShift leaves
        them as they are at 0 pixels)."""
        images = self.augmentation(images)
        return self.tactile_augmentation(images) if view == TACTILE_VIEW else images

    @torch.no_grad()
    def predict_action_chunk(
        self, obs: Mapping[str, Any], noise: torch.Tensor | None = None, skip: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Sample one action chunk with `flow_steps` Euler steps; the prefix is computed once.

        obs: the batch dict without actions. noise: [B, H, A], or None: drawn from the global
        RNG and scaled by `config.noise_temperature`.
        Routed views whose weight is under `config.skip_threshold` get weight 0 and, with `skip`,
        are not encoded at all (without it: encoded and multiplied by 0, the reference path).
        Returns (actions [B, H, A] float32 in raw units, router weights [B, K-1] or None).
        """
        cfg = self.config
        parsed = parse_observation(obs, cfg, self.device)
        prefix = self.embed_prefix(parsed, skip_threshold=cfg.skip_threshold, hard=skip)
        shape = (parsed.batch_size, cfg.horizon, cfg.action_dim)
        if noise is None:
            noise = torch.randn(shape, device=self.device) * cfg.noise_temperature
        elif tuple(noise.shape) != shape:
            raise InvalidValueError(
                f"noise: expected float32{list(shape)}, got {list(noise.shape)}"
            )

        def velocity(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            return self.action_expert(x, t, prefix.cache, prefix.mask)

        actions = euler_sample(velocity, noise.to(self.device), cfg.flow_steps)
        return self._decode_actions(actions, parsed.state), prefix.weights

    def _encode_actions(self, actions: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Raw action chunks [B, H, A] → what the flow generates: normalised absolute targets,
        or for a `delta_actions` policy normalised offsets from `state` [B, A]."""
        if self.config.delta_actions:
            return self.normalizer.normalize(DELTA_ACTION, to_delta(actions, state))
        return self.normalizer.normalize(ACTION, actions)

    def _decode_actions(self, generated: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """The inverse of `_encode_actions`: float32 [B, H, A] absolute targets in raw units."""
        if self.config.delta_actions:
            delta = self.normalizer.unnormalize(DELTA_ACTION, generated)
            return from_delta(delta, state.to(delta.dtype)).float()
        return self.normalizer.unnormalize(ACTION, generated).float()

    # ---- checkpoints -----------------------------------------------------------------------

    def save_pretrained(self, directory: str | Path) -> Path:
        """Write `model.safetensors` + `config.json` (format version, policy config, normaliser
        config, LoRA settings) into `directory`, each file atomically."""
        directory = Path(directory)
        state = {k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}
        with atomic.atomic_path(directory / WEIGHTS_FILE) as tmp:
            save_file(state, str(tmp), metadata={VERSION_KEY: str(FORMAT_VERSION)})
        atomic.write_json(
            directory / CONFIG_FILE,
            {
                VERSION_KEY: FORMAT_VERSION,
                POLICY_KEY: self.config.to_dict(),
                "normalizer": self.normalizer.config(),
                "lora": self.lora,
            },
        )
        return directory

    @classmethod
    def from_pretrained(cls, directory: str | Path, device: str | torch.device = "cpu") -> "Policy":
        """Rebuild a policy saved by `save_pretrained`, LoRA adapters included."""
        directory = Path(directory)
        config_path, weights_path = directory / CONFIG_FILE, directory / WEIGHTS_FILE
        meta = read_versioned_json(config_path, FORMAT_VERSION)
        if not weights_path.is_file():
            raise CheckpointError(f"checkpoint file {weights_path} is missing")
        policy = cls(
            PolicyConfig.from_dict(meta[POLICY_KEY]), Normalizer.from_config(meta["normalizer"])
        )
        if meta.get("lora"):
            apply_lora(policy, verbose=False, **meta["lora"])
        state = load_file(str(weights_path))
        try:
            missing, unexpected = policy.load_state_dict(state, strict=False)
        except RuntimeError as error:  # a tensor of another shape
            raise CheckpointError(
                f"{weights_path} does not match {config_path}: {error}"
            ) from error
        if missing or unexpected:
            raise CheckpointError(
                f"{weights_path} does not match {config_path}: missing {sorted(missing)[:5]}, "
                f"unexpected {sorted(unexpected)[:5]}"
            )
        return policy.to(device)


LoadedPolicy: TypeAlias = "Policy | Pi0Policy"
"""What `load_policy` returns: an `InferencePolicy` whose `config` names its views, anchor and
routed views, horizon, the robot's action and state dims, preset name, and whether it reads
`observation.privileged` or `observation.previous_action`."""


def load_policy(directory: str | Path, device: str | torch.device = "cpu") -> LoadedPolicy:
    """The policy an exported folder holds, in eval mode on `device`.

    The folder's `config.json` says which: SelVLA's own (`Policy.save_pretrained` writes its
    config under "policy") or a routed pi0 (`Pi0Policy.save_pretrained` writes pi0's sizes
    under "pi0"). Anything else is a `CheckpointError` naming the folder.
    """
    directory = Path(directory)
    meta = read_json(directory / CONFIG_FILE, f"{directory} is not an exported policy folder")
    keys = sorted(meta) if isinstance(meta, dict) else []
    if POLICY_KEY in keys:
        return Policy.from_pretrained(directory, device).eval()
    if PI0_KEY in keys:
        from selvla.model.pi0.policy import Pi0Policy

        return Pi0Policy.from_pretrained(directory, device).eval()
    raise CheckpointError(
        f"{directory} holds neither SelVLA's policy nor a routed pi0: its {CONFIG_FILE} has "
        f"no {POLICY_KEY!r} or {PI0_KEY!r} entry (keys: {keys})"
    )


def encoded_image_size(policy: LoadedPolicy) -> int | None:
    """The image side `policy` encodes, or None for a routed pi0, which resizes any image to
    SigLIP's side itself (so only the run that trained it can say what it was trained on)."""
    return policy.config.dims.image_size if isinstance(policy, Policy) else None
