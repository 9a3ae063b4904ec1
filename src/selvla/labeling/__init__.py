"""VLM auto-labeling of camera importance (paper III-C): chunk, prompt, ask, check, decode, write.

Reads datasets through `selvla.data` only; knows nothing of MuJoCo or of the policy model.
"""

from selvla.labeling.backend import LabelBackend
from selvla.labeling.chunking import ChunkConfig, chunk_bounds, frame_to_chunk, sample_indices
from selvla.labeling.decoding import decode_phases
from selvla.labeling.metrics import compare_labels
from selvla.labeling.perturb import perturb_labels
from selvla.labeling.schema import AnswerError, ChunkAnswer, answer_schema, parse_answer
from selvla.labeling.workflow import PhaseStep, Workflow, builtin_workflow, load_workflow

__all__ = [
    "AnswerError",
    "ChunkAnswer",
    "ChunkConfig",
    "LabelBackend",
    "PhaseStep",
    "Workflow",
    "answer_schema",
    "builtin_workflow",
    "chunk_bounds",
    "compare_labels",
    "decode_phases",
    "frame_to_chunk",
    "load_workflow",
    "parse_answer",
    "perturb_labels",
    "sample_indices",
]
