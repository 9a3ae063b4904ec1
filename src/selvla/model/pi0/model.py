"""The pi0 model (LeRobot 0.6's PI0Pytorch) on `transformers`' PaliGemma, SigLIP and Gemma.

    prefix = [SigLIP(view_1) … SigLIP(view_V) ; embed(prompt)]            (VLM width)
    suffix = [state_proj(state) ; MLP(action_in_proj(x_t), time_emb(t))]  (expert width)
    v(x_t, t) = action_out_proj(expert tokens of the actions after the joint layers)

The VLM is `transformers`' `PaliGemmaModel` (its SigLIP vision tower, projector and Gemma), the
expert a second `GemmaModel` without token embedding; `joint_attention` runs their layers
together under `attention_masks.pi0_attention`. Training runs prefix and suffix jointly in one
pass; sampling fills a KV cache with the prefix once, then runs the suffix alone at each of the
Euler steps of `selvla.model.flow_matching` (t = 1 noise → t = 0 actions, x_t = t·ε + (1-t)·a,
target ε - a). One dtype for the whole model (mixed precision is the training loop's business).
Knows nothing of checkpoint files, tokenisers, normalisation or the camera router (which
`routed_model.RoutedPi0Model` puts in front of the prefix by overriding `embed_prefix` and
`sample_actions`).
"""

import torch
import torch.nn.functional as F
from torch import nn
from transformers.models.gemma.modeling_gemma import GemmaModel
from transformers.models.paligemma.modeling_paligemma import PaliGemmaModel

from selvla.core.errors import InvalidValueError
from selvla.model.flow_matching import euler_sample, interpolate
from selvla.model.pi0.attention_masks import block_attention, pi0_attention, token_positions
from selvla.model.pi0.config import Pi0Config
from selvla.model.pi0.hf_configs import expert_config, paligemma_config
from selvla.model.pi0.joint_attention import KVCache, joint_forward
from selvla.model.pi0.observation import Pi0Observation
from selvla.model.time_embedding import time_embedding


class Pi0Model(nn.Module):
    """Velocity field v(x_t, t | observation) of pi0 and its sampler.

    Dims: B batch, V views, N tokens per view, L prompt tokens, P = V·N + L prefix tokens,
    H horizon, A action_dim, D VLM width, W expert width.
    """

    def __init__(self, config: Pi0Config) -> None:
        super().__init__()
        self.config = config
        self.vlm = PaliGemmaModel(paligemma_config(config))
        self.expert = GemmaModel(expert_config(config))
        # The expert reads the suffix projections, never token ids (LeRobot drops it too); None
        # rather than `del`, so that `get_input_embeddings()` still answers.
        self.expert.embed_tokens = None  # type: ignore[assignment]
        width = config.expert_width
        self.state_proj = nn.Linear(config.state_dim, width)
        self.action_in_proj = nn.Linear(config.action_dim, width)
        self.action_time_mlp_in = nn.Linear(2 * width, width)
        self.action_time_mlp_out = nn.Linear(width, width)
        self.action_out_proj = nn.Linear(width, config.action_dim)
        self.lora: dict[str, int] | None = None
        """{"rank", "alpha"} once `lora.apply_pi0_lora` has inserted adapters, else None."""
        self.gradient_checkpointing = False
        """Recompute each joint layer in the backward pass instead of keeping its activations
        (training with gradients only); the training loop turns it on for a GPU."""

    @property
    def _models(self) -> tuple[GemmaModel, GemmaModel]:
        return self.vlm.language_model, self.expert

    @property
    def dtype(self) -> torch.dtype:
        """The one dtype of every parameter; inputs are cast to it."""
        return self.state_proj.weight.dtype

    def embed_images(self, pixels: torch.Tensor) -> torch.Tensor:
        """pixels: [M, 3, S, S] in [-1, 1] → SigLIP tokens after the projector [M, N, D]."""
        features = self.vlm.vision_tower(pixel_values=pixels.to(self.dtype)).last_hidden_state
        return self.vlm.multi_modal_projector(features)

    def embed_prompt(self, tokens: torch.Tensor) -> torch.Tensor:
        """tokens: [B, L] ids → [B, L, D]; Gemma's embed_tokens multiplies by sqrt(D) itself
        (transformers >= 5.4)."""
        return self.vlm.language_model.embed_tokens(tokens).to(self.dtype)

    def embed_prefix(self, obs: Pi0Observation) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns (prefix [B, P, D], valid [B, P] bool); an absent view's tokens are padding."""
        obs.check(self.config)
        batch, views = obs.image_masks.shape
        images = self.embed_images(obs.images.flatten(0, 1))  # [B·V, N, D]
        tokens_per_view = images.shape[1]
        images = images.reshape(batch, views * tokens_per_view, -1)
        image_valid = obs.image_masks.repeat_interleave(tokens_per_view, dim=1)
        prefix = torch.cat([images, self.embed_prompt(obs.tokens)], dim=1)
        return prefix, torch.cat([image_valid, obs.token_mask], dim=1)

    def embed_suffix(self, state: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """state: [B, state_dim]; x_t: [B, H, A]; t: [B] → suffix [B, 1 + H, W]."""
        c = self.config
        if x_t.ndim != 3 or x_t.shape[1:] != (c.horizon, c.action_dim):
            raise InvalidValueError(
                f"pi0 noisy actions: expected float[B, {c.horizon}, {c.action_dim}], "
                f"got {list(x_t.shape)}"
            )
        # From float32 t whatever the weights' dtype, as LeRobot does: in bf16, t = 0.9 would
        # be 0.8984 and the embedding's fast sines far off.
        time = time_embedding(t.float(), c.expert_width, c.min_period, c.max_period)
        time = time.to(self.dtype)
        actions = self.action_in_proj(x_t.to(self.dtype))
        mixed = torch.cat([actions, time[:, None].expand_as(actions)], dim=-1)
        actions = self.action_time_mlp_out(F.silu(self.action_time_mlp_in(mixed)))
        return torch.cat([self.state_proj(state.to(self.dtype))[:, None], actions], dim=1)

    def hidden_states(
        self, prefix: torch.Tensor, prefix_valid: torch.Tensor, suffix: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The joint pass: prefix [B, P, D], prefix_valid [B, P], suffix [B, 1 + H, W] →
        (prefix out [B, P, D], suffix out [B, 1 + H, W]), both after their final RMSNorm."""
        mask, positions = pi0_attention(prefix_valid, suffix.shape[1] - 1)
        recompute = self.gradient_checkpointing and self.training and torch.is_grad_enabled()
        (prefix_out, suffix_out), _ = joint_forward(
            self._models, [prefix, suffix], mask, positions, recompute=recompute
        )
        assert prefix_out is not None and suffix_out is not None
        return prefix_out, suffix_out

    def joint_velocity(
        self,
        prefix: torch.Tensor,
        prefix_valid: torch.Tensor,
        state: torch.Tensor,
        x_t: torch.Tensor,
        t: torch.Tensor,
    ) -> torch.Tensor:
        """Velocity from one joint pass over a given prefix [B, P, D], valid [B, P]:
        state [B, state_dim], x_t [B, H, A], t [B] → v [B, H, A]."""
        _, suffix_out = self.hidden_states(prefix, prefix_valid, self.embed_suffix(state, x_t, t))
        return self.action_out_proj(suffix_out[:, 1:])

    def forward(self, obs: Pi0Observation, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Velocity from one joint pass (training): x_t [B, H, A], t [B] → v [B, H, A]."""
        prefix, valid = self.embed_prefix(obs)
        return self.joint_velocity(prefix, valid, obs.state, x_t, t)

    def compute_loss(
        self, obs: Pi0Observation, actions: torch.Tensor, noise: torch.Tensor, t: torch.Tensor
    ) -> torch.Tensor:
        """actions, noise: [B, H, A]; t: [B] → squared error [B, H, A] of v against ε - a."""
        x_t, target = interpolate(actions, noise, t)
        return (self(obs, x_t, t) - target).square()

    def prefix_cache(self, prefix: torch.Tensor, prefix_valid: torch.Tensor) -> KVCache:
        """prefix [B, P, D], prefix_valid [B, P] → every VLM layer's keys and values."""
        one_block = torch.zeros(prefix_valid.shape[1], dtype=torch.long, device=prefix.device)
        mask = block_attention(prefix_valid, one_block)
        _, cache = joint_forward(self._models, [prefix, None], mask, token_positions(prefix_valid))
        return cache

    def cached_velocity(
        self,
        cache: KVCache,
        prefix_valid: torch.Tensor,
        state: torch.Tensor,
        x_t: torch.Tensor,
        t: torch.Tensor,
    ) -> torch.Tensor:
        """One Euler step's velocity from the prefix cache: x_t [B, H, A], t [B] → v [B, H, A]."""
        suffix = self.embed_suffix(state, x_t, t)
        mask, positions = pi0_attention(prefix_valid, x_t.shape[1])
        rows = slice(prefix_valid.shape[1], None)  # the suffix's queries, every key
        (_, suffix_out), _ = joint_forward(
            self._models, [None, suffix], mask[:, rows], positions[:, rows], cache
        )
        assert suffix_out is not None
        return self.action_out_proj(suffix_out[:, 1:])

    @torch.no_grad()
    def sample_actions(self, obs: Pi0Observation, noise: torch.Tensor) -> torch.Tensor:
        """noise ε: [B, H, A] → the action chunk [B, H, A] after `flow_steps` Euler steps."""
        prefix, valid = self.embed_prefix(obs)
        return self.sample_from_prefix(prefix, valid, obs.state, noise)

    @torch.no_grad()
    def sample_from_prefix(
        self, prefix: torch.Tensor, prefix_valid: torch.Tensor, state: torch.Tensor,
        noise: torch.Tensor,
    ) -> torch.Tensor:  # fmt: skip
        """`sample_actions` from an embedded prefix [B, P, D], valid [B, P]: the prefix fills
        the KV cache once, then each Euler step runs the suffix alone."""
        cache = self.prefix_cache(prefix, prefix_valid)

        def velocity(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            return self.cached_velocity(cache, prefix_valid, state, x_t, t)

        # The integration runs in float32 whatever the weights' dtype, as LeRobot's does.
        return euler_sample(velocity, noise.float(), self.config.flow_steps)
