"""Every JSON the project writes parses with a strict parser: undefined numbers are null."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from selvla.core import atomic, strict_json
from selvla.core.bench import format_table
from selvla.eval.report import weight_agreement
from selvla.labeling.metrics import compare_labels

RESULTS = Path(__file__).resolve().parents[2] / "results"


def strict_loads(text: str) -> object:
    """The reference strict parser, written here rather than borrowed from the code under test."""

    def refuse(word: str) -> float:
        raise AssertionError(f"not JSON: {word}")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_floats_become_null_and_numpy_becomes_plain():
    value = {
        "nan": float("nan"),
        "inf": -math.inf,
        "np": np.float32(np.nan),
        "row": np.array([1.0, np.inf]),
        "n": np.int64(3),
        "t": (0.5, None),
    }
    assert strict_loads(strict_json.dumps(value)) == {
        "nan": None,
        "inf": None,
        "np": None,
        "row": [1.0, None],
        "n": 3,
        "t": [0.5, None],
    }


def test_what_json_cannot_hold_is_an_error_not_text():
    with pytest.raises(TypeError):
        strict_json.dumps({"path": Path("x")})


def test_loads_refuses_nan_words():
    with pytest.raises(ValueError, match="NaN"):
        strict_json.loads('{"a": NaN}')
    assert strict_json.loads('{"a": null}') == {"a": None}


def test_atomic_write_json_is_strict(tmp_path):
    atomic.write_json(tmp_path / "r.json", {"precision": float("nan"), "ok": 1.0})
    assert strict_loads((tmp_path / "r.json").read_text()) == {"precision": None, "ok": 1.0}


def test_undefined_label_metrics_are_null():
    # The tactile column is never active in either source: its precision, recall and F1 are
    # undefined, and no boundary was matched.
    labels = {0: np.zeros((5, 2), np.float32)}
    report = compare_labels(labels, labels, ("thermal", "tactile"), fps=15)
    assert report["cameras"]["tactile"]["precision"] is None
    assert report["boundary_error_s"]["mean"] is None
    assert strict_loads(strict_json.dumps(report))["cameras"]["tactile"]["f1"] is None


def test_router_agreement_without_active_oracle_is_null():
    agreement = weight_agreement(np.full((4, 3), 1 / 3), np.zeros((4, 3)))
    assert agreement["top1_in_oracle"] is None
    assert "—" in format_table(["top1"], [[agreement["top1_in_oracle"]]])


@pytest.mark.parametrize("path", sorted(RESULTS.glob("*.json")), ids=lambda p: p.name)
def test_committed_results_are_strict_json(path):
    strict_loads(path.read_text())
