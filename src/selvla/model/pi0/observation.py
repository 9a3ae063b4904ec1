"""What pi0 reads at one step, as tensors already on the model's side of preprocessing.

Owns the shape check at the pi0 model's boundary: a wrong shape or dtype raises
`InvalidValueError` naming the field, what was expected and what arrived. Resizing, [0, 1] →
[-1, 1] pixel scaling, tokenising and zero-padding the state are the caller's (a later policy's)
job, as they are LeRobot's policy's rather than its model's. Knows nothing of the networks.
"""

from dataclasses import dataclass

import torch

from selvla.core.errors import InvalidValueError
from selvla.model.pi0.config import Pi0Config


@dataclass(frozen=True)
class Pi0Observation:
    """One batch.

    Attributes:
        images: [B, V, 3, S, S] float in [-1, 1], S = config.image_size.
        image_masks: [B, V] bool, False = camera absent (its tokens become padding).
        tokens: [B, L] int64 prompt token ids, padded on the right.
        token_mask: [B, L] bool, False = padding.
        state: [B, state_dim] float, normalised and zero-padded to config.state_dim.
    """

    images: torch.Tensor
    image_masks: torch.Tensor
    tokens: torch.Tensor
    token_mask: torch.Tensor
    state: torch.Tensor

    def check(self, config: Pi0Config) -> None:
        """Raise `InvalidValueError` naming the first field whose shape or dtype is wrong."""
        batch, views = self.images.shape[:2] if self.images.ndim == 5 else (-1, -1)
        length = self.tokens.shape[1] if self.tokens.ndim == 2 else -1
        size = config.image_size
        expected = {
            "images": ((batch, views, 3, size, size), "float"),
            "image_masks": ((batch, views), "bool"),
            "tokens": ((batch, length), "int64"),
            "token_mask": ((batch, length), "bool"),
            "state": ((batch, config.state_dim), "float"),
        }
        for name, (shape, kind) in expected.items():
            value: torch.Tensor = getattr(self, name)
            if tuple(value.shape) != shape or not _is_kind(value, kind):
                raise InvalidValueError(
                    f"pi0 observation {name}: expected {kind}{_dims(shape)}, "
                    f"got {str(value.dtype).removeprefix('torch.')}{list(value.shape)}"
                )


def _is_kind(value: torch.Tensor, kind: str) -> bool:
    if kind == "float":
        return value.is_floating_point()
    return value.dtype == {"bool": torch.bool, "int64": torch.int64}[kind]


def _dims(shape: tuple[int, ...]) -> str:
    """(-1, 3) → '[?, 3]': -1 marks a size the images or tokens did not fix."""
    return "[" + ", ".join("?" if d < 0 else str(d) for d in shape) + "]"
