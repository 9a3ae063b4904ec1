import json

import pytest

from selvla.core.errors import CheckpointError
from selvla.core.versioned import read_versioned_json


def test_reads_the_expected_version(tmp_path):
    path = tmp_path / "meta.json"
    path.write_text(json.dumps({"format_version": 3, "x": 1}))
    assert read_versioned_json(path, 3)["x"] == 1


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "is missing; train it"),
        ("{not json", "is not valid JSON"),
        (json.dumps({"format_version": 2}), "format version 2, this SelVLA reads version 3"),
        (json.dumps([1, 2]), "format version None"),
    ],
)
def test_names_the_file_and_the_problem(tmp_path, content, message):
    path = tmp_path / "meta.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(CheckpointError, match=message) as info:
        read_versioned_json(path, 3, "train it")
    assert str(path) in str(info.value)
