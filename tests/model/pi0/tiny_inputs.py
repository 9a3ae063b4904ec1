"""Tiny pi0 inputs shared by the input and policy tests: a model config wider than the robot's
vectors, a word-level tokenizer folder built with the `tokenizers` library (PaliGemma's is out of
reach), a normaliser and a batch of the data contract."""

import dataclasses
import json

import torch
from tokenizers import Tokenizer, models, pre_tokenizers, processors

from selvla.core.constants import ACTION, OBS_STATE, TASK, VIEWS, image_key
from selvla.data.normalizer import Normalizer
from selvla.model.pi0 import PI0_SIZES, Pi0RoutingConfig

CONFIG = dataclasses.replace(PI0_SIZES["tiny"], state_dim=10, action_dim=10)
"""Wider than the robot's 7-D vectors, so that padding shows (pi0 pads 7 to 32)."""
ROUTING = Pi0RoutingConfig(router_hidden=16)
WORDS = ["<pad>", "<eos>", "<bos>", "<unk>", "\n", "pick", "the", "hot", "battery", "up"]
PAD, BOS, UNK, NEWLINE = 0, 2, 3, 4
BATCH, SIDE, ROBOT_DIMS = 2, 64, 7


def save_tokenizer(folder, words=WORDS, config=True):
    """A word-level tokenizer folder: BOS first, as PaliGemma's tokenizer adds it."""
    folder.mkdir(exist_ok=True)
    tokenizer = Tokenizer(models.WordLevel({w: i for i, w in enumerate(words)}, unk_token="<unk>"))
    tokenizer.pre_tokenizer = pre_tokenizers.Sequence(
        [pre_tokenizers.Split(" ", "removed"), pre_tokenizers.Split("\n", "isolated")]
    )
    tokenizer.post_processor = processors.TemplateProcessing(
        single="<bos> $A", special_tokens=[("<bos>", BOS)]
    )
    tokenizer.save(str(folder / "tokenizer.json"))
    if config:
        special = {"pad_token": "<pad>", "bos_token": "<bos>", "eos_token": "<eos>"}
        settings = {"tokenizer_class": "PreTrainedTokenizerFast", "unk_token": "<unk>", **special}
        (folder / "tokenizer_config.json").write_text(json.dumps(settings))
    return folder


def make_normalizer():
    """state ↦ (s − 0.5) / 2, action ↦ (a + 1) / 4."""
    stats = {
        OBS_STATE: {"mean": [0.5] * ROBOT_DIMS, "std": [2.0] * ROBOT_DIMS},
        ACTION: {"mean": [-1.0] * ROBOT_DIMS, "std": [4.0] * ROBOT_DIMS},
    }
    return Normalizer.from_stats(stats, {OBS_STATE: "mean_std", ACTION: "mean_std"}, floors={})


def make_batch(side=SIDE, width=None):
    g = torch.Generator().manual_seed(0)
    width = width or side
    batch = {
        image_key(v): torch.randint(0, 256, (BATCH, side, width, 3), generator=g, dtype=torch.uint8)
        for v in VIEWS
    }
    batch[OBS_STATE] = torch.randn(BATCH, ROBOT_DIMS, generator=g)
    batch[ACTION] = torch.randn(BATCH, CONFIG.horizon, ROBOT_DIMS, generator=g)
    batch[TASK] = ["pick the hot battery", "pick up\n"]
    return batch
