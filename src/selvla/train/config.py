"""Training configuration: a frozen dataclass and the named presets of Table I.

A training preset is a policy preset (the model engineer's `POLICY_PRESETS`) crossed with a label
source (`LABEL_PRESETS`): which `annotation.cameras.<source>` feeds the routing loss and with
which weight λ. Owns nothing about how the policy is built or how the data is stored.
"""

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from selvla.core.errors import InvalidValueError, check_name
from selvla.model.config import POLICY_PRESETS, PolicyConfig, policy_config


@dataclass(frozen=True)
class LabelPreset:
    """Where the router's supervision comes from.

    Attributes:
        source: label source in the dataset (`annotation.cameras.<source>`), None for no labels.
        routing_loss_weight: λ of `L_total = L_action + λ L_routing` (paper III-B: 0.1).
    """

    source: str | None
    routing_loss_weight: float


LABEL_PRESETS: dict[str, LabelPreset] = {
    "no_labels": LabelPreset(None, 0.0),
    "oracle_labels": LabelPreset("oracle", 0.1),
    "vlm_labels": LabelPreset("vlm", 0.1),
    "noisy_labels": LabelPreset("noisy", 0.1),
}
"""The labeling study: λ = 0 (router learns from L_action only), the simulator's oracle rule,
VLM labels (paper III-C) and oracle labels with injected noise."""

ROUTED_POLICIES = tuple(name for name, policy in POLICY_PRESETS.items() if policy.has_router)
"""Policy presets that have a router; only they read camera labels. Derived from the presets, so
that a new router preset cannot silently train with λ = 0."""

TABLE1_POLICIES = (
    "rgb_only",
    "static_multimodal",
    "router_wrist_state",
    "router_external_prompt",
    "router_wrist_prompt",
)
"""The columns of the paper's Table I, left to right."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything one training run needs besides the dataset path and the run folder.

    Attributes:
        policy: policy preset name (`selvla.model.POLICY_PRESETS`).
        labels: label preset name (`LABEL_PRESETS`); ignored (forced to no labels) for policies
            without a router.
        size: model size preset of the policy ("tiny" for tests, "cpu" default).
        policy_overrides: extra `policy_config` fields, e.g. {"router_activation": "sigmoid"}.
        views: camera views the policy reads, anchor first; None keeps the policy preset's.
        horizon: action chunk length H the loader cuts and the policy predicts.
        steps: optimizer steps in total.
        batch_size: samples per step and process.
        lr: peak learning rate of AdamW.
        weight_decay: AdamW decoupled weight decay.
        betas: AdamW betas.
        warmup_steps: linear warm-up from 0 to `lr`; cosine decay to `lr * min_lr_ratio` after.
        min_lr_ratio: floor of the cosine decay as a fraction of `lr`.
        grad_clip: max global gradient norm; 0 disables clipping.
        ema_decay: decay of the exponential moving average of weights; 0 disables EMA. The EMA
            weights are the exported policy when enabled.
        checkpoint_every: save a resumable checkpoint every this many steps (and at the end).
        keep_checkpoints: how many most recent checkpoints to keep on disk.
        export_every: also export the policy every this many steps, to
            `policy_steps/step_XXXXXX` of the run (kept), so that the checkpoint can be chosen
            by closed-loop success afterwards; 0 exports only the final policy.
        log_every: write a metrics line to `log.jsonl` every this many steps.
        seed: seeds model init, data order and the flow-matching noise.
        num_workers: DataLoader worker processes (0 keeps resume exact and is fastest for the
            in-memory frame cache).
        init_from: run folder whose policy initialises this one (paper III-A stage two).
        lora: wrap the backbone and action expert in LoRA adapters (requires `init_from` or
            `init_from_pi0`).
        lora_rank: LoRA rank.
        init_from_pi0: a LeRobot pi0 `model.safetensors` (either of its layouts); the run then
            trains the routed pi0 of `selvla.model.pi0` (router and fusion fresh) instead of
            SelVLA's own policy. Needs size "pi0", a router preset and `tokenizer`.
        tokenizer: local tokenizer folder of that pi0 (PaliGemma's), for `init_from_pi0`.
    """

    policy: str = "router_wrist_prompt"
    labels: str = "oracle_labels"
    size: str = "cpu"
    policy_overrides: dict[str, Any] = field(default_factory=dict)
    views: tuple[str, ...] | None = None
    horizon: int = 16
    steps: int = 3000
    batch_size: int = 32
    lr: float = 3e-4
    weight_decay: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.95)
    warmup_steps: int = 200
    min_lr_ratio: float = 0.1
    grad_clip: float = 1.0
    ema_decay: float = 0.0
    checkpoint_every: int = 500
    keep_checkpoints: int = 2
    export_every: int = 0
    log_every: int = 10
    seed: int = 0
    num_workers: int = 0
    init_from: str | None = None
    lora: bool = False
    lora_rank: int = 16
    init_from_pi0: str | None = None
    tokenizer: str | None = None

    def __post_init__(self) -> None:
        check_name("policy preset", self.policy, POLICY_PRESETS)
        check_name("label preset", self.labels, LABEL_PRESETS)
        positive = {
            "horizon": self.horizon,
            "steps": self.steps,
            "batch_size": self.batch_size,
            "checkpoint_every": self.checkpoint_every,
            "keep_checkpoints": self.keep_checkpoints,
            "log_every": self.log_every,
            "lora_rank": self.lora_rank,
        }
        for name, value in positive.items():
            if not isinstance(value, int) or value < 1:
                raise InvalidValueError(f"train config {name}={value!r}: expected an int >= 1")
        if not self.lr > 0:
            raise InvalidValueError(f"train config lr={self.lr!r}: expected > 0")
        if self.warmup_steps < 0 or self.num_workers < 0 or self.export_every < 0:
            raise InvalidValueError(
                f"train config warmup_steps={self.warmup_steps}, num_workers={self.num_workers}, "
                f"export_every={self.export_every}: expected >= 0"
            )
        if not 0.0 <= self.ema_decay < 1.0:
            raise InvalidValueError(f"train config ema_decay={self.ema_decay!r}: expected [0, 1)")
        if not 0.0 <= self.min_lr_ratio <= 1.0:
            raise InvalidValueError(
                f"train config min_lr_ratio={self.min_lr_ratio!r}: expected [0, 1]"
            )
        if self.grad_clip < 0 or self.weight_decay < 0:
            raise InvalidValueError("train config grad_clip and weight_decay must be >= 0")
        if self.lora and self.init_from is None and self.init_from_pi0 is None:
            raise InvalidValueError(
                "train config lora=True needs init_from=RUN or init_from_pi0=FILE: LoRA "
                "fine-tunes a trained base policy"
            )
        self._check_pi0()
        self.policy_config()  # a bad view, size or override fails here, before any work

    def _check_pi0(self) -> None:
        """`init_from_pi0` trains the routed pi0: pi0 size, a router, its tokenizer, no base run."""
        if self.init_from_pi0 is None:
            if self.tokenizer is not None:
                raise InvalidValueError("train config tokenizer is read only with init_from_pi0")
            if self.size == "pi0":
                # SelVLA's own policy at pi0 size has stand-in layers, for FLOP counts only.
                raise InvalidValueError(
                    'train config size="pi0" trains a pretrained pi0: pass init_from_pi0=FILE '
                    "(--init-from-pi0, a LeRobot pi0 model.safetensors) and tokenizer=FOLDER"
                )
            return
        needs = {
            f'size="pi0", not {self.size!r}': self.size == "pi0",
            "tokenizer=FOLDER (that pi0's own, e.g. PaliGemma's)": self.tokenizer is not None,
            f"a router preset, not {self.policy!r}": self.has_router,
            "no init_from as well": self.init_from is None,
        }
        missing = [need for need, met in needs.items() if not met]
        if missing:
            raise InvalidValueError(f"train config init_from_pi0 needs {'; '.join(missing)}")

    def policy_config(self) -> PolicyConfig:
        """The resolved model config this run trains (views, size, horizon, λ)."""
        extra: dict[str, Any] = {"views": tuple(self.views)} if self.views is not None else {}
        return policy_config(
            self.policy,
            size=self.size,
            horizon=self.horizon,
            routing_loss_weight=self.routing_loss_weight,
            **extra,
            **self.policy_overrides,
        )

    @property
    def has_router(self) -> bool:
        router = self.policy_overrides.get("router", POLICY_PRESETS[self.policy].router)
        return router != "none"

    @property
    def label_source(self) -> str | None:
        """Dataset label source the loader must provide, None when the router is unsupervised."""
        return LABEL_PRESETS[self.labels].source if self.has_router else None

    @property
    def routing_loss_weight(self) -> float:
        return LABEL_PRESETS[self.labels].routing_loss_weight if self.has_router else 0.0

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["views"] = list(self.views) if self.views is not None else None
        out["betas"] = list(self.betas)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InvalidValueError(
                f"train config: unknown fields {unknown}; valid: {sorted(known)}"
            )
        data = dict(data)
        for key in ("views", "betas"):
            if data.get(key) is not None:
                data[key] = tuple(data[key])
        return cls(**data)

    def replace(self, **changes: Any) -> "TrainConfig":
        known = {f.name for f in dataclasses.fields(self)}
        for key in changes:
            check_name("train config field", key, known)
        return dataclasses.replace(self, **changes)


RECIPE_EMA_DECAY = 0.999
RECIPE_POLICY: dict[str, Any] = {
    "delta_actions": True,
    "previous_action": True,
    "noise_temperature": 0.5,
}
"""The competence recipe (issue 11), what every preset trains with on top of the bare
`TrainConfig` and `PolicyConfig`: an EMA of the weights exported (decay `RECIPE_EMA_DECAY`),
delta actions, the previous action as an extra state input, and sampling from noise of half
the standard deviation (an inference setting the exported policy keeps). With four flow draws
per observation (`PolicyConfig.flow_samples`) and temporally ensembled execution
(`selvla.eval.rollout.TEMPORAL_ENSEMBLE`) it is the competence ablation's `combined_ensemble`,
chosen on validation seeds: 63.3 % average sub-task success against 40.8 % for the recipe
before it, +22.5 points [+11.1, +33.6]; measured once on the test seeds afterwards, 53.3 %
against 33.3 % (results/competence_combined_ensemble.json, competence_v4_test*.json). The
privileged ceiling and static fusion with it: results/competence_final_v1.json."""


def _preset(policy: str, labels: str = "oracle_labels", **policy_overrides: Any) -> TrainConfig:
    return TrainConfig(
        policy=policy,
        labels=labels if policy in ROUTED_POLICIES else "no_labels",
        ema_decay=RECIPE_EMA_DECAY,
        policy_overrides={**RECIPE_POLICY, **policy_overrides},
    )


TRAIN_PRESETS: dict[str, TrainConfig] = {
    **{name: _preset(name) for name in TABLE1_POLICIES},
    "channel_concat": _preset("channel_concat"),
    # The skill ceilings: rgb_only plus the simulator's hidden variable (no labels, as
    # rgb_only), and the paper's router plus it (oracle labels, as the router).
    "privileged": _preset("privileged"),
    "privileged_router": _preset("privileged_router"),
    **{
        f"router_wrist_prompt_{labels}": _preset("router_wrist_prompt", labels)
        for labels in LABEL_PRESETS
    },
    # The paper's router is a softmax, which cannot express multi-hot labels; DESIGN.md asks
    # for the per-view sigmoid next to it, trained with the same focal loss.
    "router_wrist_prompt_sigmoid": _preset("router_wrist_prompt", router_activation="sigmoid"),
}
"""Table I columns (router presets on oracle labels, the simulator's stand-in for the paper's
human/VLM labels), `channel_concat`, the skill ceilings `privileged` (rgb_only + the hidden
variable) and `privileged_router` (router_wrist_prompt + it), and the labeling study on the
paper's router; every one with the competence recipe (`RECIPE_POLICY`)."""


def train_config(name: str, **overrides: Any) -> TrainConfig:
    """The preset `name` with `overrides` applied; a typo is answered with the closest name.
    `policy_overrides` are merged into the preset's (the recipe's levers stay unless named).

    With `init_from_pi0` the preset comes without the recipe: the routed pi0 applies none of
    `RECIPE_POLICY`'s levers, and an EMA of its 3.3B weights would be a second fp32 copy of
    them (pass `ema_decay` to have one)."""
    check_name("train preset", name, TRAIN_PRESETS)
    preset = TRAIN_PRESETS[name]
    if overrides.get("init_from_pi0") is not None:
        bare = {k: v for k, v in preset.policy_overrides.items() if k not in RECIPE_POLICY}
        preset = preset.replace(ema_decay=0.0, policy_overrides=bare)
    if "policy_overrides" in overrides:
        merged = {**preset.policy_overrides, **overrides["policy_overrides"]}
        overrides = {**overrides, "policy_overrides": merged}
    return preset.replace(**overrides) if overrides else preset
