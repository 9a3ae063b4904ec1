"""The VLM's answer: its JSON schema (sent as `response_format`) and a strict parser.

A chunk answer holds the four reasoning steps of the appendix prompt (movement, gripper, visual
cues, sequence check), the phase (an enum of the workflow's phases), one boolean per routed camera
and a one-line summary that becomes the next chunks' action history. The parser accepts what
real servers return (code fences, a <think> block, prose around the object) and rejects anything
it cannot read unambiguously, with a message that says why: never a silently wrong label.
It knows workflows, not backends or datasets.
"""

import json
import re
from dataclasses import dataclass, field
from typing import Any

from selvla.core.errors import SelvlaError
from selvla.labeling.workflow import Workflow

REASONING_KEYS = ("movement", "gripper", "visual_cues", "sequence_check")
"""The four reasoning steps, asked before the decision so the model reasons first."""

MAX_ANSWER_CHARS = 20_000
"""Longer answers are a model that ignored the schema and rambled; they are rejected."""

MAX_SUMMARY_CHARS = 200
MAX_REASONING_CHARS = 400

_THINK = re.compile(r"<think>.*?</think>", re.DOTALL | re.IGNORECASE)
_FENCE = re.compile(r"```(?:json|JSON)?\s*(.*?)```", re.DOTALL)


class AnswerError(SelvlaError):
    """A VLM answer that cannot be turned into a label; the message says what was wrong."""


@dataclass(frozen=True)
class ChunkAnswer:
    """A validated answer for one chunk.

    Attributes:
        phase: a phase name of the workflow.
        cameras: routed view → whether the VLM calls it active.
        summary: one line, at most `MAX_SUMMARY_CHARS`, for the action history.
        reasoning: the four reasoning steps (possibly empty strings).
        image_phases: the phase of each sampled image, when asked for (else empty).
    """

    phase: str
    cameras: dict[str, bool]
    summary: str
    reasoning: dict[str, str] = field(default_factory=dict)
    image_phases: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = dict(self.reasoning)
        if self.image_phases:
            out["image_phases"] = list(self.image_phases)
        return {**out, "phase": self.phase, "cameras": self.cameras, "summary": self.summary}


def answer_schema(workflow: Workflow, images: int | None = None) -> dict[str, Any]:
    """JSON schema of an answer for `workflow`: phase as an enum, cameras as booleans.

    With `images` = K the answer also lists `image_phases`, the phase of each of the K images.

    No string length limits: not every server's structured-output grammar supports them (the
    parser cuts long strings instead), and enum, boolean and required keys are what matter.
    """
    text = {"type": "string"}
    enum = {"type": "string", "enum": list(workflow.distinct_phases)}
    per_image: dict[str, Any] = {}
    if images is not None:
        per_image["image_phases"] = {
            "type": "array",
            "items": dict(enum),
            "minItems": images,
            "maxItems": images,
        }
    return {
        "type": "object",
        "properties": {
            **{key: dict(text) for key in REASONING_KEYS},
            **per_image,
            "phase": dict(enum),
            "cameras": {
                "type": "object",
                "properties": {view: {"type": "boolean"} for view in workflow.views},
                "required": list(workflow.views),
                "additionalProperties": False,
            },
            "summary": {"type": "string"},
        },
        "required": [*REASONING_KEYS, *per_image, "phase", "cameras", "summary"],
        "additionalProperties": False,
    }


def _extract_object(text: str) -> dict[str, Any]:
    """The one JSON object in `text`, from a fence if there is one, else the first that parses."""
    text = _THINK.sub("", text).strip()
    fenced = _FENCE.findall(text)
    candidates = [f.strip() for f in fenced] if fenced else [text]
    decoder = json.JSONDecoder()
    for candidate in candidates:
        for match in re.finditer(r"\{", candidate):
            try:
                obj, _ = decoder.raw_decode(candidate, match.start())
            except json.JSONDecodeError:
                continue
            if isinstance(obj, dict):
                return obj
    if not text:
        raise AnswerError("empty answer")
    opened, closed = text.count("{"), text.count("}")
    if opened > closed:
        raise AnswerError(
            f"truncated JSON: {opened} '{{' but {closed} '}}' (answer cut off; raise max_tokens)"
        )
    excerpt = text[:80].replace("\n", " ")
    raise AnswerError(f"no JSON object in the answer (starts {excerpt!r})")


def _as_bool(view: str, value: Any) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, int) and value in (0, 1):
        return bool(value)
    if isinstance(value, str) and value.strip().lower() in ("true", "false"):
        return value.strip().lower() == "true"
    raise AnswerError(f"camera {view!r} must be true or false, got {value!r}")


def _one_line(value: Any, limit: int) -> str:
    line = " ".join(str(value).split())
    return line if len(line) <= limit else line[: limit - 1] + "…"


def parse_answer(
    text: str, workflow: Workflow, max_chars: int = MAX_ANSWER_CHARS, images: int | None = None
) -> ChunkAnswer:
    """Validate a raw VLM answer against `workflow`; raise `AnswerError` saying what is wrong.

    Accepted leniently (the meaning is unambiguous): code fences, a <think> block, prose around
    the object, phase case and spacing, cameras as 0/1 or "true"/"false" or as a list of active
    view names, an over-long summary or reasoning (cut to one line). Rejected: an over-long
    answer, no or truncated JSON, a phase outside the workflow, a missing or unknown camera,
    and, when `images` = K is given, `image_phases` that is not a list of K workflow phases.
    """
    if not isinstance(text, str):
        raise AnswerError(f"answer must be text, got {type(text).__name__}")
    if len(text) > max_chars:
        raise AnswerError(f"answer is {len(text)} characters, over the limit of {max_chars}")
    obj = _extract_object(text)
    for key in ("phase", "cameras", "summary"):
        if key not in obj:
            raise AnswerError(f"answer lacks {key!r} (keys: {', '.join(map(str, obj)) or 'none'})")
    phase = _phase(obj["phase"], workflow, "phase")
    image_phases: tuple[str, ...] = ()
    if images is not None:
        listed = obj.get("image_phases")
        if not isinstance(listed, list):
            raise AnswerError(f"answer lacks 'image_phases', a list of {images} phases")
        if len(listed) != images:
            raise AnswerError(f"image_phases has {len(listed)} entries, expected {images}")
        image_phases = tuple(
            _phase(p, workflow, f"image_phases[{i}]") for i, p in enumerate(listed)
        )
    raw_cameras = obj["cameras"]
    if isinstance(raw_cameras, list):
        names = [str(v).strip().lower() for v in raw_cameras]
        unknown = [n for n in names if n not in workflow.views]
        if unknown:
            raise AnswerError(f"unknown cameras {unknown} (valid: {', '.join(workflow.views)})")
        cameras = {view: view in names for view in workflow.views}
    elif isinstance(raw_cameras, dict):
        keyed = {str(k).strip().lower(): v for k, v in raw_cameras.items()}
        unknown = sorted(set(keyed) - set(workflow.views))
        if unknown:
            raise AnswerError(f"unknown cameras {unknown} (valid: {', '.join(workflow.views)})")
        missing = [v for v in workflow.views if v not in keyed]
        if missing:
            raise AnswerError(f"cameras lacks {missing} (expected all of {list(workflow.views)})")
        cameras = {view: _as_bool(view, keyed[view]) for view in workflow.views}
    else:
        raise AnswerError(f"cameras must be an object of booleans, got {raw_cameras!r}")
    reasoning = {k: _one_line(obj[k], MAX_REASONING_CHARS) for k in REASONING_KEYS if k in obj}
    return ChunkAnswer(
        phase=phase,
        cameras=cameras,
        summary=_one_line(obj["summary"], MAX_SUMMARY_CHARS),
        reasoning=reasoning,
        image_phases=image_phases,
    )


def _phase(value: Any, workflow: Workflow, where: str) -> str:
    """A workflow phase name from an answer's text (case and spacing forgiven)."""
    if not isinstance(value, str):
        raise AnswerError(f"{where} must be a string, got {value!r}")
    phases = {p.lower(): p for p in workflow.distinct_phases}
    phase = phases.get(value.strip().lower().replace(" ", "_"))
    if phase is None:
        raise AnswerError(
            f"{where} {value!r} is not in workflow {workflow.task!r} "
            f"(valid: {', '.join(workflow.distinct_phases)})"
        )
    return phase
