"""`selvla data info PATH` and `selvla data view PATH --episode N --out FILE.mp4`."""

import argparse

from selvla.core import strict_json
from selvla.data.reader import DatasetReader
from selvla.data.summary import format_summary, summary
from selvla.data.viewer import render_episode


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="selvla data", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    info = commands.add_parser("info", help="episodes, frames, views, label sources, tasks")
    info.add_argument("path")
    info.add_argument("--json", action="store_true", help="print JSON instead of a table")
    view = commands.add_parser("view", help="render an episode with phase and label strips")
    view.add_argument("path")
    view.add_argument("--episode", type=int, default=0)
    view.add_argument("--out", required=True, help="output .mp4")
    view.add_argument("--tile", type=int, default=128, help="pixel size of each camera tile")
    args = parser.parse_args(argv)

    if args.command == "info":
        description = summary(DatasetReader(args.path, cache_dir=None))
        if args.json:
            print(strict_json.dumps(description, indent=2))
        else:
            print(format_summary(description))
    else:
        out = render_episode(DatasetReader(args.path), args.episode, args.out, tile=args.tile)
        print(f"wrote {out}")
    return 0
