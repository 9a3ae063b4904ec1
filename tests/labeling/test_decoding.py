import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from selvla.labeling.decoding import answer_scores, decode_phases, monotone_viterbi


def _is_monotone(steps, start_first=True):
    return (not start_first or steps[0] == 0) and set(np.diff(steps)) <= {0, 1}


def test_clean_answers_pass_through(toy_workflow):
    phases = ["approaching", "approaching", "grasping", "transporting", "releasing", "approaching"]
    decoded = decode_phases(phases, toy_workflow)
    assert decoded.steps.tolist() == [0, 0, 1, 2, 3, 4]  # the second approaching is step 4
    assert decoded.disagreements == decoded.filled == 0


def test_a_reversal_is_overruled_and_counted(toy_workflow):
    phases = ["approaching", "grasping", "approaching", "grasping", "transporting"]
    decoded = decode_phases(phases, toy_workflow)
    assert decoded.steps.tolist() in ([0, 1, 1, 1, 2], [0, 0, 0, 1, 2])
    assert decoded.disagreements == 1


def test_a_skip_is_repaired_not_kept(toy_workflow):
    phases = ["approaching", "approaching", "transporting", "transporting", "releasing"]
    decoded = decode_phases(phases, toy_workflow)
    assert _is_monotone(decoded.steps)
    assert decoded.steps.tolist() in ([0, 1, 2, 2, 3], [0, 0, 1, 2, 3])
    assert decoded.disagreements == 1


def test_failed_chunks_are_filled_from_neighbours(toy_workflow):
    phases = ["approaching", None, None, "transporting", None]
    decoded = decode_phases(phases, toy_workflow)
    assert decoded.steps.tolist()[0] == 0 and decoded.steps.tolist()[3] == 2
    assert _is_monotone(decoded.steps) and decoded.filled == 3 and decoded.disagreements == 0


def test_start_first_forces_the_first_phase(toy_workflow):
    phases = ["grasping", "grasping"]
    assert decode_phases(phases, toy_workflow).steps.tolist() == [0, 1]
    assert decode_phases(phases, toy_workflow, start_first=False).steps.tolist() == [1, 1]


def test_random_evidence_always_decodes_monotone():
    rng = np.random.default_rng(0)
    for _ in range(200):
        scores = rng.normal(size=(rng.integers(1, 30), rng.integers(1, 8)))
        steps = monotone_viterbi(scores)
        assert _is_monotone(steps)
        # Optimal: no monotone path scores higher (checked against a brute-force DP).
        n, s = scores.shape
        best = np.full(s, -np.inf)
        best[0] = scores[0, 0]
        for c in range(1, n):
            best = np.maximum(best, np.concatenate([[-np.inf], best[:-1]])) + scores[c]
        assert np.isclose(scores[np.arange(n), steps].sum(), best.max())


def test_bad_input(toy_workflow):
    with pytest.raises(InvalidValueError, match="not in workflow"):
        answer_scores(["rotating"], toy_workflow)
    with pytest.raises(InvalidValueError, match="scores must be"):
        monotone_viterbi(np.zeros(3))
    assert monotone_viterbi(np.zeros((0, 3))).tolist() == []
