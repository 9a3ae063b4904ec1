"""A data order that can be saved mid-epoch and resumed at the exact next sample.

Owns the permutation of sample indices, its epoch counter and the position inside the epoch.
Knows nothing of what a sample contains.
"""

from collections.abc import Iterator

import torch
from torch.utils.data import Sampler


class ResumableSampler(Sampler[int]):
    """Shuffled indices, reshuffled each epoch from `seed + epoch`, sharded across processes.

    Each process takes every `world_size`-th index of the same permutation, so
    `accelerate launch` on several GPUs needs no other change. `state_dict()` records the epoch
    and the position inside it; iterating after `load_state_dict()` continues exactly there.
    The trainer owns both counters (it knows how many batches it consumed, whereas DataLoader
    workers read ahead), and sets them before asking for each fresh iterator.
    """

    def __init__(self, length: int, seed: int, rank: int = 0, world_size: int = 1) -> None:
        if length < 1:
            raise ValueError("ResumableSampler needs a non-empty dataset")
        self.length = length
        self.seed = seed
        self.rank = rank
        self.world_size = world_size
        self.epoch = 0
        self.position = 0

    def _indices(self) -> list[int]:
        generator = torch.Generator().manual_seed(self.seed + self.epoch)
        order = torch.randperm(self.length, generator=generator).tolist()
        # Pad so every process gets the same count and steps stay in lock-step.
        per_rank = -(-self.length // self.world_size)
        order += order[: per_rank * self.world_size - self.length]
        return order[self.rank :: self.world_size]

    def __len__(self) -> int:
        return -(-self.length // self.world_size)

    def __iter__(self) -> Iterator[int]:
        yield from self._indices()[self.position :]

    def state_dict(self) -> dict[str, int]:
        return {"epoch": self.epoch, "position": self.position}

    def load_state_dict(self, state: dict[str, int]) -> None:
        self.epoch = int(state["epoch"])
        self.position = int(state["position"])
