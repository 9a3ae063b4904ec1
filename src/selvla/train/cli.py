"""`selvla train`: parse, resolve the config (`run_folder.resolve_config`), call `train`."""

import argparse
import json
from pathlib import Path

from selvla.train.config import LABEL_PRESETS, TRAIN_PRESETS
from selvla.train.run_folder import resolve_config
from selvla.train.trainer import train


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla train", description="Train a policy preset.")
    p.add_argument("--preset", help=f"one of: {', '.join(TRAIN_PRESETS)}")
    p.add_argument("--data", required=True, help="LeRobot dataset folder (selvla collect)")
    p.add_argument("--out", required=True, help="run folder, e.g. runs/router_wrist_prompt")
    p.add_argument("--labels", help=f"label preset: {', '.join(LABEL_PRESETS)}")
    p.add_argument("--size", help="model size preset (tiny, cpu, ...)")
    p.add_argument("--steps", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--warmup-steps", type=int)
    p.add_argument("--ema-decay", type=float, help="0 disables EMA")
    p.add_argument("--checkpoint-every", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--num-workers", type=int)
    p.add_argument("--init-from", help="run folder of a trained base policy (stage two)")
    p.add_argument(
        "--lora", action="store_true", help="LoRA fine-tune (needs --init-from or --init-from-pi0)"
    )
    p.add_argument("--lora-rank", type=int)
    p.add_argument(
        "--init-from-pi0",
        help="a LeRobot pi0 model.safetensors: train the routed pi0 from it (--size pi0)",
    )
    p.add_argument("--tokenizer", help="local tokenizer folder of that pi0 (PaliGemma's)")
    p.add_argument(
        "--policy-overrides",
        type=json.loads,
        help='JSON, merged into the preset\'s, e.g. \'{"router_activation": "sigmoid"}\'',
    )
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    overrides = {
        key: getattr(args, key)
        for key in (
            "labels",
            "size",
            "steps",
            "batch_size",
            "lr",
            "warmup_steps",
            "ema_decay",
            "checkpoint_every",
            "seed",
            "num_workers",
            "init_from",
            "lora_rank",
            "init_from_pi0",
            "tokenizer",
            "policy_overrides",
        )
        if getattr(args, key) is not None
    }
    if args.lora:
        overrides["lora"] = True
    config = resolve_config(args.preset, overrides, Path(args.out), resume=args.resume)
    result = train(config, args.data, args.out, resume=args.resume, progress=not args.no_progress)
    shown = ", ".join(f"{k}={v:.4g}" for k, v in result.metrics.items())
    total = "" if result.total_seconds is None else f", {result.total_seconds:.0f} s in all"
    print(
        f"trained {result.steps} steps in {result.seconds:.0f} s{total} → {result.run_dir}  "
        f"({shown})"
    )
    return 0
