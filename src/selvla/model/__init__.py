"""The routed VLA model: encoders, CameraRouter, gated channel fusion, static-fusion baselines,
a pi0-style backbone with a flow-matching action expert, losses and LoRA fine-tuning.

Knows nothing of MuJoCo, datasets on disk or training loops; it reads the batch contract of
`selvla.core.constants` and carries a `selvla.data.normalizer.Normalizer` in its checkpoints.
"""

from selvla.model.config import POLICY_PRESETS, SIZES, ModelSize, PolicyConfig, policy_config
from selvla.model.lora import apply_lora, count_parameters, load_base_weights
from selvla.model.policy import FORMAT_VERSION, Policy

__all__ = [
    "FORMAT_VERSION",
    "POLICY_PRESETS",
    "SIZES",
    "ModelSize",
    "Policy",
    "PolicyConfig",
    "apply_lora",
    "count_parameters",
    "load_base_weights",
    "policy_config",
]
