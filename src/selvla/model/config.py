"""Policy configuration: one frozen dataclass, model sizes and the named experiment presets.

Owns every hyper-parameter of the model and its validation. Knows nothing of datasets, training
loops or the simulator; the views it names come from `selvla.core.constants`.

Presets (each ablation changes one thing relative to its neighbour):
    rgb_only               wrist + external tokens along the sequence (pi0's default, no sensors)
    static_multimodal      all four views along the sequence (4x the image tokens)
    channel_concat         channel fusion of all views with every weight 1, no router
    router_wrist_prompt    the paper: router on wrist tokens + prompt, gated channel fusion
    router_wrist_state     router ablation: wrist tokens + robot state
    router_external_prompt router ablation: external tokens + prompt
    privileged             rgb_only + the simulator's hidden variable in the state token: the
                           RGB policies' ceiling (what perfect perception would give them)
    privileged_router      router_wrist_prompt + the hidden variable: the sensor policies'
                           skill ceiling (every view they read, and the decision for free)
"""

import dataclasses
from dataclasses import dataclass
from typing import Any

from selvla.core.constants import ACTION_DIM, ANCHOR_VIEW, ROUTED_VIEWS, STATE_DIM, VIEWS
from selvla.core.errors import InvalidValueError, check_name

FUSIONS = ("sequence", "channel")
ROUTER_INPUTS = ("none", "wrist_prompt", "wrist_state", "external_prompt")
ROUTER_ACTIVATIONS = ("softmax", "sigmoid")
ENCODER_KINDS = ("conv", "vit")
CONV_STRIDES = (16, 8, 4)
"""Downsampling the conv stem can do: a 4x4/4 patchify conv, then two 3x3 convs of stride 2 or 1."""


@dataclass(frozen=True)
class ModelSize:
    """Widths and depths of every module; `SIZES` holds the named ones.

    Attributes:
        image_size: square input side in pixels; images of another size are rejected.
        encoder: "conv" (a strided conv stem, tokens = (image_size / conv_stride)^2) or "vit"
            (patch ViT, tokens = (image_size / patch_size)^2).
        encoder_width / encoder_depth / encoder_heads / encoder_mlp / patch_size: ViT dims
            (the conv stem uses only encoder_width as its last channel count).
        conv_stride: total downsampling of the conv stem, one of `CONV_STRIDES`: 16 (its two
            3x3 convs have stride 2), 8 (the last keeps stride 1) or 4 (both keep stride 1).
            Set per policy through `PolicyConfig.token_grid`, not in a named size.
        keypoints: spatial-softmax keypoints of the conv stem (`SpatialSoftmax`), read from
            its middle feature map and embedded as one more token per view; 0 = none. Set
            per policy through `PolicyConfig.keypoints`.
        width: D, the backbone width every image and prompt token is projected to.
        depth: backbone layers; the action expert has as many (it reads one KV cache per layer).
        heads / kv_heads / head_dim: attention shape shared by backbone and expert (pi0 style).
        mlp: hidden width of the backbone's gated MLP.
        expert_width / expert_mlp: the action expert's own width and MLP width.
        router_hidden: hidden width of the router MLP.
        prompt_tokens: prompts are padded or truncated to this many tokens.
        vocab_size: hashed-word vocabulary buckets (unseen words land in some bucket).
    """

    image_size: int
    encoder: str
    encoder_width: int
    encoder_depth: int
    encoder_heads: int
    encoder_mlp: int
    patch_size: int
    width: int
    depth: int
    heads: int
    kv_heads: int
    head_dim: int
    mlp: int
    expert_width: int
    expert_mlp: int
    router_hidden: int
    prompt_tokens: int
    vocab_size: int
    conv_stride: int = 16
    keypoints: int = 0

    def __post_init__(self) -> None:
        check_name("encoder kind", self.encoder, ENCODER_KINDS)
        for name in ("image_size", "encoder_width", "width", "depth", "heads", "kv_heads"):
            if getattr(self, name) <= 0:
                raise InvalidValueError(f"model size {name}={getattr(self, name)} must be > 0")
        if self.heads % self.kv_heads:
            raise InvalidValueError(f"heads={self.heads} must be a multiple of kv_heads")
        if self.conv_stride not in CONV_STRIDES:
            raise InvalidValueError(
                f"conv_stride={self.conv_stride} must be one of {list(CONV_STRIDES)}"
            )
        if self.image_size % self.stride:
            raise InvalidValueError(
                f"image_size={self.image_size} must be a multiple of {self.stride} for a "
                f"{self.encoder} encoder"
            )
        if not isinstance(self.keypoints, int) or self.keypoints < 0:
            raise InvalidValueError(f"keypoints={self.keypoints!r} must be an int >= 0")
        if self.keypoints and self.encoder != "conv":
            raise InvalidValueError(
                f"keypoints={self.keypoints}: spatial-softmax keypoints read the conv stem's "
                f"feature map; a {self.encoder} encoder has none"
            )
        if self.prompt_tokens < 2 or self.vocab_size < 3:
            raise InvalidValueError("prompt_tokens must be >= 2 and vocab_size >= 3")

    @property
    def stride(self) -> int:
        """Pixels per token side: `conv_stride` for the conv stem, `patch_size` for the ViT."""
        return self.conv_stride if self.encoder == "conv" else self.patch_size

    @property
    def token_grid(self) -> int:
        """Tokens per image side."""
        return self.image_size // self.stride

    @property
    def tokens_per_view(self) -> int:
        """N: image tokens one view contributes (the grid, and the keypoint token if any)."""
        return self.token_grid**2 + (1 if self.keypoints else 0)


SIZES = {
    # Unit tests: a few thousand parameters per module, milliseconds per step.
    "tiny": ModelSize(
        image_size=32, encoder="conv", encoder_width=16, encoder_depth=0, encoder_heads=1,
        encoder_mlp=0, patch_size=16, width=32, depth=2, heads=2, kv_heads=2, head_dim=16,
        mlp=64, expert_width=16, expert_mlp=32, router_hidden=32, prompt_tokens=12,
        vocab_size=512,
    ),
    # Default: trains on ~30k frames of 64 px images on 2 CPU cores in tens of minutes.
    "cpu": ModelSize(
        image_size=64, encoder="conv", encoder_width=96, encoder_depth=0, encoder_heads=1,
        encoder_mlp=0, patch_size=16, width=128, depth=4, heads=4, kv_heads=4, head_dim=32,
        mlp=256, expert_width=64, expert_mlp=128, router_hidden=128, prompt_tokens=24,
        vocab_size=4096,
    ),
    # pi0 scale, for FLOP counts on the meta device only: SigLIP-So400m/14 at 224 px,
    # Gemma-2B backbone (2048 wide, 18 layers, 8 heads of 256, one KV head, MLP 16384),
    # Gemma-300M action expert (1024 wide, MLP 4096), 48 prompt tokens.
    "pi0": ModelSize(
        image_size=224, encoder="vit", encoder_width=1152, encoder_depth=27, encoder_heads=16,
        encoder_mlp=4304, patch_size=14, width=2048, depth=18, heads=8, kv_heads=1,
        head_dim=256, mlp=16384, expert_width=1024, expert_mlp=4096, router_hidden=1024,
        prompt_tokens=48, vocab_size=257152,
    ),
}  # fmt: skip


@dataclass(frozen=True)
class PolicyConfig:
    """Everything that defines a policy; saved as JSON inside every checkpoint.

    Attributes:
        name: the preset it came from (informational).
        size: a key of `SIZES`.
        views: the cameras the policy consumes, in order; must include `anchor_view`.
        anchor_view: always on, never gated; the router reads it.
        fusion: "sequence" (view tokens concatenated along the sequence) or "channel"
            (anchor + gated views concatenated along channels, Linear(K*D -> D)).
        router: router inputs, or "none" (channel fusion then uses weight 1 for every view).
        router_activation: "softmax" over routed views (paper) or per-view "sigmoid".
        router_temperature: logits are divided by it before the activation.
        routing_loss_weight: lambda of L = L_action + lambda * L_routing; 0 = "no labels".
        focal_alpha / focal_gamma: focal loss alpha and beta (paper: 0.25, 2).
        skip_threshold: at inference, routed views whose weight is below it are not encoded and
            get weight 0; 0 disables hard skipping (the paper's soft gating).
        horizon: H, action steps per chunk (16 at 15 Hz ~ 1 s).
        flow_steps: Euler steps at inference (pi0: 10).
        noise_temperature: scale of the noise the sampler starts from when the caller gives
            none: 1 samples the distribution the flow was trained on (pi0); below 1 samples
            nearer its mode, and 0 makes the chunk a deterministic function of the observation.
            An inference setting: training never reads it.
        time_beta: (a, b) of the Beta distribution flow-matching times are drawn from.
        flow_samples: noise and time draws per observation in the flow-matching loss. The
            prefix (views, router, backbone) is computed once per observation and its keys and
            values are repeated, so one backbone pass supervises this many velocity targets
            (the action expert runs on all of them). Training only. 1 is pi0's; 4, the
            default, gained 11.4 points [+1.7, +21.1] of closed-loop success over 1 on the
            validation seeds at 1.47x the time per step (`selvla bench competence`,
            results/competence_flow_samples_4.json, model_speed_flow_samples.json).
        state_dim / action_dim: robot dimensions.
        token_grid: image tokens per side of one view (N = token_grid^2); 0 keeps the model
            size's own (image_size / 16 for the conv stem: 4x4 at 64 px). The conv stem also
            gives image_size / 8 (8x8 = 64 tokens at 64 px) and image_size / 4; a ViT only its
            own (change its patch_size instead). The backbone's prefix grows with N.
        keypoints: spatial-softmax keypoints per view (`ModelSize.keypoints`; Levine et al.
            2016, the image encoder of robomimic and Diffusion Policy): K expected (x, y)
            positions of learned features, embedded as one extra token per view, so the policy
            reads where things are in the image at finer than a token's 16 px. 0 = none (the
            default); conv encoders only.
        random_shift: pad in pixels of the random-shift augmentation (DrQ, Diffusion Policy),
            applied to every view in `compute_loss` while the module is in training mode, never
            at inference; 0 disables it. At most image_size / 4. About image_size / 16 (4 at
            64 px, ±6 % of the frame, DrQ's ±4 px at 84 px) is the usual strength.
        tactile_shift: rows of a further random shift of the tactile view along the finger
            (its image rows; columns stay), training only, after `random_shift`. Where a held
            object presses the gel depends on how high it was grasped: scripted demonstrations
            grasp at one height, so a wire's imprint lies on the same rows in all of them, and
            up to 28 rows away under a policy's own grasps (docs/competence.md, "The tactile
            imprint under a policy"). 0 disables it; at most image_size / 2; a policy without a
            tactile view ignores it.
        privileged: also read `observation.privileged` (float32[B, 1], the task's hidden
            variable, 0 or 1), mapped to ±1 and embedded into the state token. The skill
            ceiling only: a simulator's ground truth, never a real sensor.
        previous_action: also read `observation.previous_action` (float32[B, 7], the action
            executed at the previous step), normalised as the actions are and embedded into
            the state token: the observation history lever (state plus previous action).
        delta_actions: generate the chunk's joint targets relative to the current joint
            angles (`selvla.core.delta_actions`, openpi's delta actions), normalised by the
            spread of those differences (`action.delta` statistics); the gripper command stays
            absolute. Outputs are absolute targets either way.
    """

    name: str = "router_wrist_prompt"
    size: str = "cpu"
    views: tuple[str, ...] = VIEWS
    anchor_view: str = ANCHOR_VIEW
    fusion: str = "channel"
    router: str = "wrist_prompt"
    router_activation: str = "softmax"
    router_temperature: float = 1.0
    routing_loss_weight: float = 0.1
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    skip_threshold: float = 0.0
    horizon: int = 16
    flow_steps: int = 10
    noise_temperature: float = 1.0
    time_beta: tuple[float, float] = (1.5, 1.0)
    flow_samples: int = 4
    state_dim: int = STATE_DIM
    action_dim: int = ACTION_DIM
    token_grid: int = 0
    keypoints: int = 0
    random_shift: int = 0
    tactile_shift: int = 0
    privileged: bool = False
    previous_action: bool = False
    delta_actions: bool = False

    def __post_init__(self) -> None:
        check_name("model size", self.size, SIZES)
        check_name("fusion", self.fusion, FUSIONS)
        check_name("router input", self.router, ROUTER_INPUTS)
        check_name("router activation", self.router_activation, ROUTER_ACTIVATIONS)
        for view in self.views:
            check_name("view", view, VIEWS)
        if len(set(self.views)) != len(self.views):
            raise InvalidValueError(f"views {self.views} contain a duplicate")
        if self.anchor_view not in self.views:
            raise InvalidValueError(f"anchor_view {self.anchor_view!r} is not in views")
        if self.router != "none" and self.fusion != "channel":
            raise InvalidValueError(f"router {self.router!r} needs fusion='channel'")
        if self.router == "external_prompt" and "external" not in self.routed_views:
            raise InvalidValueError("router 'external_prompt' needs 'external' among the views")
        if self.fusion == "channel" and not self.routed_views:
            raise InvalidValueError("channel fusion needs at least one view besides the anchor")
        if self.router_temperature <= 0:
            raise InvalidValueError(f"router_temperature={self.router_temperature} must be > 0")
        if self.routing_loss_weight < 0:
            raise InvalidValueError(f"routing_loss_weight={self.routing_loss_weight} must be >= 0")
        if not 0 <= self.focal_alpha <= 1 or self.focal_gamma < 0:
            raise InvalidValueError("focal_alpha must lie in [0, 1] and focal_gamma be >= 0")
        if not 0 <= self.skip_threshold < 1:
            raise InvalidValueError(f"skip_threshold={self.skip_threshold} must lie in [0, 1)")
        if self.horizon < 1 or self.flow_steps < 1:
            raise InvalidValueError("horizon and flow_steps must be >= 1")
        if not 0 <= self.noise_temperature <= 1:
            raise InvalidValueError(
                f"noise_temperature={self.noise_temperature} must lie in [0, 1] (1 = pi0's)"
            )
        if not isinstance(self.flow_samples, int) or self.flow_samples < 1:
            raise InvalidValueError(f"flow_samples={self.flow_samples!r} must be an int >= 1")
        if len(self.time_beta) != 2 or min(self.time_beta) <= 0:
            raise InvalidValueError(f"time_beta={self.time_beta} must be two positive numbers")
        self._check_token_grid()
        for flag in ("privileged", "previous_action", "delta_actions"):
            if not isinstance(getattr(self, flag), bool):
                raise InvalidValueError(f"{flag}={getattr(self, flag)!r} must be True or False")
        image_size = self.dims.image_size  # building the size also checks the keypoints
        if not isinstance(self.random_shift, int) or not 0 <= self.random_shift <= image_size // 4:
            raise InvalidValueError(
                f"random_shift={self.random_shift!r} must be an int in [0, {image_size // 4}] "
                f"(pixels of padding at {image_size} px; 0 disables it)"
            )
        shift = self.tactile_shift
        if not isinstance(shift, int) or not 0 <= shift <= image_size // 2:
            raise InvalidValueError(
                f"tactile_shift={self.tactile_shift!r} must be an int in [0, {image_size // 2}] "
                f"(rows at {image_size} px; 0 disables it)"
            )

    def _check_token_grid(self) -> None:
        base = SIZES[self.size]
        if not isinstance(self.token_grid, int):
            raise InvalidValueError(f"token_grid={self.token_grid!r} must be an int")
        if self.token_grid in (0, base.token_grid):
            return
        if base.encoder != "conv":
            raise InvalidValueError(
                f"token_grid={self.token_grid}: the {self.size!r} size's ViT gives a "
                f"{base.token_grid}x{base.token_grid} grid only (its patch_size sets it)"
            )
        grids = [base.image_size // s for s in CONV_STRIDES if base.image_size % s == 0]
        if self.token_grid not in grids:
            raise InvalidValueError(
                f"token_grid={self.token_grid}: a {base.image_size} px conv encoder gives one of "
                f"{grids} tokens per side (0 = the size's own, {base.token_grid})"
            )

    @property
    def dims(self) -> ModelSize:
        """The model size, with `token_grid` applied to the conv stem's stride and
        `keypoints` to its keypoints."""
        base = SIZES[self.size]
        own_grid = self.token_grid in (0, base.token_grid)
        if own_grid and not self.keypoints:
            return base
        stride = base.conv_stride if own_grid else base.image_size // self.token_grid
        return dataclasses.replace(base, conv_stride=stride, keypoints=self.keypoints)

    @property
    def routed_views(self) -> tuple[str, ...]:
        """The K-1 non-anchor views, in `views` order (the order of router weights)."""
        return tuple(v for v in self.views if v != self.anchor_view)

    @property
    def has_router(self) -> bool:
        return self.router != "none"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "PolicyConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            check_name("policy config field", key, known)
        data = dict(data)
        for key in ("views", "time_beta"):
            if key in data:
                data[key] = tuple(data[key])
        return cls(**data)


_BASE = PolicyConfig()
POLICY_PRESETS: dict[str, PolicyConfig] = {
    "rgb_only": dataclasses.replace(
        _BASE, name="rgb_only", views=(ANCHOR_VIEW, "external"), fusion="sequence", router="none"
    ),
    "static_multimodal": dataclasses.replace(
        _BASE, name="static_multimodal", fusion="sequence", router="none"
    ),
    "channel_concat": dataclasses.replace(_BASE, name="channel_concat", router="none"),
    "router_wrist_prompt": _BASE,
    "router_wrist_state": dataclasses.replace(
        _BASE, name="router_wrist_state", router="wrist_state"
    ),
    "router_external_prompt": dataclasses.replace(
        _BASE, name="router_external_prompt", router="external_prompt"
    ),
}
POLICY_PRESETS["privileged"] = dataclasses.replace(
    POLICY_PRESETS["rgb_only"], name="privileged", privileged=True
)
POLICY_PRESETS["privileged_router"] = dataclasses.replace(
    _BASE, name="privileged_router", privileged=True
)
assert _BASE.routed_views == ROUTED_VIEWS  # the router's weight order is the labels' order


def policy_config(name: str, **overrides: Any) -> PolicyConfig:
    """The preset `name` with `overrides` applied; a typo in either gets the closest name."""
    check_name("policy preset", name, POLICY_PRESETS)
    known = {f.name for f in dataclasses.fields(PolicyConfig)}
    for key in overrides:
        check_name("policy config field", key, known)
    return dataclasses.replace(POLICY_PRESETS[name], **overrides)
