"""The key names of pi0 checkpoints in LeRobot's two layouts, and how they map onto `Pi0Model`.

Followed: LeRobot 0.6 as of huggingface/lerobot 7427f31801f9 (v0.6.1-31, pyproject 0.6.2; the
names are the same in v0.6.0 and v0.6.1): `src/lerobot/policies/pi0/modeling_pi0.py` and
`src/lerobot/policies/pi_gemma.py`, on transformers >= 5.4, < 5.6. Its PI0Pytorch names every
tensor under `paligemma_with_expert.` (the VLM `paligemma.model.{vision_tower.vision_model,
multi_modal_projector, language_model}`, the expert `gemma_expert.model`) or at the top
(`state_proj`, `action_in_proj`, `action_time_mlp_in`, `action_time_mlp_out`, `action_out_proj`).
Files keep SigLIP under `vision_tower.vision_model.` whichever `transformers` reads them (newer
ones drop `vision_model` from the module tree; `lerobot_name` maps both). Two layouts hold
those names:

    lerobot  what `PI0Policy.save_pretrained` writes: every name behind `model.`; the text
             embedding as `…language_model.embed_tokens.weight` (and, untied, `…paligemma.lm_head`)
    hub      the converted hub checkpoints (lerobot/pi0_base): no prefix; the text embedding only
             as `paligemma_with_expert.paligemma.lm_head.weight` (tied to it when converted);
             LeRobot also accepts `time_mlp_in` / `time_mlp_out` for the action-time MLP there

Both carry two vocabulary heads pi0 never reads: `…paligemma.lm_head.weight` (beside the
embedding) and `…gemma_expert.lm_head.weight` (a leftover of the expert's Gemma class). They are
accepted and dropped on reading; written so that LeRobot's strict loader accepts our files.
A routed pi0's own tensors (`router.*`, `fusion.*`) keep their module names in both layouts
(behind `model.` in the lerobot one). Knows nothing of tensors' values or of files.
"""

from collections.abc import Iterable

from selvla.core.errors import CheckpointError

LEROBOT = "lerobot"
HUB = "hub"
LAYOUTS = (LEROBOT, HUB)
POLICY_PREFIX = "model."
"""Where `PI0Policy` keeps its PI0Pytorch."""

VISION = "paligemma_with_expert.paligemma.model.vision_tower.vision_model."
PROJECTOR = "paligemma_with_expert.paligemma.model.multi_modal_projector."
LANGUAGE = "paligemma_with_expert.paligemma.model.language_model."
EXPERT = "paligemma_with_expert.gemma_expert.model."
TEXT_EMBEDDING = LANGUAGE + "embed_tokens.weight"
TEXT_HEAD = "paligemma_with_expert.paligemma.lm_head.weight"
EXPERT_HEAD = "paligemma_with_expert.gemma_expert.lm_head.weight"
TIME_MLP_ALIASES = {"time_mlp_in.": "action_time_mlp_in.", "time_mlp_out.": "action_time_mlp_out."}
"""Hub-layout names → ours (LeRobot renames them so before loading)."""

_MODULE_TO_LEROBOT = (
    # transformers' SigLIP keeps its layers under `vision_model.` in some versions, not in others.
    ("vlm.vision_tower.vision_model.", VISION),
    ("vlm.vision_tower.", VISION),
    ("vlm.multi_modal_projector.", PROJECTOR),
    ("vlm.language_model.", LANGUAGE),
    ("expert.", EXPERT),
)


def lerobot_name(module_key: str) -> str:
    """A `Pi0Model.state_dict()` key → its LeRobot PI0Pytorch name (no `model.` prefix)."""
    for ours, theirs in _MODULE_TO_LEROBOT:
        if module_key.startswith(ours):
            return theirs + module_key.removeprefix(ours)
    return module_key


def file_key(name: str, layout: str) -> str:
    """A LeRobot PI0Pytorch name → the key it has in a file of `layout`."""
    if layout == HUB:
        return TEXT_HEAD if name == TEXT_EMBEDDING else name
    return POLICY_PREFIX + name


def detect_layout(keys: Iterable[str], source: str) -> str:
    """`lerobot` when every key starts with `model.`, `hub` when none does; mixed is an error."""
    keys = list(keys)
    prefixed = [k for k in keys if k.startswith(POLICY_PREFIX)]
    if not prefixed:
        return HUB
    if len(prefixed) == len(keys):
        return LEROBOT
    stray = next(k for k in keys if not k.startswith(POLICY_PREFIX))
    raise CheckpointError(
        f"{source}: mixes LeRobot's two layouts: {prefixed[0]!r} has the `model.` prefix, "
        f"{stray!r} has not"
    )


def lerobot_names(keys: Iterable[str], layout: str, source: str) -> tuple[dict[str, str], set[str]]:
    """Read a file's keys as LeRobot PI0Pytorch names.

    Returns (name → the file's key for every tensor pi0 uses, the keys of the unused heads).
    Two keys that would read as one name (`time_mlp_in` beside `action_time_mlp_in`) are an error.
    """
    names: dict[str, str] = {}
    for key in keys:
        name = key.removeprefix(POLICY_PREFIX) if layout == LEROBOT else key
        if layout == HUB:
            for alias, ours in TIME_MLP_ALIASES.items():
                if name.startswith(alias):
                    name = ours + name.removeprefix(alias)
        if name in names:
            raise CheckpointError(f"{source}: {names[name]!r} and {key!r} are the same tensor")
        names[name] = key
    unused = {names.pop(EXPERT_HEAD)} if EXPERT_HEAD in names else set()
    if TEXT_HEAD in names:
        if TEXT_EMBEDDING in names:
            unused.add(names.pop(TEXT_HEAD))
        else:  # the hub layout, or a save that kept only one name of the tied pair
            names[TEXT_EMBEDDING] = names.pop(TEXT_HEAD)
    return names, unused
