"""pi0 with the Camera Router and gated channel fusion in front of its prefix (paper III-B).

    F_v    = projector(SigLIP(view v))                                  [B, N, D] per view
    w      = CameraRouter([AttnPool(embed(prompt)) ; MeanPool(F_wrist)])      [B, K-1]
    F_fused = Linear(K·D → D)([F_wrist ; γ_ext ⊙ w_ext F_ext ; … ; γ_tac ⊙ w_tac F_tac])
    prefix = [F_fused ; embed(prompt)]: one view of N tokens (256 at 224 px), not K views

The router and fusion are the project's own `CameraRouter` and `GatedChannelFusion`, at the
VLM width D: they act on SigLIP's tokens after PaliGemma's projector, where the wrist tokens
are what a pretrained pi0's Gemma reads and where the prompt embeddings share their width.

Initialisation: `GatedChannelFusion.pass_anchor_through` (projection [I | 0 … 0], no bias), so
that a pretrained pi0 starts from its own prefix on the wrist view: at init the routed model's
action chunk is the unrouted pi0's on the wrist camera alone, whatever the other views show.

Encoding runs in two batched SigLIP calls: the views the router reads (the anchor, and the
external view for "external_prompt"), then the other routed views. With hard skipping (always
when sampling) a routed view whose weight is 0 (under `skip_threshold`, or an absent sensor) is
not encoded for that sample; the soft path encodes every view and multiplies by 0, with the
same tokens. The fused tokens are padding only where every view is absent. Knows nothing of
checkpoint files, tokenisers or the routing loss.
"""

from dataclasses import dataclass

import torch

from selvla.core.errors import InvalidValueError
from selvla.model.camera_router import CameraRouter
from selvla.model.gated_fusion import GatedChannelFusion
from selvla.model.pi0.config import Pi0Config
from selvla.model.pi0.model import Pi0Model
from selvla.model.pi0.observation import Pi0Observation
from selvla.model.pi0.routing_config import Pi0RoutingConfig

ROUTING_MODULES = ("router", "fusion")
"""The modules a routed pi0 adds to pi0's; a LeRobot pi0 checkpoint has none of their tensors."""


@dataclass(frozen=True)
class RoutedPrefix:
    """The prefix of one observation and the routing that made it.

    Attributes:
        tokens: [B, N + L, D], the fused view then the prompt.
        valid: [B, N + L] bool, False = padding.
        weights: [B, K-1] router weights after masking and skipping.
        logits: [B, K-1] router logits, for the routing loss.
        available: [B, K-1] bool, the routed views' image masks.
    """

    tokens: torch.Tensor
    valid: torch.Tensor
    weights: torch.Tensor
    logits: torch.Tensor
    available: torch.Tensor


class RoutedPi0Model(Pi0Model):
    """pi0 whose prefix holds one fused view of the `routing.views` cameras.

    Dims: B batch, V = K views (in `routing.views` order), N tokens per view, L prompt tokens,
    D VLM width, H horizon, A action_dim.
    """

    def __init__(self, config: Pi0Config, routing: Pi0RoutingConfig | None = None) -> None:
        super().__init__(config)
        self.routing = routing or Pi0RoutingConfig()
        self.router = CameraRouter(self.routing.router_config(config.width, config.state_dim))
        self.fusion = GatedChannelFusion(len(self.routing.routed_views), config.width)
        self.fusion.pass_anchor_through()

    def _encode(
        self, obs: Pi0Observation, views: list[int], keep: torch.Tensor, hard: bool
    ) -> dict[int, torch.Tensor]:
        """Tokens [B, N, D] of each of `views` (indices into obs.images' V axis), zero for the
        samples where keep [B, len(views)] is False. With `hard` only the kept images go through
        SigLIP, in one call (none if none is kept); without, every image does and is zeroed."""
        if not views:
            return {}
        images = obs.images[:, views]
        batch = len(images)
        # Meta tensors (FLOP counting) carry no values to decide on: encode every image.
        if not hard or keep.device.type == "meta" or bool(keep.all()):
            tokens = self.embed_images(images.flatten(0, 1)).unflatten(0, (batch, len(views)))
            tokens = tokens * keep[..., None, None]
        else:
            shape = (batch, len(views), self.config.image_tokens, self.config.width)
            tokens = torch.zeros(shape, dtype=self.dtype, device=images.device)
            if bool(keep.any()):
                tokens[keep] = self.embed_images(images[keep])
        return dict(zip(views, tokens.unbind(1), strict=True))

    def route_prefix(
        self, obs: Pi0Observation, skip_threshold: float = 0.0, hard: bool = False
    ) -> RoutedPrefix:
        """Encode, route and fuse the views, and embed the prompt.

        skip_threshold: routed views whose weight is below it get weight 0. hard: views of
        weight 0 are not encoded (else encoded and multiplied by 0: the soft path, training's).
        """
        obs.check(self.config)
        routing = self.routing
        if obs.images.shape[1] != len(routing.views):
            raise InvalidValueError(
                f"routed pi0 observation images: expected {len(routing.views)} views "
                f"{routing.views} in that order, got {obs.images.shape[1]}"
            )
        index = {view: i for i, view in enumerate(routing.views)}
        anchor, reads = index[routing.anchor_view], index[self.router.reads_view]
        routed = [index[v] for v in routing.routed_views]
        first = sorted({anchor, reads})
        tokens = self._encode(obs, first, obs.image_masks[:, first], hard)  # view → [B, N, D]
        prompt = self.embed_prompt(obs.tokens)
        available = obs.image_masks[:, routed]
        state = obs.state.to(self.dtype)
        weights, logits = self.router(tokens[reads], prompt, obs.token_mask, state, available)
        if skip_threshold > 0:
            weights = torch.where(weights < skip_threshold, torch.zeros_like(weights), weights)
        keep = torch.zeros_like(obs.image_masks)
        keep[:, routed] = (weights > 0) & available
        rest = [i for i in routed if i not in first]
        tokens |= self._encode(obs, rest, keep[:, rest], hard)
        gated = torch.stack([tokens[i] for i in routed], dim=1)  # [B, K-1, N, D]
        fused = self.fusion(tokens[anchor], gated, weights)
        image_valid = obs.image_masks.any(dim=1)[:, None].expand(-1, fused.shape[1])
        return RoutedPrefix(
            tokens=torch.cat([fused, prompt], dim=1),
            valid=torch.cat([image_valid, obs.token_mask], dim=1),
            weights=weights,
            logits=logits,
            available=available,
        )

    def embed_prefix(self, obs: Pi0Observation) -> tuple[torch.Tensor, torch.Tensor]:
        """The soft path's prefix [B, N + L, D] and valid [B, N + L] (training's joint pass)."""
        prefix = self.route_prefix(obs)
        return prefix.tokens, prefix.valid

    @torch.no_grad()
    def sample_actions(self, obs: Pi0Observation, noise: torch.Tensor) -> torch.Tensor:
        """noise ε: [B, H, A] → the action chunk [B, H, A]; routed views whose weight is under
        `routing.skip_threshold` (or whose sensor is absent) are not encoded."""
        prefix = self.route_prefix(obs, self.routing.skip_threshold, hard=True)
        return self.sample_from_prefix(prefix.tokens, prefix.valid, obs.state, noise)
