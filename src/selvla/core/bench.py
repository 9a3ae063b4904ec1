"""`selvla bench NAME`: run `benchmarks/bench_NAME.py` and the shared table/result helpers.

A benchmark prints a table and writes `results/NAME.json` (or names of its own) with the command,
the commit and the machine that produced it. Targets live in the benchmark, never in tests.
"""

import argparse
import importlib.util
import os
import platform
import re
import subprocess
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from selvla.core import atomic
from selvla.core.errors import SelvlaError, check_name


def project_root() -> Path:
    """The checkout holding `benchmarks/` and `results/`: the source tree, else the cwd."""
    source_tree = Path(__file__).resolve().parents[3]
    return source_tree if (source_tree / "benchmarks").is_dir() else Path.cwd()


def available() -> list[str]:
    folder = project_root() / "benchmarks"
    return sorted(p.stem.removeprefix("bench_") for p in folder.glob("bench_*.py"))


def provenance() -> dict[str, Any]:
    """Who made a result: the command, the commit, the machine and the time."""
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=project_root(),
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            # Benchmarks rewrite their own results/: only other changes make a run "dirty".
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":!results"],
            cwd=project_root(),
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        commit += "-dirty" if dirty else ""
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    return {
        "command": "selvla " + " ".join(sys.argv[1:]) if sys.argv else "",
        "commit": commit,
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores, {platform.system()}",
        "processor": platform.processor() or "unknown",
        "python": platform.python_version(),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def write_results(name: str, payload: dict[str, Any]) -> Path:
    """Write `results/<name>.json` atomically with provenance under the key "_meta"."""
    path = project_root() / "results" / f"{name}.json"
    atomic.write_json(path, {**payload, "_meta": provenance()})
    return path


def results_stem_error(stem: str) -> str | None:
    """Why `stem` cannot name a `results/<stem>.json` file (a path, an empty name), or None."""
    if re.fullmatch(r"[A-Za-z0-9_-]+", stem):
        return None
    return f"--results {stem!r}: expected a file stem of letters, digits, _, -"


def parse_named_paths(items: Sequence[str], flag: str) -> dict[str, Path]:
    """{NAME: Path(DIR)} of a benchmark's repeatable `NAME=DIR` options; ValueError naming
    `flag` and the malformed item."""
    out = {}
    for item in items:
        name, sep, folder = item.partition("=")
        if not sep or not name or not folder:
            raise ValueError(f"{flag} {item!r}: expected NAME=DIR")
        out[name] = Path(folder)
    return out


def format_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A plain-text table; floats printed with 3 significant digits, None (undefined) as —."""

    def cell(value: Any) -> str:
        if value is None:
            return "—"
        return f"{value:.3g}" if isinstance(value, float) else str(value)

    cells = [list(map(str, header))] + [[cell(v) for v in row] for row in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table of already formatted cells."""
    lines = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="selvla bench", description=__doc__)
    parser.add_argument("name", help=f"one of: {', '.join(available()) or '(none found)'}")
    # Only the name is ours: everything after it, --help included, belongs to the benchmark.
    args = parser.parse_args(argv[:1])
    rest = argv[1:]
    name = check_name("benchmark", args.name, available())
    path = project_root() / "benchmarks" / f"bench_{name}.py"
    spec = importlib.util.spec_from_file_location(f"bench_{name}", path)
    if spec is None or spec.loader is None:
        raise SelvlaError(f"cannot load benchmark {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return int(module.main(rest) or 0)
