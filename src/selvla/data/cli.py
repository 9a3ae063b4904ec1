"""`selvla data info PATH`, `selvla data view PATH --episode N --out FILE.mp4` and
`selvla data merge SOURCE... --out PATH`."""

import argparse

from selvla.core import strict_json
from selvla.data.layout import CODECS
from selvla.data.merge import matching_config, merge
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
    joined = commands.add_parser(
        "merge", help="write every episode of several datasets, in order, into a new one"
    )
    joined.add_argument("sources", nargs="+", help="finished datasets with the same views")
    joined.add_argument("--out", required=True, help="the new dataset's folder")
    joined.add_argument(
        "--codec",
        default="h264-lossless",
        help=f"one of {', '.join(CODECS)} (lossless keeps the frames exact)",
    )
    joined.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = parser.parse_args(argv)

    if args.command == "merge":
        config = matching_config(DatasetReader(args.sources[0], cache_dir=None), args.codec)
        episodes = merge(args.out, args.sources, config, progress=not args.no_progress)
        print(f"{args.out}: {episodes} episodes from {len(args.sources)} datasets")
    elif args.command == "info":
        description = summary(DatasetReader(args.path, cache_dir=None))
        if args.json:
            print(strict_json.dumps(description, indent=2))
        else:
            print(format_summary(description))
    else:
        out = render_episode(DatasetReader(args.path), args.episode, args.out, tile=args.tile)
        print(f"wrote {out}")
    return 0
