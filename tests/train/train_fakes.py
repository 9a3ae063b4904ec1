"""Throwaway stand-ins for a dataset and a policy, so that the loop is tested on its own."""

import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import save_file
from torch import nn

from selvla.core.constants import ACTION, OBS_STATE, TASK


class FakeDataset(torch.utils.data.Dataset):
    def __init__(self, n: int = 24) -> None:
        g = torch.Generator().manual_seed(0)
        self.state = torch.randn(n, 7, generator=g)
        self.action = torch.randn(n, 4, 7, generator=g)
        self.stats: dict[str, Any] = {}

    def __len__(self) -> int:
        return len(self.state)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return {OBS_STATE: self.state[i], ACTION: self.action[i], TASK: "do it"}


class FakePolicy(nn.Module):
    """Linear state → chunk; its loss draws noise from the global RNG like flow matching does."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Linear(7, 28)

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        noise = torch.randn(batch[ACTION].shape)
        pred = self.net(batch[OBS_STATE]).view(-1, 4, 7)
        loss = ((pred - batch[ACTION] - 0.1 * noise) ** 2).mean()
        return loss, {"loss_action": float(loss.detach()), "router_accuracy": 0.5}

    def save_pretrained(self, path: str | Path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        save_file({k: v.contiguous() for k, v in self.state_dict().items()}, str(path / "m.st"))
        (path / "config.json").write_text(json.dumps({"fake": True}))


def fake_builders() -> dict[str, Any]:
    return {
        "build_dataset": lambda config, path: FakeDataset(),
        "build_policy": lambda config, stats: FakePolicy(),
        "check_data": lambda config, path: {"path": str(path)},
    }
