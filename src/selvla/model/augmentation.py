"""Random-shift image augmentation (DrQ, Kostrikov et al. 2020; Diffusion Policy's random crop).

Each image is replicate-padded by `pad` pixels above and below and `col_pad` (by default `pad`)
left and right, and a random S×S window of the padded image is cut out, i.e. shifted by
(dy, dx) ∈ [-pad, pad] × [-col_pad, col_pad] with its edge pixels repeated. A shift along the rows
only (`col_pad=0`) moves a tactile imprint along the finger, as a grasp higher or lower would.
The shift is drawn per sample and, since the policy calls the module once per view, independently
per view, as DrQ-v2 and diffusion_policy do per camera: a policy must not learn that its cameras
move together. Owns only the pixel shuffle; knows nothing of views, routing or when it is applied
(the policy applies it in training mode only).
"""

import torch
from torch import nn

from selvla.core.errors import InvalidValueError


class RandomShift(nn.Module):
    """Shift every image of a batch by its own random integer offset, replicating the edges."""

    def __init__(self, pad: int, col_pad: int | None = None) -> None:
        super().__init__()
        col_pad = pad if col_pad is None else col_pad
        if pad < 0 or col_pad < 0:
            raise InvalidValueError(f"random shift pad={pad}, col_pad={col_pad} must be >= 0")
        self.pad = pad
        self.col_pad = col_pad

    def forward(
        self, images: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """images: [B, S, S, 3] (uint8 or float) → the shifted images, same shape and dtype.

        Offsets come from `generator`, or from torch's global generator (seeded by training).
        """
        if self.pad == 0 and self.col_pad == 0:
            return images
        batch, size = images.shape[0], images.shape[1]
        pads = torch.tensor([self.pad, self.col_pad])[:, None, None]  # [2 (rows, cols), 1, 1]
        shifts = (torch.rand((2, batch, 1), generator=generator) * (2 * pads + 1)).long() - pads
        # The crop at offset o of the replicate-padded image reads source pixel clamp(i + o - pad):
        # an integer gather, so pixels are copied exactly and any dtype works, and nothing padded
        # is materialised. One index_select of whole pixels is ~3x faster than 3-D indexing.
        rows, cols = (torch.arange(size) + shifts).clamp_(0, size - 1)  # [B, S] each
        first = torch.arange(batch)[:, None, None] * size
        pixel = (first + rows[:, :, None]) * size + cols[:, None, :]  # [B, S, S] flat indices
        flat = images.reshape(batch * size * size, images.shape[-1])
        return flat.index_select(0, pixel.flatten().to(images.device)).view(images.shape)
