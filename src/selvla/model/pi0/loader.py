"""Loading and saving pi0 checkpoints (one safetensors file) in LeRobot's two key layouts.

Owns the rule that every key is accounted for: a tensor the model needs and the file lacks, a
tensor the file has and nothing reads, or a shape that differs from the model's raises
`CheckpointError` naming the key as the file spells it. The two vocabulary heads pi0 never reads
are the one exception (`checkpoint_layout`). Sizes come from the tensors' shapes; what no shape
holds (the KV and SigLIP head counts, the horizon) is an argument with pi0's value as default.
Tensors are read one at a time and cast to the model's dtype, so a 3.5B checkpoint needs little
more memory than the model.

A routed pi0 (`RoutedPi0Model`) adds the router's and the fusion's tensors (`router.*`,
`fusion.*`, behind `model.` in the lerobot layout) and writes its `Pi0RoutingConfig` as JSON in
the file's metadata (`ROUTING_METADATA`). Loading into a routed model, a file with none of those
tensors (a LeRobot pi0 checkpoint) leaves them at their init; a file with any of them must have
all of them, and every other key is checked as above. Knows nothing of policies, tokenisers or
training.
"""

import json
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from selvla.core import atomic
from selvla.core.errors import CheckpointError, InvalidValueError, check_name, closest_name
from selvla.model.pi0 import checkpoint_layout as layout
from selvla.model.pi0.config import Pi0Config
from selvla.model.pi0.model import Pi0Model
from selvla.model.pi0.routed_model import ROUTING_MODULES, RoutedPi0Model
from selvla.model.pi0.routing_config import Pi0RoutingConfig

Shapes = Mapping[str, tuple[int, ...]]
MAX_LISTED = 5
"""Keys a missing / unexpected error lists before it counts the rest."""
ROUTING_METADATA = "selvla.pi0_routing"
"""The metadata key of a routed pi0's `Pi0RoutingConfig.to_dict()`, as JSON."""


@dataclass(frozen=True)
class _ShapeReader:
    """A checkpoint's shapes by LeRobot name; errors spell the key as the file does."""

    shapes: Shapes
    kind: str
    source: str

    def shape(self, name: str) -> tuple[int, ...]:
        if name not in self.shapes:
            key = layout.file_key(name, self.kind)
            raise CheckpointError(f"{self.source}: lacks {key!r}, which gives pi0's sizes")
        return self.shapes[name]

    def rows(self, name: str, parts: int = 1) -> int:
        """Rows of `name`, divided into `parts` equal heads."""
        rows = self.shape(name)[0]
        if rows % parts:
            key = layout.file_key(name, self.kind)
            raise CheckpointError(f"{self.source}: {key!r} has {rows} rows, not {parts} heads")
        return rows // parts

    def layers(self, prefix: str) -> int:
        """How many `{prefix}layers.<i>.` there are (a gap shows up later as missing keys)."""
        pattern = re.compile(re.escape(prefix) + r"layers\.(\d+)\.")
        found = {int(m.group(1)) for name in self.shapes if (m := pattern.match(name))}
        if not found:
            key = layout.file_key(prefix, self.kind)
            raise CheckpointError(f"{self.source}: has no {key}layers.<i> tensors")
        return max(found) + 1


def config_from_shapes(
    file_shapes: Shapes,
    source: str,
    *,
    horizon: int = 50,
    kv_heads: int = 1,
    vision_heads: int = 16,
) -> Pi0Config:
    """Every size of pi0 from a checkpoint's shapes (file key → shape, either layout).

    kv_heads: Gemma's key-value heads (every pi0 has 1); with it, the k_proj rows give head_dim
    and the q_proj rows the query heads. vision_heads: SigLIP's heads (So400m: 16), which no
    shape separates from its width. horizon: the action chunk, which no tensor holds.
    """
    kind = layout.detect_layout(file_shapes, source)
    names, _ = layout.lerobot_names(file_shapes, kind, source)
    read = _ShapeReader({n: file_shapes[k] for n, k in names.items()}, kind, source)
    vocab, width = read.shape(layout.TEXT_EMBEDDING)
    attention = layout.LANGUAGE + "layers.0.self_attn."
    head_dim = read.rows(attention + "k_proj.weight", kv_heads)
    vision_width, _, _, patch = read.shape(layout.VISION + "embeddings.patch_embedding.weight")
    patches = read.rows(layout.VISION + "embeddings.position_embedding.weight")
    grid = math.isqrt(patches)
    if grid**2 != patches:
        raise CheckpointError(f"{source}: {patches} SigLIP positions do not form a square grid")
    return Pi0Config(
        vocab_size=vocab,
        width=width,
        depth=read.layers(layout.LANGUAGE),
        mlp=read.rows(layout.LANGUAGE + "layers.0.mlp.gate_proj.weight"),
        heads=read.rows(attention + "q_proj.weight", head_dim),
        kv_heads=kv_heads,
        head_dim=head_dim,
        expert_width=read.rows(layout.EXPERT + "norm.weight"),
        expert_mlp=read.rows(layout.EXPERT + "layers.0.mlp.gate_proj.weight"),
        image_size=grid * patch,
        patch_size=patch,
        vision_width=vision_width,
        vision_depth=read.layers(layout.VISION + "encoder."),
        vision_mlp=read.rows(layout.VISION + "encoder.layers.0.mlp.fc1.weight"),
        vision_heads=vision_heads,
        state_dim=read.shape("state_proj.weight")[1],
        action_dim=read.shape("action_in_proj.weight")[1],
        horizon=horizon,
    )


def _listed(keys: list[str]) -> str:
    more = f" and {len(keys) - MAX_LISTED} more" if len(keys) > MAX_LISTED else ""
    return ", ".join(map(repr, keys[:MAX_LISTED])) + more


def _check_keys(
    expected: Shapes, found: Mapping[str, str], shapes: Shapes, kind: str, source: str
) -> None:
    """expected: name → the model's shape; found: name → file key; shapes: by file key."""
    missing = sorted(layout.file_key(n, kind) for n in expected.keys() - found.keys())
    if missing:
        raise CheckpointError(f"{source}: lacks {len(missing)} pi0 tensor(s): {_listed(missing)}")
    extra = sorted(found[n] for n in found.keys() - expected.keys())
    if extra:
        hint = closest_name(extra[0], [layout.file_key(n, kind) for n in expected])
        did_you_mean = f"; did you mean {hint!r}?" if hint else ""
        raise CheckpointError(
            f"{source}: {len(extra)} tensor(s) no pi0 module reads: {_listed(extra)}{did_you_mean}"
        )
    for name, shape in expected.items():
        if tuple(shapes[found[name]]) != tuple(shape):
            raise CheckpointError(
                f"{source}: {found[name]!r} has shape {list(shapes[found[name]])}, the model "
                f"expects {list(shape)}"
            )


def _check_heads(model: Pi0Model, unused: set[str], shapes: Shapes, source: str) -> None:
    """The dropped heads must still fit the model: [vocab, width] and [*, expert_width]."""
    c = model.config
    for key in unused:
        shape = tuple(shapes[key])
        is_text = key.endswith(layout.TEXT_HEAD)
        wanted = (c.vocab_size, c.width) if is_text else (shape[0], c.expert_width)
        if shape != wanted:
            raise CheckpointError(f"{source}: {key!r} has shape {list(shape)}, expected {wanted}")


def _is_routing(name: str) -> bool:
    return name.split(".", 1)[0] in ROUTING_MODULES


def _targets(model: Pi0Model, found: Mapping[str, str]) -> dict[str, torch.Tensor]:
    """The model's tensors by LeRobot name that the file must hold: all of them, but for the
    router and fusion of a routed model when the file has none of theirs (they keep their init)."""
    targets = {layout.lerobot_name(k): v for k, v in model.state_dict().items()}
    if isinstance(model, RoutedPi0Model) and not any(map(_is_routing, found)):
        return {name: t for name, t in targets.items() if not _is_routing(name)}
    return targets


def load_weights(
    model: Pi0Model, shapes: Shapes, read: Callable[[str], torch.Tensor], source: str
) -> None:
    """Copy a checkpoint into `model`, cast to its dtype, after checking every key.

    shapes: file key → shape; read: file key → tensor (called once per key, one at a time).
    """
    kind = layout.detect_layout(shapes, source)
    found, unused = layout.lerobot_names(shapes, kind, source)
    targets = _targets(model, found)
    _check_keys({n: tuple(t.shape) for n, t in targets.items()}, found, shapes, kind, source)
    _check_heads(model, unused, shapes, source)
    with torch.no_grad():
        for name, target in targets.items():
            target.copy_(read(found[name]))  # state_dict() shares the parameters' storage


def load_state_dict(model: Pi0Model, tensors: Mapping[str, torch.Tensor], source: str) -> None:
    """`load_weights` from tensors in memory (either layout)."""
    shapes = {k: tuple(v.shape) for k, v in tensors.items()}
    load_weights(model, shapes, tensors.__getitem__, source)


def _file_routing(
    metadata: Mapping[str, str] | None, shapes: Shapes, source: str
) -> Pi0RoutingConfig | None:
    """The routing a file was saved with; None for a plain pi0 file (no routing tensors)."""
    names, _ = layout.lerobot_names(shapes, layout.detect_layout(shapes, source), source)
    text = (metadata or {}).get(ROUTING_METADATA)
    if text is None:
        if any(map(_is_routing, names)):
            raise CheckpointError(
                f"{source}: has router and fusion tensors but no {ROUTING_METADATA!r} metadata; "
                "pass routing=Pi0RoutingConfig(...) to say how it routes"
            )
        return None
    try:
        return Pi0RoutingConfig.from_dict(json.loads(text))
    except (json.JSONDecodeError, InvalidValueError, TypeError) as error:
        raise CheckpointError(f"{source}: {ROUTING_METADATA!r} metadata: {error}") from error


def load_pi0(
    path: str | Path,
    *,
    routing: Pi0RoutingConfig | None = None,
    horizon: int = 50,
    kv_heads: int = 1,
    vision_heads: int = 16,
    dtype: torch.dtype = torch.float32,
) -> Pi0Model:
    """A `Pi0Model` sized by and loaded from a `model.safetensors` in either LeRobot layout.

    routing: build a `RoutedPi0Model` routing so (its router and fusion from the file if it has
    them, else from their init: routing a LeRobot pi0). None: routed as the file's metadata
    says when the file is a routed pi0's, else a plain `Pi0Model`.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such pi0 checkpoint file")
    source = str(path)
    with safe_open(str(path), framework="pt") as file:
        shapes = {k: tuple(file.get_slice(k).get_shape()) for k in file.keys()}  # noqa: SIM118
        config = config_from_shapes(
            shapes, source, horizon=horizon, kv_heads=kv_heads, vision_heads=vision_heads
        )
        routing = routing or _file_routing(file.metadata(), shapes, source)
        model = Pi0Model(config) if routing is None else RoutedPi0Model(config, routing)
        model = model.to(dtype)
        load_weights(model, shapes, file.get_tensor, source)
    return model


def save_pi0(model: Pi0Model, path: str | Path, kind: str = layout.LEROBOT) -> None:
    """Write `model` as one safetensors file in layout `kind` (`lerobot` or `hub`), atomically.

    The unused heads are written too, so that LeRobot's strict loader takes the file: the text
    head as a copy of the embedding (they were tied), the expert's as zeros. A routed model's
    router and fusion are written too, with its routing config in the metadata (LeRobot's
    loader, which knows neither, refuses such a file).
    """
    check_name("pi0 checkpoint layout", kind, layout.LAYOUTS)
    names = {layout.lerobot_name(k): v for k, v in model.state_dict().items()}
    embedding = names[layout.TEXT_EMBEDDING]
    names[layout.TEXT_HEAD] = embedding.clone()  # safetensors refuses shared storage
    names[layout.EXPERT_HEAD] = embedding.new_zeros(embedding.shape[0], model.config.expert_width)
    if kind == layout.HUB:
        del names[layout.TEXT_EMBEDDING]  # the hub keeps the tied pair under the head's name only
    tensors = {layout.file_key(n, kind): v.contiguous() for n, v in names.items()}
    metadata = {"format": "pt"}
    if isinstance(model, RoutedPi0Model):
        metadata[ROUTING_METADATA] = json.dumps(model.routing.to_dict())
    with atomic.atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=metadata)
