"""JSON that every strict parser reads: an undefined metric is `null`, never `NaN`.

Python's `json` writes float NaN and infinity as the bare words `NaN` and `Infinity`, which are not
JSON: `jq`, browsers and `json.loads(text, parse_constant=...)` with a raising hook reject the
whole file. Every JSON the project writes (result files, run records, logs, command output) goes
through `dumps`, which writes a non-finite float as `null`, turns NumPy scalars and arrays into
plain numbers and lists, and refuses anything else that is not JSON.
"""

import json
import math
from typing import Any

import numpy as np


def finite(obj: Any) -> Any:
    """`obj` with every non-finite float replaced by None, NumPy values made plain Python.

    Dicts, lists and tuples are walked; tuples become lists, as `json` writes them anyway.
    """
    if isinstance(obj, dict):
        return {key: finite(value) for key, value in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(value) for value in obj]
    if isinstance(obj, np.ndarray):
        return finite(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps(obj: Any, **kwargs: Any) -> str:
    """`json.dumps` of `finite(obj)`, strict: a value JSON cannot hold raises ValueError or
    TypeError instead of writing text a strict parser rejects. Keyword arguments go to
    `json.dumps` (indent, sort_keys, ensure_ascii)."""
    return json.dumps(finite(obj), allow_nan=False, **kwargs)


def _refuse(constant: str) -> float:
    raise ValueError(f"not JSON: {constant} (write null for an undefined number)")


def loads(text: str) -> Any:
    """Parse strictly: `NaN`, `Infinity` and `-Infinity` raise ValueError naming the word."""
    return json.loads(text, parse_constant=_refuse)
