"""From SelVLA's batch contract to pi0's inputs, as LeRobot 0.6's pi0 preprocesses them.

    images  uint8 [B, H, W, 3] → float [0, 1] → resized to S×S keeping the aspect ratio
            (bilinear, centred black padding) → 2x − 1 in [−1, 1], channels first
            (PI0Policy._preprocess_images; openpi's resize_with_pad); an absent camera is
            all −1 with mask False, as LeRobot fills a missing one
    prompt  "task\\n" (Pi0NewLineProcessor appends the newline PaliGemma expects), tokenised to
            `prompt_tokens` ids (LeRobot's tokenizer_max_length, 48), truncated, padded on the
            right (TokenizerProcessorStep)
    state   normalised, zero-padded to the model's state_dim (prepare_state)
    actions normalised, zero-padded to the model's action_dim (prepare_action)

Normalisation is the `Normalizer` the caller passes (SelVLA's, from the dataset's statistics;
LeRobot's pi0 uses mean/std for both), or none for a batch already normalised. The tokenizer is
a local folder that `transformers.AutoTokenizer` reads (for real pi0 weights, PaliGemma's:
google/paligemma-3b-pt-224, downloaded beforehand); nothing is fetched from a hub. Owns the
checks at this boundary: a missing key, a wrong dtype or shape, a robot vector wider than the
model's, a token id past the model's text embedding, each named. Knows nothing of the networks.
"""

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from transformers import AutoTokenizer, PreTrainedTokenizerBase

from selvla.core.constants import (
    ACTION,
    ACTION_IS_PAD,
    CAMERA_LABELS,
    OBS_STATE,
    ROUTED_VIEWS,
    TASK,
    image_key,
    image_mask_key,
)
from selvla.core.errors import InvalidValueError
from selvla.data.normalizer import Normalizer
from selvla.model.pi0.config import Pi0Config
from selvla.model.pi0.observation import Pi0Observation
from selvla.model.pi0.routing_config import Pi0RoutingConfig
from selvla.model.pi0.training_loss import Pi0TrainingBatch

PROMPT_TOKENS = 48
"""LeRobot pi0's tokenizer_max_length."""


def load_tokenizer(path: str | Path) -> PreTrainedTokenizerBase:
    """A local tokenizer folder (tokenizer.json + tokenizer_config.json) with a pad token."""
    folder = Path(path)
    if not folder.is_dir():
        raise InvalidValueError(
            f"tokenizer {str(path)!r} is not a folder: pass a local tokenizer folder "
            "(tokenizer.json, tokenizer_config.json), e.g. google/paligemma-3b-pt-224 "
            "downloaded beforehand; nothing is fetched from a hub"
        )
    try:
        tokenizer = AutoTokenizer.from_pretrained(str(folder), local_files_only=True)
    except (OSError, ValueError, KeyError) as error:
        raise InvalidValueError(
            f"tokenizer folder {str(folder)!r} cannot be read: {error}"
        ) from error
    if tokenizer.pad_token_id is None:
        raise InvalidValueError(
            f"tokenizer {str(folder)!r} has no pad token (set pad_token in tokenizer_config.json)"
        )
    return tokenizer


def resize_with_pad(images: torch.Tensor, size: int) -> torch.Tensor:
    """images: [M, 3, H, W] float in [0, 1] → [M, 3, size, size], the aspect ratio kept and the
    rest padded with 0 (black), centred, the odd pixel at the bottom / right (openpi's rule)."""
    height, width = images.shape[-2:]
    ratio = max(width / size, height / size)
    new_height, new_width = int(height / ratio), int(width / ratio)
    if (new_height, new_width) != (height, width):
        images = F.interpolate(
            images, size=(new_height, new_width), mode="bilinear", align_corners=False
        ).clamp(0.0, 1.0)
    top, left = (size - new_height) // 2, (size - new_width) // 2
    padding = (left, size - new_width - left, top, size - new_height - top)
    return F.pad(images, padding, value=0.0)


def _tensor(batch: Mapping[str, Any], key: str) -> torch.Tensor:
    if key not in batch:
        present = ", ".join(sorted(map(str, batch))) or "none"
        raise InvalidValueError(f"pi0 input lacks {key!r}; keys present: {present}")
    value = batch[key]
    if not isinstance(value, torch.Tensor):
        value = torch.as_tensor(value)
    return value


def _check(key: str, x: torch.Tensor, shape: Sequence[int | str], dtype: str) -> None:
    fits = x.ndim == len(shape) and all(
        isinstance(want, str) or got == want for got, want in zip(x.shape, shape, strict=True)
    )
    kind = {"uint8": x.dtype == torch.uint8, "bool": x.dtype == torch.bool}
    if not fits or not kind.get(dtype, x.is_floating_point()):
        raise InvalidValueError(
            f"pi0 input {key!r}: expected {dtype}[{', '.join(map(str, shape))}], "
            f"got {str(x.dtype).removeprefix('torch.')}{list(x.shape)}"
        )


class Pi0Inputs:
    """Turns batch dicts of the data contract into `Pi0Observation` / `Pi0TrainingBatch`.

    Dims: B batch, V views (in `routing.views` order), S the model's image side, L prompt tokens,
    H horizon, A the robot's action dims, A_pad the model's.
    """

    def __init__(
        self,
        config: Pi0Config,
        routing: Pi0RoutingConfig,
        tokenizer: str | Path | PreTrainedTokenizerBase,
        normalizer: Normalizer | None = None,
        prompt_tokens: int = PROMPT_TOKENS,
    ) -> None:
        if prompt_tokens < 1:
            raise InvalidValueError(f"prompt_tokens={prompt_tokens} must be >= 1")
        self.config = config
        self.routing = routing
        self.tokenizer = (
            tokenizer
            if isinstance(tokenizer, PreTrainedTokenizerBase)
            else load_tokenizer(tokenizer)
        )
        self.normalizer = normalizer
        self.prompt_tokens = prompt_tokens

    def _vector(self, key: str, x: torch.Tensor, width: int) -> torch.Tensor:
        """A robot vector [..., d] → normalised and zero-padded to [..., width], d <= width."""
        dims = x.shape[-1]
        if dims > width:
            raise InvalidValueError(
                f"pi0 input {key!r} has {dims} dims, more than the model's {width} "
                "(its checkpoint's padded width)"
            )
        x = x.float()
        if self.normalizer is not None:
            expected = self.normalizer.shapes.get(key)
            if expected != (dims,):
                raise InvalidValueError(
                    f"pi0 input {key!r} has {dims} dims, the normaliser's statistics "
                    f"{list(expected) if expected else 'none'}"
                )
            device = next(self.normalizer.buffers()).device
            x = self.normalizer.normalize(key, x.to(device))
        return F.pad(x, (0, width - dims))

    def _images(self, batch: Mapping[str, Any], size: int, device: torch.device) -> tuple[
        torch.Tensor, torch.Tensor
    ]:  # fmt: skip
        """→ images [B, V, 3, S, S] in [−1, 1] and masks [B, V] bool."""
        images, masks = [], []
        for view in self.routing.views:
            key, mask_key = image_key(view), image_mask_key(view)
            x = _tensor(batch, key)
            _check(key, x, (size, "H", "W", 3), "uint8")
            mask = torch.ones(size, dtype=torch.bool)
            if mask_key in batch:
                mask = _tensor(batch, mask_key)
                _check(mask_key, mask, (size,), "bool")
            pixels = x.to(device).permute(0, 3, 1, 2).float() / 255.0
            pixels = resize_with_pad(pixels, self.config.image_size) * 2.0 - 1.0
            mask = mask.to(device)
            images.append(torch.where(mask[:, None, None, None], pixels, -1.0))
            masks.append(mask)
        return torch.stack(images, dim=1), torch.stack(masks, dim=1)

    def _prompt(self, batch: Mapping[str, Any], size: int) -> tuple[torch.Tensor, torch.Tensor]:
        """→ token ids [B, L] int64 and mask [B, L] bool."""
        if TASK not in batch:
            raise InvalidValueError(f"pi0 input lacks {TASK!r} (the prompt strings)")
        prompts = batch[TASK]
        if isinstance(prompts, str):
            prompts = [prompts]
        if not isinstance(prompts, Sequence) or not all(isinstance(p, str) for p in prompts):
            raise InvalidValueError(
                f"pi0 input {TASK!r}: expected {size} prompt strings, got {type(prompts).__name__}"
            )
        if len(prompts) != size:
            raise InvalidValueError(f"pi0 input {TASK!r}: {len(prompts)} prompts for {size} states")
        encoded = self.tokenizer(
            [p if p.endswith("\n") else p + "\n" for p in prompts],
            max_length=self.prompt_tokens,
            truncation=True,
            padding="max_length",
            padding_side="right",
            return_tensors="pt",
        )
        tokens = encoded["input_ids"].long()
        if int(tokens.max()) >= self.config.vocab_size:
            raise InvalidValueError(
                f"the tokenizer gave token id {int(tokens.max())}, past the model's text embedding "
                f"of {self.config.vocab_size} rows: another model's tokenizer?"
            )
        return tokens, encoded["attention_mask"].bool()

    def observation(self, batch: Mapping[str, Any], device: str | torch.device = "cpu") -> (
        Pi0Observation
    ):  # fmt: skip
        """batch: `observation.images.<view>` uint8 [B, H, W, 3] for every view (masks
        `observation.image_mask.<view>` bool [B] where given), `observation.state` float [B, d]
        with d <= state_dim, `task` B strings → the observation on `device`."""
        device = torch.device(device)
        state = _tensor(batch, OBS_STATE)
        _check(OBS_STATE, state, ("B", "d"), "float32")
        size = len(state)
        images, masks = self._images(batch, size, device)
        tokens, token_mask = self._prompt(batch, size)
        state = self._vector(OBS_STATE, state, self.config.state_dim)
        return Pi0Observation(
            images=images,
            image_masks=masks,
            tokens=tokens.to(device),
            token_mask=token_mask.to(device),
            state=state.to(device),
        )

    def training_batch(self, batch: Mapping[str, Any], device: str | torch.device = "cpu") -> (
        Pi0TrainingBatch
    ):  # fmt: skip
        """`observation`'s keys plus `action` float [B, H, A], and where given `action_is_pad`
        bool [B, H] and the camera labels [B, len(ROUTED_VIEWS)] (in ROUTED_VIEWS order; the
        routing's routed views are picked from them)."""
        obs = self.observation(batch, device)
        size, horizon = len(obs.state), self.config.horizon
        actions = _tensor(batch, ACTION)
        _check(ACTION, actions, (size, horizon, "A"), "float32")
        action_dim = actions.shape[-1]
        actions = self._vector(ACTION, actions, self.config.action_dim)
        is_pad = labels = None
        if ACTION_IS_PAD in batch:
            is_pad = _tensor(batch, ACTION_IS_PAD)
            _check(ACTION_IS_PAD, is_pad, (size, horizon), "bool")
            is_pad = is_pad.to(device)
        if CAMERA_LABELS in batch:
            labels = _tensor(batch, CAMERA_LABELS)
            _check(CAMERA_LABELS, labels, (size, len(ROUTED_VIEWS)), "float32")
            unlabelled = [v for v in self.routing.routed_views if v not in ROUTED_VIEWS]
            if unlabelled:
                raise InvalidValueError(
                    f"camera labels cover {ROUTED_VIEWS}, not the routed views {unlabelled}"
                )
            columns = [ROUTED_VIEWS.index(v) for v in self.routing.routed_views]
            labels = labels[:, columns].float().to(device)
        return Pi0TrainingBatch(obs, actions.to(device), action_dim, is_pad, labels)

    def decode_actions(self, actions: torch.Tensor, action_dim: int) -> torch.Tensor:
        """A sampled chunk [B, H, A_pad] → the robot's [B, H, A] in raw units (float32)."""
        real = actions[..., :action_dim].float()
        if self.normalizer is None:
            return real
        return self.normalizer.unnormalize(ACTION, real)
