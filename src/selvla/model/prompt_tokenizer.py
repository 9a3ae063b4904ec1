"""Offline prompt tokens: a hashed-word tokenizer and its embedding.

Owns text → token ids → [B, L, D] embeddings. Nothing is downloaded: a word is lower-cased and
hashed (CRC-32, stable across processes and machines) into one of `vocab_size - 2` buckets, so an
unseen word still gets an id; rare collisions merely share an embedding. Knows nothing of images
or actions.
"""

import re
import zlib
from collections.abc import Sequence
from functools import lru_cache

import torch
from torch import nn

PAD_ID = 0
BOS_ID = 1
"""Every prompt starts with BOS, so even an empty prompt has one valid token to pool over."""

_WORD = re.compile(r"[a-z0-9]+|[^\sa-z0-9]")


class HashedWordTokenizer:
    """Words and punctuation marks → ids in [2, vocab_size); padded to `max_tokens`."""

    def __init__(self, vocab_size: int, max_tokens: int) -> None:
        self.vocab_size = vocab_size
        self.max_tokens = max_tokens
        self._encode = lru_cache(maxsize=1024)(self._encode_one)

    def _encode_one(self, text: str) -> tuple[int, ...]:
        buckets = self.vocab_size - 2
        ids = [2 + zlib.crc32(word.encode()) % buckets for word in _WORD.findall(text.lower())]
        return (BOS_ID, *ids[: self.max_tokens - 1])

    def __call__(self, prompts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        """prompts: B strings → ids [B, L] int64 and mask [B, L] bool (True = a real token)."""
        ids = torch.full((len(prompts), self.max_tokens), PAD_ID, dtype=torch.long)
        for row, text in enumerate(prompts):
            encoded = self._encode(text)
            ids[row, : len(encoded)] = torch.tensor(encoded)
        return ids, ids != PAD_ID


class PromptEmbedding(nn.Module):
    """Token ids → [B, L, D] with learned positions (the backbone has no positions of its own)."""

    def __init__(self, vocab_size: int, max_tokens: int, width: int) -> None:
        super().__init__()
        self.tokens = nn.Embedding(vocab_size, width)
        nn.init.normal_(self.tokens.weight, std=0.02)
        self.position = nn.Parameter(torch.randn(1, max_tokens, width) * 0.02)

    def forward(self, ids: torch.Tensor) -> torch.Tensor:
        """ids: [B, L] int64 → [B, L, D]."""
        return self.tokens(ids) + self.position[:, : ids.shape[1]]
