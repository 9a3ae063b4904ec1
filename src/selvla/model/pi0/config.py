"""pi0's sizes: one frozen dataclass, read from a checkpoint's tensors or named in `PI0_SIZES`.

Owns the widths, depths and head counts of the SigLIP vision tower, the Gemma VLM and the Gemma
action expert, the action chunk's shape and the flow-matching constants, and their validation.
Knows nothing of `transformers` (`hf_configs` translates it) or of files (`loader` reads it).
"""

from dataclasses import dataclass, fields

from selvla.core.errors import InvalidValueError
from selvla.model.time_embedding import TIME_PERIODS


@dataclass(frozen=True)
class Pi0Config:
    """Every size of a pi0 model; the defaults are pi0's own (PaliGemma 3B + Gemma 300M expert).

    Attributes:
        vocab_size: rows of the text embedding (PaliGemma: 257152).
        width / depth / mlp: the Gemma VLM's hidden width, layers and MLP width
            (Gemma 2B: 2048, 18, 16384).
        heads / kv_heads / head_dim: the attention shape, one for the VLM and the expert, whose
            layers attend jointly over one sequence (pi0: 8 query heads, 1 KV head, 256 wide).
        expert_width / expert_mlp: the action expert's width and MLP width (Gemma 300M: 1024,
            4096); it has `depth` layers, one per VLM layer.
        image_size / patch_size: SigLIP's square input side and patch side in pixels
            (224 and 14: N = 256 tokens per view).
        vision_width / vision_depth / vision_mlp / vision_heads: SigLIP So400m/14
            (1152, 27, 4304, 16).
        state_dim / action_dim: the padded state and action vectors (LeRobot's max_state_dim and
            max_action_dim, 32); shorter robot vectors are zero-padded by the caller.
        horizon: H, actions per chunk (LeRobot's chunk_size, 50); no tensor holds it.
        flow_steps: Euler steps of the sampler (10).
        min_period / max_period: the shortest and longest period of the time embedding's sines
            (4e-3 and 4.0).
    """

    vocab_size: int = 257152
    width: int = 2048
    depth: int = 18
    mlp: int = 16384
    heads: int = 8
    kv_heads: int = 1
    head_dim: int = 256
    expert_width: int = 1024
    expert_mlp: int = 4096
    image_size: int = 224
    patch_size: int = 14
    vision_width: int = 1152
    vision_depth: int = 27
    vision_mlp: int = 4304
    vision_heads: int = 16
    state_dim: int = 32
    action_dim: int = 32
    horizon: int = 50
    flow_steps: int = 10
    min_period: float = TIME_PERIODS[0]
    max_period: float = TIME_PERIODS[1]

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if field.type is int and (not isinstance(value, int) or value <= 0):
                raise InvalidValueError(f"pi0 config {field.name}={value!r} must be an int > 0")
        if self.heads % self.kv_heads:
            raise InvalidValueError(
                f"pi0 config heads={self.heads} must be a multiple of kv_heads={self.kv_heads}"
            )
        if self.image_size % self.patch_size:
            raise InvalidValueError(
                f"pi0 config image_size={self.image_size} must be a multiple of "
                f"patch_size={self.patch_size}"
            )
        if self.vision_width % self.vision_heads:
            raise InvalidValueError(
                f"pi0 config vision_width={self.vision_width} must be a multiple of "
                f"vision_heads={self.vision_heads}"
            )
        if self.expert_width % 2:
            raise InvalidValueError(
                f"pi0 config expert_width={self.expert_width} must be even (sines and cosines "
                "of the time embedding each take half)"
            )
        if not 0 < self.min_period < self.max_period:
            raise InvalidValueError(
                f"pi0 config needs 0 < min_period < max_period, got {self.min_period} and "
                f"{self.max_period}"
            )

    @property
    def image_tokens(self) -> int:
        """N: SigLIP tokens per view."""
        return (self.image_size // self.patch_size) ** 2


PI0_SIZES = {
    "pi0": Pi0Config(),
    # Unit tests: every module a few thousand parameters, a chunk in milliseconds.
    "tiny": Pi0Config(
        vocab_size=64, width=32, depth=2, mlp=64, heads=2, kv_heads=1, head_dim=16,
        expert_width=16, expert_mlp=32, image_size=28, patch_size=14, vision_width=32,
        vision_depth=2, vision_mlp=48, vision_heads=2, state_dim=8, action_dim=7, horizon=4,
    ),
}  # fmt: skip
