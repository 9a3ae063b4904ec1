"""`selvla label`: run a VLM labeler over a dataset; compare label sources; add label noise.

    selvla label run DATASET --backend openai --base-url http://localhost:8000/v1 \
        --model Qwen/Qwen3-VL-30B-A3B-Instruct --out vlm
    selvla label run DATASET --backend oracle --out oracle_chunked
    selvla label compare DATASET --ref oracle --hyp vlm
    selvla label perturb DATASET --source oracle --flip 0.1 --shift 0.5 --out noisy
    selvla label prompt DATASET --episode 0 --chunk 2

Thin: parse, build, call `selvla.labeling.commands`.
"""

import argparse
import sys
from pathlib import Path
from typing import Any

from selvla.core import strict_json
from selvla.core.constants import VIEWS
from selvla.core.errors import check_name


def _views(text: str) -> tuple[str, ...]:
    return tuple(check_name("view", v.strip(), VIEWS) for v in text.split(",") if v.strip())


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="selvla label", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="label camera importance chunk by chunk with a VLM")
    run.add_argument("dataset", type=Path)
    run.add_argument("--backend", default="openai", choices=("openai", "transformers", "oracle"))
    run.add_argument("--model", default="Qwen/Qwen3-VL-30B-A3B-Instruct")
    run.add_argument("--base-url", default="http://localhost:8000/v1")
    run.add_argument("--api-key", default=None, help="default: $OPENAI_API_KEY, else 'EMPTY'")
    run.add_argument("--timeout", type=float, default=120.0, help="seconds per HTTP request")
    run.add_argument("--retries", type=int, default=4, help="retries of a failed HTTP request")
    run.add_argument("--backoff", type=float, default=1.0, help="first back-off in seconds")
    run.add_argument("--concurrency", type=int, default=8, help="requests in flight (openai)")
    run.add_argument("--max-tokens", type=int, default=1024)
    run.add_argument(
        "--response-format", default="json_schema", choices=("json_schema", "json_object", "none")
    )
    run.add_argument(
        "--workflow", action="append", help="workflow YAML (repeat per task); default: shipped"
    )
    run.add_argument("--prompts", type=Path, help="folder with system.txt and user.txt")
    run.add_argument("--out", default="vlm", help="label source to write (default: vlm)")
    run.add_argument("--overwrite", action="store_true")
    run.add_argument("--chunk", type=int, default=30, help="T, frames per chunk")
    run.add_argument("--samples", type=int, default=10, help="K, frames sampled per chunk")
    run.add_argument("--stride", type=int, default=None, help="frames between chunk starts")
    run.add_argument("--views", type=_views, default=("wrist", "external"))
    run.add_argument("--image-height", type=int, default=None, help="resize the tiled images")
    run.add_argument(
        "--per-image-phases",
        action="store_true",
        help="also ask the phase of each of the K images (finer labels, same requests)",
    )
    run.add_argument("--invalid-retries", type=int, default=2)
    run.add_argument(
        "--max-failed", type=float, default=0.0, help="fraction of failed chunks tolerated"
    )

    compare = sub.add_parser("compare", help="per-camera P/R/F1, accuracy, boundary error")
    compare.add_argument("dataset", type=Path)
    compare.add_argument("--ref", default="oracle")
    compare.add_argument("--hyp", default="vlm")
    compare.add_argument("--json", type=Path, help="also write the result here")

    perturb = sub.add_parser("perturb", help="write a noisy copy of a label source")
    perturb.add_argument("dataset", type=Path)
    perturb.add_argument("--source", default="oracle")
    perturb.add_argument("--flip", type=float, default=0.0, help="bit flip probability")
    perturb.add_argument("--shift", type=float, default=0.0, help="max boundary shift, seconds")
    perturb.add_argument("--out", default="noisy")
    perturb.add_argument("--seed", type=int, default=0)
    perturb.add_argument("--overwrite", action="store_true")

    prompt = sub.add_parser("prompt", help="print the prompt of one chunk (no history)")
    prompt.add_argument("dataset", type=Path)
    prompt.add_argument("--episode", type=int, default=0)
    prompt.add_argument("--chunk-index", type=int, default=0)
    prompt.add_argument("--workflow", action="append")
    prompt.add_argument("--prompts", type=Path)
    prompt.add_argument("--save-images", type=Path, help="write the chunk's JPEGs here")
    return parser


def _backend(args: argparse.Namespace) -> Any:
    from selvla.labeling import commands

    if args.backend == "openai":
        from selvla.labeling.openai_backend import OpenAIBackend, OpenAIConfig

        return OpenAIBackend(
            OpenAIConfig(
                base_url=args.base_url,
                model=args.model,
                api_key=args.api_key,
                timeout_s=args.timeout,
                max_retries=args.retries,
                backoff_s=args.backoff,
                concurrency=args.concurrency,
                max_tokens=args.max_tokens,
                response_format=args.response_format,
            )
        )
    if args.backend == "transformers":
        from selvla.labeling.transformers_backend import TransformersBackend, TransformersConfig

        return TransformersBackend(TransformersConfig(model=args.model))
    reader = commands.open_reader(args.dataset)
    return commands.make_oracle(reader, commands.resolve_workflows(reader, args.workflow))


def _print(result: dict[str, Any]) -> None:
    print(strict_json.dumps(result, indent=2))


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    from selvla.labeling import commands
    from selvla.labeling.chunking import ChunkConfig
    from selvla.labeling.pipeline import LabelConfig

    if args.command == "run":
        config = LabelConfig(
            chunking=ChunkConfig(
                frames_per_chunk=args.chunk,
                samples_per_chunk=args.samples,
                stride=args.stride,
                views=args.views,
                image_height=args.image_height,
            ),
            invalid_retries=args.invalid_retries,
            max_failed_fraction=args.max_failed,
            template_dir=args.prompts,
            per_image_phases=args.per_image_phases,
        )
        report = commands.label_dataset(
            args.dataset, _backend(args), config, args.workflow, args.out, args.overwrite
        )
        report.pop("failures")
        _print(report)
    elif args.command == "compare":
        result = commands.compare_sources(args.dataset, args.ref, args.hyp)
        if args.json:
            from selvla.core import atomic

            atomic.write_json(args.json, result)
        _print(result)
    elif args.command == "perturb":
        record = commands.perturb_source(
            args.dataset, args.source, args.out, args.flip, args.shift, args.seed, args.overwrite
        )
        _print(record)
    else:
        system, user = commands.chunk_prompt(
            args.dataset,
            args.episode,
            args.chunk_index,
            args.workflow,
            args.prompts,
            args.save_images,
        )
        sys.stdout.write(f"--- system ---\n{system}\n--- user ---\n{user}\n")
    return 0
