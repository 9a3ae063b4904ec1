"""Per-view image encoder: uint8 pixels → N tokens of width D with a learned view embedding.

Owns the pixel conversion, the visual trunk (a strided conv stem for CPUs, or a SigLIP-like patch
ViT at pi0 size), the projection to the backbone width, the optional keypoint token and the view
embeddings. The trunk's
weights are shared by all views (as pi0 shares SigLIP); the view embedding tells them apart.
Knows nothing of routing, prompts or actions.
"""

import torch
from torch import nn

from selvla.model.config import ModelSize
from selvla.model.spatial_softmax import SpatialSoftmax
from selvla.model.transformer import ViTBlock


class ConvStem(nn.Module):
    """64 px → 4x4 tokens: a 4x4/4 patchify conv, then two 3x3/2 convs.

    Cheap on a CPU (about 4 MFLOP per 64 px image at the "cpu" size) yet sees every pixel. A
    finer grid (`stride` 8 or 4) keeps the last one or both 3x3 convs at stride 1: the same
    weight shapes, more tokens; the last conv, now at the finer grid, costs 4x (or 16x) more.
    """

    def __init__(self, width: int, stride: int = 16) -> None:
        super().__init__()
        hidden = max(width // 2, 8)
        self.middle_channels = hidden
        """Channels of the middle feature map (`with_features`)."""
        # Stride 1 goes to the last conv first: it is the cheaper place to keep resolution.
        middle, last = {16: (2, 2), 8: (2, 1), 4: (1, 1)}[stride]
        self.layers = nn.Sequential(
            nn.Conv2d(3, hidden // 2, kernel_size=4, stride=4),
            nn.GELU(),
            nn.Conv2d(hidden // 2, hidden, kernel_size=3, stride=middle, padding=1),
            nn.GELU(),
            nn.Conv2d(hidden, width, kernel_size=3, stride=last, padding=1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: [B, 3, H, W] float → [B, (H/stride)*(W/stride), C]."""
        return self.with_features(x)[0]

    def with_features(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: [B, 3, H, W] float → (the tokens as `forward`, the feature map after the middle
        conv [B, middle_channels, H/4/s, W/4/s], s its stride: H/8 at the default stride)."""
        middle = self.layers[:4](x)
        return self.layers[4:](middle).flatten(2).transpose(1, 2), middle


class PatchViT(nn.Module):
    """SigLIP-like ViT: patch embedding, learned positions, pre-LN blocks, final LayerNorm."""

    def __init__(self, dims: ModelSize) -> None:
        super().__init__()
        p, w = dims.patch_size, dims.encoder_width
        self.patch = nn.Conv2d(3, w, kernel_size=p, stride=p)
        self.position = nn.Parameter(torch.zeros(1, dims.tokens_per_view, w))
        self.blocks = nn.ModuleList(
            ViTBlock(w, dims.encoder_heads, dims.encoder_mlp) for _ in range(dims.encoder_depth)
        )
        self.norm = nn.LayerNorm(w)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: [B, 3, H, W] float → [B, (H/p)*(W/p), C]."""
        x = self.patch(x).flatten(2).transpose(1, 2) + self.position
        for block in self.blocks:
            x = block(x)
        return self.norm(x)


class ImageEncoder(nn.Module):
    """Shared visual trunk + projection to D + per-view embedding."""

    def __init__(self, dims: ModelSize, views: tuple[str, ...]) -> None:
        super().__init__()
        self.trunk: nn.Module = (
            ConvStem(dims.encoder_width, dims.conv_stride)
            if dims.encoder == "conv"
            else PatchViT(dims)
        )
        self.project = nn.Linear(dims.encoder_width, dims.width)
        self.norm = nn.LayerNorm(dims.width)
        n = dims.tokens_per_view
        # The conv stem has no positions of its own; the ViT adds its own inside the trunk.
        self.position = nn.Parameter(torch.randn(1, n, dims.width) * 0.02)
        self.view_embedding = nn.ParameterDict(
            {view: nn.Parameter(torch.randn(dims.width) * 0.02) for view in views}
        )
        self.keypoints: SpatialSoftmax | None = None
        """The keypoints of the conv stem's middle map, embedded as the last token."""
        if dims.keypoints:
            assert isinstance(self.trunk, ConvStem)  # ModelSize allows keypoints only there
            self.keypoints = SpatialSoftmax(self.trunk.middle_channels, dims.keypoints)
            self.project_keypoints = nn.Linear(2 * dims.keypoints, dims.width)

    def forward(self, images: torch.Tensor, view: str) -> torch.Tensor:
        """images: [B, H, W, 3] uint8 → tokens [B, N, D] float32 (with keypoints, the grid's
        tokens, then the keypoint token)."""
        x = images.permute(0, 3, 1, 2).float() * (2.0 / 255.0) - 1.0
        if self.keypoints is None:
            tokens = self.project(self.trunk(x))
        else:
            assert isinstance(self.trunk, ConvStem)
            grid, middle = self.trunk.with_features(x)
            points = self.project_keypoints(self.keypoints(middle).flatten(1))  # [B, D]
            tokens = torch.cat([self.project(grid), points[:, None]], dim=1)
        return self.norm(tokens + self.position) + self.view_embedding[view]
