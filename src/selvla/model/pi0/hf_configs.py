"""`Pi0Config` → the `transformers` configs of PaliGemma (SigLIP + Gemma VLM) and the Gemma expert.

Owns the one place that names `transformers`' config fields and the version this package needs.
The constants LeRobot's pi0 leaves at their Gemma / SigLIP defaults stay at those defaults here:
RMSNorm eps 1e-6, RoPE theta 10000, tanh-approximated GELU, SigLIP LayerNorm eps 1e-6, no
biases in Gemma's projections, no SigLIP pooling head. Knows nothing of checkpoints or inputs.
"""

from typing import Any

import transformers
from packaging.version import Version
from transformers import GemmaConfig, PaliGemmaConfig, SiglipVisionConfig

from selvla.model.pi0.config import Pi0Config

MIN_TRANSFORMERS = "5.4"
"""From 5.4 Gemma's `embed_tokens` multiplies by sqrt(width) itself, as pi0 scales its prompt
embeddings; LeRobot 0.6's pi0 and `Pi0Model.embed_prefix` rely on it. (Image features need no
version: `embed_prefix` calls the vision tower and projector directly, so PaliGemma's own
sqrt(width) division of older versions never applies, as in openpi.)"""

if Version(transformers.__version__) < Version(MIN_TRANSFORMERS):
    raise ImportError(
        f"selvla.model.pi0 needs transformers >= {MIN_TRANSFORMERS}, found "
        f"{transformers.__version__}: pip install 'transformers>={MIN_TRANSFORMERS}'"
    )

GELU_TANH = "gelu_pytorch_tanh"


def _gemma(config: Pi0Config, width: int, mlp: int, **vocabulary: Any) -> GemmaConfig:
    return GemmaConfig(
        **vocabulary,
        hidden_size=width,
        intermediate_size=mlp,
        num_hidden_layers=config.depth,
        num_attention_heads=config.heads,
        num_key_value_heads=config.kv_heads,
        head_dim=config.head_dim,
        hidden_act=GELU_TANH,
    )


def paligemma_config(config: Pi0Config) -> PaliGemmaConfig:
    """SigLIP at `image_size` and the Gemma VLM; the projector maps vision_width → width."""
    vision = SiglipVisionConfig(
        hidden_size=config.vision_width,
        intermediate_size=config.vision_mlp,
        num_hidden_layers=config.vision_depth,
        num_attention_heads=config.vision_heads,
        image_size=config.image_size,
        patch_size=config.patch_size,
        hidden_act=GELU_TANH,
        vision_use_head=False,
    )
    text = _gemma(config, config.width, config.mlp, vocab_size=config.vocab_size)
    return PaliGemmaConfig(
        vision_config=vision,
        text_config=text,
        vocab_size=config.vocab_size,
        projection_dim=config.width,
        hidden_size=config.width,
    )


def expert_config(config: Pi0Config) -> GemmaConfig:
    """The action expert: Gemma at expert width, with the VLM's depth and attention shape.

    A vocabulary of one row and no special tokens: the expert reads the suffix projections, never
    token ids, and its `embed_tokens` is dropped once built (LeRobot drops it too).
    """
    no_tokens = {"pad_token_id": None, "bos_token_id": None, "eos_token_id": None}
    return _gemma(config, config.expert_width, config.expert_mlp, vocab_size=1, **no_tokens)
