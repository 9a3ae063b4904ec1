"""pi0 on `transformers`' own PaliGemma, SigLIP and Gemma, loading LeRobot's pi0 checkpoints.

Issue 15: the model (`model.Pi0Model`, its joint attention, masks, time embedding and Euler
sampler), the checkpoint reader and writer (`loader`, `checkpoint_layout`) for the layout of
LeRobot 0.6 (huggingface/lerobot 7427f31801f9, v0.6.1-31, pyproject version 0.6.2; unchanged
since v0.6.0): the `model.safetensors` that `PI0Policy.save_pretrained` writes and the converted
hub checkpoints (lerobot/pi0_base); and the routed pi0 (`routed_model.RoutedPi0Model`): the
Camera Router and gated channel fusion in front of the prefix, loadable from a LeRobot pi0;
FLOP counts of a chunk per component on the meta device (`flops`, `selvla bench model`); and
its training: the loss (`training_loss`: LeRobot's flow matching + 0.1 × the focal routing
loss), the preprocessing of the data contract's batches (`inputs`: images, local tokenizer,
normalised and padded vectors), PEFT LoRA (`lora`) and the policy the training loop trains
(`policy.Pi0Policy`, `selvla train --size pi0 --init-from-pi0 FILE --tokenizer DIR --lora`).

`selvla eval` and `selvla serve` open its runs through `selvla.model.policy.load_policy`.

Needs `transformers` >= 5.4 at import and raises ImportError saying so where it is older. `peft`
already brings some `transformers` in; `import selvla.model` does not import this package, so the
rest of SelVLA works with whichever version that is. Knows nothing of the simulator or datasets.
"""

from selvla.model.pi0.checkpoint_layout import HUB, LAYOUTS, LEROBOT
from selvla.model.pi0.config import PI0_SIZES, Pi0Config
from selvla.model.pi0.inputs import PROMPT_TOKENS, Pi0Inputs, load_tokenizer
from selvla.model.pi0.loader import config_from_shapes, load_pi0, load_state_dict, save_pi0
from selvla.model.pi0.lora import apply_pi0_lora, lora_targets, merge_pi0_lora
from selvla.model.pi0.model import Pi0Model
from selvla.model.pi0.observation import Pi0Observation
from selvla.model.pi0.policy import Pi0Policy, Pi0PolicyConfig
from selvla.model.pi0.routed_model import RoutedPi0Model, RoutedPrefix
from selvla.model.pi0.routing_config import Pi0RoutingConfig
from selvla.model.pi0.training_loss import Pi0LossConfig, Pi0TrainingBatch, routed_pi0_loss

__all__ = [
    "HUB",
    "LAYOUTS",
    "LEROBOT",
    "PI0_SIZES",
    "PROMPT_TOKENS",
    "Pi0Config",
    "Pi0Inputs",
    "Pi0LossConfig",
    "Pi0Model",
    "Pi0Observation",
    "Pi0Policy",
    "Pi0PolicyConfig",
    "Pi0RoutingConfig",
    "Pi0TrainingBatch",
    "RoutedPi0Model",
    "RoutedPrefix",
    "apply_pi0_lora",
    "config_from_shapes",
    "load_pi0",
    "load_state_dict",
    "load_tokenizer",
    "lora_targets",
    "merge_pi0_lora",
    "routed_pi0_loss",
    "save_pi0",
]
