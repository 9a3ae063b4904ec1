"""Cost accounting of a policy: FLOPs and wall time per component, on synthetic inputs.

Owns the split of one action chunk into encoders, router + gating/fusion, backbone (with the
prompt and state embeddings, i.e. the rest of the prefix) and action expert, counted with
`torch.utils.flop_counter.FlopCounterMode` (on the meta device for pi0-size models, so nothing
large is allocated) or timed with forward hooks. Knows nothing of datasets or training.
"""

import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import torch
from torch import nn
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.utils.flop_counter import FlopCounterMode

from selvla.core.constants import (
    ACTION,
    ACTION_DIM,
    ACTION_IS_PAD,
    CAMERA_LABELS,
    OBS_PREVIOUS_ACTION,
    OBS_PRIVILEGED,
    OBS_STATE,
    ROUTED_VIEWS,
    STATE_DIM,
    TASK,
    image_key,
    image_mask_key,
)
from selvla.core.delta_actions import DELTA_ACTION
from selvla.data.normalizer import Normalizer
from selvla.model.config import PolicyConfig
from selvla.model.policy import Policy

COMPONENTS = ("encoders", "router_gating", "backbone", "action_expert")
"""encoders + router_gating + backbone = the prefix, computed once per chunk."""

SAMPLE_PROMPT = (
    "Pick up each battery, check its temperature with the thermal camera, and place hot "
    "batteries in the red bin and cold ones in the blue bin."
)


def synthetic_normalizer() -> Normalizer:
    """A normaliser from plausible joint-space statistics (radians, gripper in [0, 1]); its
    relative chunks (`action.delta`) spread over a quarter of the absolute range."""
    stats = {}
    for key, dim, spread in (
        (OBS_STATE, STATE_DIM, 1),
        (ACTION, ACTION_DIM, 1),
        (DELTA_ACTION, ACTION_DIM, 0.25),
    ):
        stats[key] = {
            "mean": [0.0] * dim,
            "std": [0.5 * spread] * dim,
            "min": [-1.5 * spread] * dim,
            "max": [1.5 * spread] * dim,
            "q01": [-1.2 * spread] * dim,
            "q99": [1.2 * spread] * dim,
        }
    modes = {OBS_STATE: "mean_std", ACTION: "quantile", DELTA_ACTION: "quantile"}
    return Normalizer.from_stats(stats, modes)


def synthetic_batch(
    config: PolicyConfig,
    batch: int,
    device: str | torch.device = "cpu",
    generator: torch.Generator | None = None,
    missing: tuple[str, ...] = (),
) -> dict[str, Any]:
    """A batch of the data contract with random pixels, state, actions and one-hot labels.

    `missing` views get an all-False image mask (and zeroed pixels, as the loader does); a
    privileged policy also gets a random hidden variable, a `previous_action` policy a random
    previous action.
    """
    s = config.dims.image_size
    out: dict[str, Any] = {}
    for view in config.views:
        pixels = torch.randint(0, 256, (batch, s, s, 3), dtype=torch.uint8, generator=generator)
        present = view not in missing
        out[image_key(view)] = (pixels if present else torch.zeros_like(pixels)).to(device)
        out[image_mask_key(view)] = torch.full((batch,), present, device=device)
    out[OBS_STATE] = torch.randn(batch, config.state_dim, generator=generator).to(device)
    out[ACTION] = torch.randn(batch, config.horizon, config.action_dim, generator=generator).to(
        device
    )
    out[ACTION_IS_PAD] = torch.zeros(batch, config.horizon, dtype=torch.bool, device=device)
    hot = torch.randint(0, len(ROUTED_VIEWS), (batch,), generator=generator)
    labels = torch.nn.functional.one_hot(hot, len(ROUTED_VIEWS)).float()
    out[CAMERA_LABELS] = labels.to(device)
    out[TASK] = [SAMPLE_PROMPT] * batch
    if config.privileged:
        hidden = torch.randint(0, 2, (batch, 1), generator=generator).float()
        out[OBS_PRIVILEGED] = hidden.to(device)
    if config.previous_action:
        previous = torch.randn(batch, config.action_dim, generator=generator)
        out[OBS_PREVIOUS_ACTION] = previous.to(device)
    return out


def meta_policy(config: PolicyConfig) -> Policy:
    """The policy with every tensor on the meta device: shapes only, no memory, no values."""
    with torch.device("meta"):
        policy = Policy(config, synthetic_normalizer())
    return policy.eval()


def meta_batch(config: PolicyConfig, batch: int = 1) -> dict[str, Any]:
    """`synthetic_batch` moved to the meta device."""
    cpu = synthetic_batch(config, batch)
    return {k: v.to("meta") if isinstance(v, torch.Tensor) else v for k, v in cpu.items()}


def _component_modules(policy: Policy) -> dict[str, list[nn.Module]]:
    parts: dict[str, list[nn.Module]] = {
        "encoders": [policy.image_encoder],
        "router_gating": [m for m in (policy.router, policy.fusion) if m is not None],
        # The prompt embedding and state projection feed the backbone with the rest of the prefix.
        "backbone": [policy.backbone, policy.prompt_embedding, policy.state_proj],
        "action_expert": [policy.action_expert],
    }
    return parts


def count_chunk_flops(policy: Policy, obs: dict[str, Any]) -> dict[str, int]:
    """FLOPs of one `predict_action_chunk(obs)` per component, plus "prefix", "total" and
    "encoder_calls"; works on meta tensors. Components are named by their module class."""
    noise_shape = (len(obs[OBS_STATE]), policy.config.horizon, policy.config.action_dim)
    noise = torch.zeros(noise_shape, device=obs[OBS_STATE].device)
    calls = []
    handle = policy.image_encoder.register_forward_hook(lambda *_: calls.append(1))
    counter = FlopCounterMode(display=False, depth=1)
    try:
        # The math kernel decomposes attention into matmuls the counter sees on every device;
        # fused CPU kernels would be missed and meta tensors would be counted differently.
        with sdpa_kernel(SDPBackend.MATH), counter:
            policy.predict_action_chunk(obs, noise=noise)
    finally:
        handle.remove()
    by_class = {name: sum(ops.values()) for name, ops in counter.get_flop_counts().items()}
    flops = {}
    for component, modules in _component_modules(policy).items():
        classes = {type(m).__name__ for m in modules}
        flops[component] = sum(by_class.get(name, 0) for name in classes)
    flops["prefix"] = flops["encoders"] + flops["router_gating"] + flops["backbone"]
    flops["total"] = counter.get_total_flops()
    flops["encoder_calls"] = len(calls)
    return flops


class ComponentTimer:
    """Seconds spent in each component's forward calls (CPU execution is synchronous).

    `clock` is `time.perf_counter` (wall) by default; `time.thread_time` counts only the CPU
    time of this thread, which other processes on a shared machine do not inflate (exact for
    single-threaded torch).

    with ComponentTimer(policy) as timer:
        policy.predict_action_chunk(obs)
        seconds = timer.lap()  # component → seconds since the previous lap
    """

    def __init__(self, policy: Policy, clock: Callable[[], float] = time.perf_counter) -> None:
        self._modules = _component_modules(policy)
        self._clock = clock
        self._totals: dict[str, float] = defaultdict(float)
        self._starts: dict[int, float] = {}
        self._handles: list[Any] = []

    def __enter__(self) -> "ComponentTimer":
        for component, modules in self._modules.items():
            for module in modules:
                self._handles.append(module.register_forward_pre_hook(self._start))
                self._handles.append(
                    module.register_forward_hook(
                        lambda mod, _args, _out, c=component: self._stop(mod, c)
                    )
                )
        return self

    def __exit__(self, *_exc: object) -> None:
        for handle in self._handles:
            handle.remove()
        self._handles.clear()

    def _start(self, module: nn.Module, _args: Any) -> None:
        self._starts[id(module)] = self._clock()

    def _stop(self, module: nn.Module, component: str) -> None:
        self._totals[component] += self._clock() - self._starts.pop(id(module))

    def lap(self) -> dict[str, float]:
        """Seconds per component since the previous lap (every component present)."""
        seconds = {c: self._totals.get(c, 0.0) for c in COMPONENTS}
        self._totals.clear()
        return seconds
