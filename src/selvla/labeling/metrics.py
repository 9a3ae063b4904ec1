"""Label quality: how a hypothesis label source compares with a reference, frame by frame.

Per-camera precision, recall and F1; frame accuracy (all cameras right); boundary error in seconds
(each reference on/off switch of a camera against the nearest switch of the same camera and
direction in the hypothesis); order violations (hypothesis segments that cannot be placed in order
along the reference's segment sequence, i.e. going back or jumping ahead and returning). It works
on arrays: it knows neither datasets nor backends.
"""

from typing import Any

import numpy as np

from selvla.core.constants import FPS, ROUTED_VIEWS
from selvla.core.errors import InvalidValueError


def _switches(bits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames where a binary series turns on and where it turns off."""
    change = np.diff(bits.astype(np.int8))
    return np.flatnonzero(change == 1) + 1, np.flatnonzero(change == -1) + 1


def _segments(labels: np.ndarray) -> list[tuple[int, ...]]:
    """The run-length sequence of label vectors: float[T, V] → [vector of each run]."""
    if len(labels) == 0:
        return []
    keep = np.ones(len(labels), bool)
    keep[1:] = np.any(labels[1:] != labels[:-1], axis=1)
    return [tuple(int(v) for v in row) for row in labels[keep]]


def order_violations(ref: np.ndarray, hyp: np.ndarray) -> int:
    """Hypothesis segments that cannot be matched in order along the reference's segments."""
    reference = _segments(ref)
    position, violations = 0, 0
    for segment in _segments(hyp):
        try:
            position = reference.index(segment, position)
        except ValueError:
            violations += 1
    return violations


def compare_labels(
    ref: dict[int, np.ndarray],
    hyp: dict[int, np.ndarray],
    views: tuple[str, ...] = ROUTED_VIEWS,
    fps: float = FPS,
) -> dict[str, Any]:
    """Compare two label sources over the episodes of `ref`.

    Args:
        ref, hyp: episode index → float32[T, V] labels in {0, 1} (thresholded at 0.5).
        views: names of the V columns.
        fps: frame rate, for boundary errors in seconds.
    Returns:
        a JSON-able dict: "cameras" {view: precision, recall, f1, support}, "frame_accuracy",
        "boundary_error_s" {mean, median, max, matched, missed}, "order_violations", "frames",
        "episodes". A metric with nothing to measure (precision of a view never predicted
        active, errors of no matched boundary) is None, written as JSON null.
    """
    missing = sorted(set(ref) - set(hyp))
    if missing:
        raise InvalidValueError(f"hypothesis lacks episodes {missing[:10]} of the reference")
    counts = np.zeros((len(views), 3), np.int64)  # tp, fp, fn
    frames = correct = violations = missed = 0
    errors: list[float] = []
    for episode, ref_labels in sorted(ref.items()):
        r = np.asarray(ref_labels) > 0.5
        h = np.asarray(hyp[episode]) > 0.5
        if r.shape != h.shape or r.ndim != 2 or r.shape[1] != len(views):
            raise InvalidValueError(
                f"episode {episode}: reference {list(r.shape)} and hypothesis {list(h.shape)} "
                f"must both be [T, {len(views)}]"
            )
        counts[:, 0] += (r & h).sum(0)
        counts[:, 1] += (~r & h).sum(0)
        counts[:, 2] += (r & ~h).sum(0)
        frames += len(r)
        correct += int(np.all(r == h, axis=1).sum())
        violations += order_violations(r, h)
        for v in range(len(views)):
            for ref_switch, hyp_switch in zip(_switches(r[:, v]), _switches(h[:, v]), strict=True):
                for t in ref_switch:
                    if len(hyp_switch) == 0:
                        missed += 1
                    else:
                        errors.append(float(np.abs(hyp_switch - t).min()) / fps)
    cameras = {}
    for v, view in enumerate(views):
        tp, fp, fn = (int(x) for x in counts[v])
        precision = tp / (tp + fp) if tp + fp else None
        recall = tp / (tp + fn) if tp + fn else None
        f1 = 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else None
        cameras[view] = {"precision": precision, "recall": recall, "f1": f1, "support": tp + fn}
    error = np.asarray(errors)
    return {
        "episodes": len(ref),
        "frames": frames,
        "frame_accuracy": correct / frames if frames else None,
        "cameras": cameras,
        "boundary_error_s": {
            "mean": float(error.mean()) if errors else None,
            "median": float(np.median(error)) if errors else None,
            "max": float(error.max()) if errors else None,
            "matched": len(errors),
            "missed": missed,
        },
        "order_violations": violations,
    }
