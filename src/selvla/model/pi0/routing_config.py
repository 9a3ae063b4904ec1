"""How a routed pi0 routes: its views, its Camera Router and its skip threshold.

Owns the fields no tensor shape holds (the views' names and order, the router's inputs and
activation, the skip threshold), their validation and their JSON form, which a routed-pi0
checkpoint carries in its metadata. The router's hidden width is here too, so that a fresh
router can be built before a checkpoint fills it. Knows nothing of the networks or of files.
"""

import dataclasses
from dataclasses import dataclass
from typing import Any

from selvla.core.constants import ANCHOR_VIEW, VIEWS
from selvla.core.errors import InvalidValueError, check_name
from selvla.model.camera_router import RouterConfig

FORMAT_VERSION = 1
"""Of the JSON form; bumped whenever an older one would load into different behaviour."""


@dataclass(frozen=True)
class Pi0RoutingConfig:
    """The Camera Router and gated channel fusion in front of pi0's prefix (paper III-B).

    Attributes:
        views: the cameras, in the order of `Pi0Observation.images`' V axis.
        anchor_view: always encoded, never gated; its tokens are what the fusion passes on.
        router: the router's inputs, "wrist_prompt" (paper), "wrist_state" or "external_prompt".
        router_activation: "softmax" over the routed views (paper) or per-view "sigmoid".
        router_temperature: the router's logits are divided by it.
        router_hidden: hidden width of the router's MLP.
        skip_threshold: when sampling, routed views whose weight is below it get weight 0 and
            are not encoded; 0 skips only views whose weight is exactly 0 (absent sensors).
    """

    views: tuple[str, ...] = VIEWS
    anchor_view: str = ANCHOR_VIEW
    router: str = "wrist_prompt"
    router_activation: str = "softmax"
    router_temperature: float = 1.0
    router_hidden: int = 1024
    skip_threshold: float = 0.0

    def __post_init__(self) -> None:
        for view in self.views:
            check_name("view", view, VIEWS)
        if len(set(self.views)) != len(self.views):
            raise InvalidValueError(f"routed pi0 views {self.views} contain a duplicate")
        if self.anchor_view not in self.views:
            raise InvalidValueError(f"anchor_view {self.anchor_view!r} is not in {self.views}")
        if not 0 <= self.skip_threshold < 1:
            raise InvalidValueError(f"skip_threshold={self.skip_threshold} must lie in [0, 1)")
        self.router_config(width=1, state_dim=1)  # the router's own checks

    @property
    def routed_views(self) -> tuple[str, ...]:
        """The K-1 gated views, in `views` order (the order of the router's weights)."""
        return tuple(v for v in self.views if v != self.anchor_view)

    def router_config(self, width: int, state_dim: int) -> RouterConfig:
        """The router at pi0's VLM width, reading pi0's padded state for "wrist_state"."""
        return RouterConfig(
            routed_views=self.routed_views,
            width=width,
            hidden=self.router_hidden,
            inputs=self.router,
            activation=self.router_activation,
            temperature=self.router_temperature,
            anchor_view=self.anchor_view,
            state_dim=state_dim,
        )

    def to_dict(self) -> dict[str, Any]:
        return {"format_version": FORMAT_VERSION, **dataclasses.asdict(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Pi0RoutingConfig":
        """The inverse of `to_dict`; another format version or an unknown field is an error."""
        data = dict(data)
        version = data.pop("format_version", None)
        if version != FORMAT_VERSION:
            raise InvalidValueError(
                f"routed pi0 config: format version {version!r}, this SelVLA reads {FORMAT_VERSION}"
            )
        known = [f.name for f in dataclasses.fields(cls)]
        for key in data:
            check_name("routed pi0 config field", key, known)
        if "views" in data:
            data["views"] = tuple(data["views"])
        return cls(**data)
