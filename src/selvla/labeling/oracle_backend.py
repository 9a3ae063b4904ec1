"""The `oracle` backend: answers from the simulator's annotated phases (the paper's human labels).

It answers like a perfect VLM would, through the same schema, parser, decoder and writer, so a run
with it measures what the chunked pipeline itself costs in label quality (chunk resolution) and
time. A chunk's phase is the one most of its frames carry; asked per image, it gives each sampled
frame's phase. It needs no images.
"""

import json
from collections import Counter
from collections.abc import Callable

import numpy as np

from selvla.core.constants import PHASES
from selvla.labeling.backend import BackendError, ChunkRequest
from selvla.labeling.workflow import Workflow


class OracleBackend:
    """`LabelBackend` reading per-frame phase indices (into core PHASES) of each episode.

    Args:
        phases_of: episode index → int64[T] phase indices.
        workflows: task name → workflow, for the cameras of the answered phase.
    """

    name = "oracle"
    model = "oracle"
    needs_images = False
    max_concurrency = 1  # answers take microseconds; threads would only add overhead

    def __init__(
        self, phases_of: Callable[[int], np.ndarray], workflows: dict[str, Workflow]
    ) -> None:
        self.phases_of = phases_of
        self.workflows = workflows

    def preflight(self) -> None:
        return None

    def complete(self, request: ChunkRequest) -> str:
        chunk = request.chunk
        workflow = self.workflows[request.task]
        span = np.asarray(self.phases_of(chunk.episode_index))[chunk.start : chunk.end]
        phase = PHASES[Counter(span.tolist()).most_common(1)[0][0]]
        if phase not in workflow.distinct_phases:
            raise BackendError(
                f"episode {chunk.episode_index} frames {chunk.start}-{chunk.end}: annotated phase "
                f"{phase!r} is not in workflow {workflow.task!r} "
                f"(valid: {', '.join(workflow.distinct_phases)})",
                retryable=False,
            )
        active = workflow.cameras_of_phase(phase)
        per_image: dict[str, list[str]] = {}
        if "image_phases" in request.schema.get("properties", {}):
            # Asked per image: the annotated phase of each sampled frame.
            annotated = np.asarray(self.phases_of(chunk.episode_index))
            per_image["image_phases"] = [PHASES[int(annotated[f])] for f in chunk.frames]
        return json.dumps(
            {
                **per_image,
                "movement": "from annotation",
                "gripper": "from annotation",
                "visual_cues": "from annotation",
                "sequence_check": "from annotation",
                "phase": phase,
                "cameras": {view: view in active for view in workflow.views},
                "summary": f"annotated phase {phase}",
            }
        )
