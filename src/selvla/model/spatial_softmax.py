"""Spatial-softmax keypoints: a feature map → the expected image position of K learned features.

Levine et al. (2016), and the image encoders of robomimic and Diffusion Policy: a 1x1 conv
scores every location for each of K keypoints, a softmax over the locations (at a learned
temperature) turns each score map into a distribution, and its mean is the keypoint, an (x, y)
in [-1, 1] that moves smoothly with the feature it tracks, at finer than the map's cells.
"""

import torch
from torch import nn


class SpatialSoftmax(nn.Module):
    """[B, C, H, W] feature map → [B, K, 2] keypoints, (x, y) in [-1, 1] (pixel centres of the
    map's first and last columns and rows at ∓(1 − 1/W) and ∓(1 − 1/H))."""

    def __init__(self, channels: int, keypoints: int) -> None:
        super().__init__()
        self.score = nn.Conv2d(channels, keypoints, kernel_size=1)
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        h, w = features.shape[-2:]
        scores = self.score(features).flatten(2) / self.log_temperature.exp()  # [B, K, H*W]
        ys = (torch.arange(h, device=features.device) + 0.5) * (2 / h) - 1
        xs = (torch.arange(w, device=features.device) + 0.5) * (2 / w) - 1
        grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1).reshape(h * w, 2)
        return scores.softmax(dim=-1) @ grid.to(scores.dtype)
