"""LoRA fine-tuning of a (routed) pi0: the paper's recipe (III-A) on pi0's weights.

    LoRA (rank r, scale α / r):  every nn.Linear of the Gemma VLM (`vlm.language_model`), of the
                                 Gemma action expert (`expert`), and pi0's action heads
                                 (`state_proj`, `action_in_proj`, `action_time_mlp_in/out`,
                                 `action_out_proj`)
    trained in full:             the Camera Router (`router`) and the gated fusion (`fusion`)
    frozen:                      everything else: SigLIP and PaliGemma's projector, the text
                                 embedding, the RMSNorms, every base weight under an adapter

The targets are SelVLA's own policy's (`selvla.model.lora`: LoRA on every linear layer of the
backbone and of the action expert, whose projections in and out of the action width belong to
it), and the action heads are among LeRobot's default PEFT targets for pi0 too. SigLIP stays
frozen without adapters, as the project's image encoders do under LoRA. Since LoRA B starts at 0
and the fusion at its pass-through, a freshly adapted routed pi0 is pi0 on the wrist view. The
last VLM layer's q_proj, o_proj and MLP adapters get no gradient: pi0 reads only the prefix's
keys and values, never the VLM's last output (so in LeRobot's pi0); they are kept, a few
parameters, so that "every linear layer" stays the rule.
`merge_pi0_lora` folds the adapters back into plain linear layers, so that `save_pi0` writes a
checkpoint in LeRobot's layout (plus the router and fusion) again. Knows nothing of training
loops or files.
"""

from peft.tuners.lora import LoraLayer
from torch import nn

from selvla.core.errors import InvalidValueError
from selvla.model.lora import FULLY_TRAINED, add_adapters, report_trainable, train_only
from selvla.model.pi0.model import Pi0Model

LORA_MODULES = ("vlm.language_model", "expert")
"""The two Gemmas: every linear layer under them gets an adapter."""
ACTION_HEADS = (
    "state_proj",
    "action_in_proj",
    "action_time_mlp_in",
    "action_time_mlp_out",
    "action_out_proj",
)
"""pi0's own linear layers between the robot's vectors and the expert's width."""


def lora_targets(model: Pi0Model) -> list[str]:
    """The full names of the linear layers `apply_pi0_lora` adapts."""
    under = tuple(f"{name}." for name in LORA_MODULES)
    return [
        name
        for name, module in model.named_modules()
        if isinstance(module, nn.Linear) and (name.startswith(under) or name in ACTION_HEADS)
    ]


def apply_pi0_lora(
    model: Pi0Model, rank: int = 16, alpha: int | None = None, verbose: bool = True
) -> Pi0Model:
    """Insert LoRA adapters (alpha defaults to rank) in place and freeze every base weight; the
    router and the fusion, where the model has them, stay fully trainable. Prints the trainable
    count when `verbose`. Returns the same model, with `model.lora` = {"rank", "alpha"}."""
    if rank < 1:
        raise InvalidValueError(f"LoRA rank={rank} must be >= 1")
    if model.lora is not None:
        raise InvalidValueError(f"the pi0 model already has LoRA adapters {model.lora}")
    alpha = rank if alpha is None else alpha
    add_adapters(model, lora_targets(model), rank, alpha)
    train_only(model, FULLY_TRAINED)
    model.lora = {"rank": rank, "alpha": alpha}
    if verbose:
        report_trainable(model, rank)
    return model


def merge_pi0_lora(model: Pi0Model) -> Pi0Model:
    """Fold every adapter into its base weight (W + (α / r)·B·A) and put the plain nn.Linear
    back, in place; every parameter becomes trainable again. Returns the same model."""
    if model.lora is None:
        raise InvalidValueError("the pi0 model has no LoRA adapters to merge")
    adapted = [(n, m) for n, m in model.named_modules() if isinstance(m, LoraLayer)]
    for name, layer in adapted:
        layer.merge()
        parent, _, child = name.rpartition(".")
        setattr(model.get_submodule(parent), child, layer.get_base_layer())
    for param in model.parameters():
        param.requires_grad = True
    model.lora = None
    return model
