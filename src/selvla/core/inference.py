"""The inference interface: what a closed-loop caller needs of a policy, and nothing more.

`selvla.model.Policy` implements it; so do the evaluator's test fakes, and so must a policy
server's client or any external policy the evaluator is to run. The evaluator calls `reset()`
and `predict_action_chunk(obs)`; whoever sets up a rollout (which views to render, which horizon
a dataset must load) reads `config.views` and `config.horizon`.

Knows nothing of networks, training or the simulator. Shapes use the glossary: B batch, S image
side, H action horizon, A action dim, K views (K-1 routed).
"""

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    # core stays importable without torch; only the type checker needs the tensor type.
    import torch


@runtime_checkable
class InferencePolicy(Protocol):
    """A policy the evaluator can run: reset, then one action chunk per call."""

    def reset(self) -> None:
        """Called once before a task's trials, not before each: the trials run batched across
        envs, one row each, so a policy must carry no state from one chunk to the next."""

    def predict_action_chunk(
        self, obs: Mapping[str, Any]
    ) -> "tuple[torch.Tensor, torch.Tensor | None]":
        """Sample one action chunk per row of a batch of the data contract, without actions.

        obs: `image_key(view)` uint8 [B, S, S, 3] and `image_mask_key(view)` bool [B] for every
        view the policy consumes, `OBS_STATE` float32 [B, STATE_DIM] in raw units, `TASK` a
        list of B prompts; in simulation also `OBS_PRIVILEGED` float32 [B, 1], the hidden
        variable, which only the privileged skill-ceiling policy reads (others ignore it).
        Returns (actions [B, H, A] float32 in raw units, router weights [B, K-1] in
        `ROUTED_VIEWS` order, or None for a policy without a router).
        """


class InferenceConfig(Protocol):
    """What a caller reads of a policy's configuration."""

    @property
    def views(self) -> tuple[str, ...]:
        """The views the policy consumes, in order: the ones to render and batch."""

    @property
    def horizon(self) -> int:
        """H, the actions per predicted chunk."""


@runtime_checkable
class ConfiguredPolicy(InferencePolicy, Protocol):
    """An `InferencePolicy` that also says which views it consumes and its horizon."""

    @property
    def config(self) -> InferenceConfig:
        """The policy's configuration, as far as a caller reads it."""
