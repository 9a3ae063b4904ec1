"""Training: one loop for every policy preset, checkpoints, exact resume, LoRA fine-tuning.

Knows the policy only through its narrow interface (`compute_loss`, `save_pretrained`) and the
dataset only through `torch.utils.data.Dataset` + `stats`; knows nothing of MuJoCo.
"""

from selvla.train.config import LABEL_PRESETS, TRAIN_PRESETS, TrainConfig, train_config

__all__ = ["LABEL_PRESETS", "TRAIN_PRESETS", "TrainConfig", "train_config"]
