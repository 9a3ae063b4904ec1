"""The JSONL cache of every chunk's request and response, which makes a labeling run resumable.

One line per finished attempt, appended and flushed to disk before the next is sent, keyed by
(episode, chunk, prompt hash, model). A rerun reads the file and skips chunks already answered
validly; a crash loses at most the chunks in flight, and a half-written last line is ignored.
It knows records, not backends or datasets.
"""

import json
import os
import threading
import warnings
from pathlib import Path
from typing import Any

from selvla.core import strict_json

CacheKey = tuple[int, int, str, str]
"""(episode_index, chunk_index, prompt hash, model)."""


def record_key(record: dict[str, Any]) -> CacheKey:
    return (
        int(record["episode_index"]),
        int(record["chunk_index"]),
        str(record["prompt_hash"]),
        str(record["model"]),
    )


class ChunkCache:
    """Append-only JSONL of chunk records; thread-safe.

    A record holds at least: episode_index, chunk_index, prompt_hash, model, and either
    "answer" (the validated answer, a dict) or "error" (why there is none).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self._answered: dict[CacheKey, dict[str, Any]] = {}
        self.skipped_lines = 0
        if self.path.exists():
            self._load()
            self._end_last_line()

    def _end_last_line(self) -> None:
        """Terminate a half-written last line, so the next record starts on its own line."""
        with open(self.path, "rb+") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() == 0:
                return
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                f.write(b"\n")

    def _load(self) -> None:
        with open(self.path, encoding="utf-8") as f:
            for number, line in enumerate(f, 1):
                if not line.strip():
                    continue
                try:
                    record = json.loads(line)
                    key = record_key(record)
                except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                    # A crash mid-write leaves at most one broken line; skip, never guess.
                    self.skipped_lines += 1
                    warnings.warn(
                        f"{self.path}:{number}: unreadable cache line skipped", stacklevel=2
                    )
                    continue
                if record.get("answer") is not None:
                    self._answered[key] = record

    def __len__(self) -> int:
        return len(self._answered)

    def get(self, key: CacheKey) -> dict[str, Any] | None:
        """The record of a validly answered chunk, or None (never answered, or failed)."""
        with self._lock:
            return self._answered.get(key)

    def append(self, record: dict[str, Any]) -> None:
        """Write one record durably (flush + fsync) before returning."""
        key = record_key(record)
        line = strict_json.dumps(record, ensure_ascii=False) + "\n"
        with self._lock:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "a", encoding="utf-8") as f:
                f.write(line)
                f.flush()
                os.fsync(f.fileno())
            if record.get("answer") is not None:
                self._answered[key] = record
