"""Errors a user can fix. The CLI prints them as one line, without a traceback."""

import difflib
from collections.abc import Iterable


class SelvlaError(Exception):
    """Base of every error SelVLA raises on purpose."""


class InvalidValueError(SelvlaError, ValueError):
    """A value at a boundary (CLI, config, env action, model input) is out of its domain."""


class UnknownNameError(InvalidValueError, KeyError):
    """A name (task, view, preset, label source, ...) is not one of the valid names."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class DatasetError(SelvlaError):
    """A dataset on disk is missing, truncated or inconsistent; the message names the file."""


class CheckpointError(SelvlaError):
    """A checkpoint is missing, from another format version, or does not match its config."""


def closest_name(name: str, valid: Iterable[str]) -> str | None:
    """The valid name closest to `name`, or None when nothing is close."""
    matches = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.5)
    return matches[0] if matches else None


def check_name(kind: str, name: str, valid: Iterable[str]) -> str:
    """Return `name` if it is valid; otherwise raise naming the closest valid one and all of them.

    >>> check_name("task", "batery_sorting", ["battery_sorting", "wire_selection"])
    Traceback (most recent call last):
    ...
    selvla.core.errors.UnknownNameError: unknown task 'batery_sorting'; did you mean \
'battery_sorting'? valid: battery_sorting, wire_selection
    """
    valid = list(valid)
    if name in valid:
        return name
    hint = closest_name(name, valid)
    did_you_mean = f"; did you mean {hint!r}?" if hint else ";"
    raise UnknownNameError(f"unknown {kind} {name!r}{did_you_mean} valid: {', '.join(valid)}")
