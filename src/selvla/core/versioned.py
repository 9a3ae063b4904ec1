"""Versioned JSON metadata: checkpoints and run folders record the format they were written in.

A reader refuses another version outright instead of loading it into different behaviour, so a
format change never has to live on as a compatibility comment.
"""

import json
from pathlib import Path
from typing import Any

from selvla.core.errors import CheckpointError

VERSION_KEY = "format_version"


def read_json(path: Path, hint: str = "") -> Any:
    """The JSON in `path`; a `CheckpointError` naming the file when it is missing or not JSON,
    with `hint` saying what to do then (e.g. "train it with `selvla train`")."""
    advice = f"; {hint}" if hint else ""
    if not path.is_file():
        raise CheckpointError(f"{path} is missing{advice}")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise CheckpointError(f"{path} is not valid JSON ({error}){advice}") from error


def read_versioned_json(path: Path, version: int, hint: str = "") -> dict[str, Any]:
    """The JSON object in `path`, whose `format_version` must equal `version`.

    Raises `CheckpointError` naming the file when it is missing, not JSON, or of another
    version; `hint` says what to do then (e.g. "train it with `selvla train`").
    """
    meta = read_json(path, hint)
    if not isinstance(meta, dict) or meta.get(VERSION_KEY) != version:
        found = meta.get(VERSION_KEY) if isinstance(meta, dict) else None
        raise CheckpointError(
            f"{path}: format version {found!r}, this SelVLA reads version {version}; retrain or "
            "use the SelVLA release that wrote it"
        )
    return meta
