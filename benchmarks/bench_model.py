"""`selvla bench model`: latency, training-step time and FLOPs of every policy preset.

Measured in one run on this machine, at the default "cpu" size:
  - median ms of one `predict_action_chunk` (batch 1, 10 flow steps), split into encoders,
    router + gating/fusion, backbone (prefix) and action expert;
  - median ms of one training step (batch 64: forward, backward, AdamW);
  - backbone tokens;
  - the same chunk with the router steered to keep one routed view and `skip_threshold` on,
    so two of the three routed views are really not encoded.
FLOPs per chunk (FlopCounterMode, meta device) at the "cpu" size, and of the real pi0
architecture (`selvla.model.pi0`: transformers' SigLIP-So400m at 224 px per view, Gemma-2B and
the Gemma-300M expert, horizon 50, 48 prompt tokens) that each preset's fusion maps to: pi0's
own views along the sequence for the sequence presets, the routed pi0 (`RoutedPi0Model`) for the
channel presets (channel_concat: the routed pi0 less its router). Skipped-view prefix FLOPs are
all-view FLOPs minus the encoder calls (images, for pi0) not made (meta tensors carry no weights
to skip on; the tests check at tiny size that skipping removes exactly those encoder FLOPs).
GPU latency at pi0 size is not measured here: this machine has no GPU.
`--pi0-flops-only` recounts just the pi0 FLOPs (and the targets) in the existing
results/model_speed.json, keeping its timings and their provenance: counts need no quiet machine,
timings do. That run's own provenance goes under "_meta_pi0_flops".
`--flow-samples K [K ...]` times only the paper preset's training step at each number of flow
draws per observation (`PolicyConfig.flow_samples`) and writes
results/model_speed_flow_samples.json: what the competence arm `flow_samples_4` costs per step.
`--train-options FIELD=VALUE ...` does the same for any `PolicyConfig` fields (e.g.
`keypoints=32 token_grid=8`), each beside the defaults, into
results/model_speed_train_options.json.
Times are medians of this thread's CPU time (`time.thread_time`, torch on one thread): other
processes on a shared machine do not inflate it. Wall-clock medians are recorded beside them.
Writes results/model_speed.json.
"""

import argparse
import dataclasses
import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import torch

from selvla.core import atomic
from selvla.core.bench import format_table, project_root, provenance, write_results
from selvla.core.constants import ACTION, CAMERA_LABELS
from selvla.core.errors import InvalidValueError
from selvla.model import POLICY_PRESETS, SIZES, Policy, PolicyConfig, policy_config
from selvla.model.pi0 import PI0_SIZES, Pi0Model, Pi0RoutingConfig, RoutedPi0Model
from selvla.model.pi0.flops import count_chunk_flops as count_pi0_chunk_flops
from selvla.model.pi0.flops import meta_observation
from selvla.model.profiling import (
    COMPONENTS,
    ComponentTimer,
    count_chunk_flops,
    meta_batch,
    meta_policy,
    synthetic_batch,
    synthetic_normalizer,
)

ROUTED_KEEP = 1
"""Routed views kept in the skip scenario ("two of the three routed views skipped")."""
PI0_SETTINGS = {
    "pi0_size": "pi0 on transformers (selvla.model.pi0, horizon 50, 48 prompt tokens)",
    "pi0_gpu_latency": "not measured: no GPU on this machine",
}


def observation(batch: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in batch.items() if k not in (ACTION, CAMERA_LABELS)}


def steer_to_one_view(policy: Policy) -> None:
    """Make the router put ~all weight on the thermal view, whatever it sees."""
    assert policy.router is not None
    with torch.no_grad():
        policy.router.mlp[-1].weight.zero_()
        policy.router.mlp[-1].bias.copy_(torch.tensor([-4.0, 4.0, -4.0]))


def time_chunks(
    runs: dict[str, tuple[Policy, dict[str, Any]]], repeats: int, clock: Callable[[], float]
) -> dict[str, dict[str, float]]:
    """Median ms of the whole chunk (by `clock` and wall) and of each component (by `clock`).

    The runs are interleaved call by call, so that load from other processes on a shared
    machine falls on every run alike and ratios between them stay fair.
    """
    totals: dict[str, list[float]] = {label: [] for label in runs}
    walls: dict[str, list[float]] = {label: [] for label in runs}
    parts = {label: {c: [] for c in COMPONENTS} for label in runs}
    timers = {label: ComponentTimer(policy.eval(), clock) for label, (policy, _) in runs.items()}
    for label, (policy, obs) in runs.items():
        for _ in range(3):  # warm-up: allocator, kernels, tokenizer cache
            policy.predict_action_chunk(obs)
        timers[label].__enter__()
    try:
        for _ in range(repeats):
            for label, (policy, obs) in runs.items():
                wall, start = time.perf_counter(), clock()
                policy.predict_action_chunk(obs)
                totals[label].append(clock() - start)
                walls[label].append(time.perf_counter() - wall)
                for component, seconds in timers[label].lap().items():
                    parts[label][component].append(seconds)
    finally:
        for timer in timers.values():
            timer.__exit__()
    out = {}
    for label in runs:
        row = {"chunk_ms": 1e3 * statistics.median(totals[label])}
        row["chunk_wall_ms"] = 1e3 * statistics.median(walls[label])
        row |= {f"{c}_ms": 1e3 * statistics.median(v) for c, v in parts[label].items()}
        out[label] = row
    return out


def time_train_step(
    config: PolicyConfig, batch_size: int, steps: int, clock: Callable[[], float]
) -> dict[str, float]:
    """Median ms (by `clock` and wall) of forward + backward + AdamW step at `batch_size`."""
    torch.manual_seed(0)
    policy = Policy(config, synthetic_normalizer()).train()
    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-4)
    batch = synthetic_batch(config, batch_size, generator=torch.Generator().manual_seed(0))
    times, walls = [], []
    for step in range(steps + 2):
        wall, start = time.perf_counter(), clock()
        loss, _ = policy.compute_loss(batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if step >= 2:  # the first steps allocate optimiser state
            times.append(clock() - start)
            walls.append(time.perf_counter() - wall)
    return {
        "train_step_ms": 1e3 * statistics.median(times),
        "train_step_wall_ms": 1e3 * statistics.median(walls),
    }


def time_train_variants(
    variants: dict[str, dict[str, Any]],
    batch_size: int,
    steps: int,
    clock: Callable[[], float],
    results: str,
) -> int:
    """The paper preset's training step with each variant's `PolicyConfig` overrides (the
    first variant is the baseline of the ratios), measured in one run; writes results/RESULTS."""
    rows = {
        label: time_train_step(
            policy_config("router_wrist_prompt", **overrides), batch_size, steps, clock
        )
        for label, overrides in variants.items()
    }
    base = next(iter(rows.values()))["train_step_ms"]
    for row in rows.values():
        row["ratio"] = row["train_step_ms"] / base
    print(format_table(["variant", "train ms", "wall ms", "ratio"],
                       [[k, r["train_step_ms"], r["train_step_wall_ms"], r["ratio"]]
                        for k, r in rows.items()]))  # fmt: skip
    payload = {
        "settings": {
            "preset": "router_wrist_prompt",
            "size": "cpu",
            "train_batch": batch_size,
            "train_steps": steps,
            "clock": clock.__name__,
        },
        "variants": {label: {"overrides": variants[label], **r} for label, r in rows.items()},
    }
    print(f"wrote {write_results(results, payload)}")
    return 0


def option_variants(options: list[str]) -> dict[str, dict[str, Any]]:
    """`["keypoints=32", "token_grid=8"]` → {"default": {}, "keypoints=32": {"keypoints": 32},
    ...}: each `PolicyConfig` field set to a JSON value, the preset's defaults first."""
    variants: dict[str, dict[str, Any]] = {"default": {}}
    for option in options:
        name, sep, value = option.partition("=")
        if not sep or name not in {f.name for f in dataclasses.fields(PolicyConfig)}:
            raise InvalidValueError(f"--train-options {option!r}: expected FIELD=VALUE, FIELD "
                                    "a PolicyConfig field (e.g. keypoints=32)")  # fmt: skip
        try:
            variants[option] = {name: json.loads(value)}
        except json.JSONDecodeError as error:
            raise InvalidValueError(f"--train-options {option!r}: {value!r} is not JSON") from error
    return variants


def flops(config: PolicyConfig) -> dict[str, float]:
    """GFLOPs per chunk per component on the meta device, with the skipped-view prefix."""
    counted = count_chunk_flops(meta_policy(config), observation(meta_batch(config)))
    out = {f"{k}_gflop": counted[k] / 1e9 for k in (*COMPONENTS, "prefix", "total")}
    if config.has_router:
        per_call = counted["encoders"] / counted["encoder_calls"]
        skipped = len(config.routed_views) - ROUTED_KEEP
        out["prefix_skip2_gflop"] = (counted["prefix"] - skipped * per_call) / 1e9
    return out


def meta_pi0(config: PolicyConfig) -> Pi0Model:
    """The real pi0 that `config`'s fusion maps to, on the meta device: pi0 with every view
    along the sequence, or the routed pi0 (its paper router where `config` has none)."""
    size = PI0_SIZES["pi0"]
    with torch.device("meta"):
        if config.fusion == "sequence":
            return Pi0Model(size).eval()
        routing = Pi0RoutingConfig(
            views=config.views,
            anchor_view=config.anchor_view,
            router=config.router if config.has_router else "wrist_prompt",
            router_activation=config.router_activation,
            router_hidden=SIZES["pi0"].router_hidden,
        )
        return RoutedPi0Model(size, routing).eval()


def pi0_flops(config: PolicyConfig) -> dict[str, float]:
    """GFLOPs per chunk per component of the real pi0 architecture, with the skipped-view prefix."""
    model = meta_pi0(config)
    counted = count_pi0_chunk_flops(model, meta_observation(model.config, len(config.views)))
    if config.fusion == "channel" and not config.has_router:  # channel_concat: weights all 1
        for key in ("router_gating", "prefix", "total"):
            counted[key] -= counted["router"]
    out: dict[str, float] = {
        f"{k}_gflop": counted[k] / 1e9 for k in (*COMPONENTS, "prefix", "total")
    }
    out["prefix_tokens"] = counted["prefix_tokens"]
    if config.has_router:
        per_image = counted["encoders"] / counted["images_encoded"]
        skipped = len(config.routed_views) - ROUTED_KEEP
        out["prefix_skip2_gflop"] = (counted["prefix"] - skipped * per_image) / 1e9
    return out


def recount_pi0_flops() -> int:
    """`--pi0-flops-only`: the pi0 FLOPs and the targets of every preset already in the file."""
    path = project_root() / "results" / "model_speed.json"
    payload = json.loads(path.read_text())
    for name, row in payload["presets"].items():
        row["pi0_flops"] = pi0_flops(policy_config(name))
        print(f"counted {name}", flush=True)
    payload["settings"] |= PI0_SETTINGS
    summary = targets(payload["presets"])
    payload["targets"] = summary.get("checks", {})
    payload["_meta_pi0_flops"] = provenance()
    atomic.write_json(path, payload)
    if summary:
        print(format_table(["target", "value", "limit", "met"], summary["rows"]))
    print(f"wrote {path}")
    return 0


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="selvla bench model", description=__doc__)
    parser.add_argument("--presets", nargs="*", default=list(POLICY_PRESETS))
    parser.add_argument("--repeats", type=int, default=30, help="chunks timed per preset")
    parser.add_argument("--train-steps", type=int, default=8, help="training steps timed")
    parser.add_argument("--train-batch", type=int, default=64)
    parser.add_argument(
        "--threads", type=int, default=1, help="torch CPU threads (1: robust on a shared machine)"
    )
    parser.add_argument(
        "--pi0-flops-only",
        action="store_true",
        help="recount only the pi0 FLOPs of results/model_speed.json, keeping its timings",
    )
    parser.add_argument(
        "--flow-samples",
        type=int,
        nargs="+",
        metavar="K",
        help="time only router_wrist_prompt's training step at these flow_samples",
    )
    parser.add_argument(
        "--train-options",
        nargs="+",
        metavar="FIELD=VALUE",
        help="time only router_wrist_prompt's training step with each PolicyConfig field set "
        "(a JSON value), beside its defaults: results/model_speed_train_options.json",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.pi0_flops_only:
        return recount_pi0_flops()
    clock = time.thread_time if args.threads == 1 else time.perf_counter
    if args.flow_samples:
        if any(k < 1 for k in args.flow_samples):
            raise InvalidValueError(f"--flow-samples {args.flow_samples}: each must be >= 1")
        variants = {str(k): {"flow_samples": k} for k in sorted({1, *args.flow_samples})}
        return time_train_variants(
            variants, args.train_batch, args.train_steps, clock, "model_speed_flow_samples"
        )
    if args.train_options:
        return time_train_variants(
            option_variants(args.train_options), args.train_batch, args.train_steps, clock,
            "model_speed_train_options",
        )  # fmt: skip
    # One torch thread runs in this thread: its CPU time is the compute, whatever else runs on
    # the machine. With more threads only wall time covers the work.

    results: dict[str, dict[str, Any]] = {}
    runs: dict[str, tuple[Policy, dict[str, Any]]] = {}
    for name in args.presets:
        cpu = policy_config(name)
        torch.manual_seed(0)
        policy = Policy(cpu, synthetic_normalizer())
        obs = observation(synthetic_batch(cpu, 1, generator=torch.Generator().manual_seed(1)))
        runs[name] = (policy, obs)
        if cpu.has_router:
            skipping = Policy(policy_config(name, skip_threshold=0.1), synthetic_normalizer())
            skipping.load_state_dict(policy.state_dict())
            steer_to_one_view(skipping)
            runs[f"{name}/skip2"] = (skipping, obs)
        results[name] = {"backbone_tokens": policy.num_prefix_tokens}
    chunks = time_chunks(runs, args.repeats, clock)
    print("timed chunks", flush=True)
    for name in args.presets:
        row = results[name]
        row |= chunks[name]
        if f"{name}/skip2" in chunks:
            row |= {f"skip2_{k}": v for k, v in chunks[f"{name}/skip2"].items()}
        cpu = policy_config(name)
        row |= time_train_step(cpu, args.train_batch, args.train_steps, clock)
        row["cpu_flops"] = flops(cpu)
        row["pi0_flops"] = pi0_flops(cpu)
        print(f"measured {name}", flush=True)

    header = ["preset", "tokens", "chunk ms", "enc", "router+gate", "backbone", "expert",
              "train ms (b64)", "cpu GFLOP", "pi0 prefix TFLOP", "pi0 expert TFLOP"]  # fmt: skip
    rows = [
        [name, r["backbone_tokens"], r["chunk_ms"], r["encoders_ms"], r["router_gating_ms"],
         r["backbone_ms"], r["action_expert_ms"], r["train_step_ms"], r["cpu_flops"]["total_gflop"],
         r["pi0_flops"]["prefix_gflop"] / 1e3, r["pi0_flops"]["action_expert_gflop"] / 1e3]
        for name, r in results.items()
    ]  # fmt: skip
    print(format_table(header, rows))

    summary = targets(results)
    if summary:
        print()
        print(format_table(["target", "value", "limit", "met"], summary["rows"]))
    payload = {
        "settings": {
            "threads": args.threads,
            "clock": clock.__name__,
            "repeats": args.repeats,
            "train_steps": args.train_steps,
            "train_batch": args.train_batch,
            "chunk_batch": 1,
            "flow_steps": 10,
            "cpu_size": "cpu",
            **PI0_SETTINGS,
            "skip_routed_views_kept": ROUTED_KEEP,
        },
        "presets": results,
        "targets": summary.get("checks", {}),
    }
    path = write_results("model_speed", payload)
    print(f"wrote {path}")
    return 0


def targets(results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The issue's targets, for the paper preset against static_multimodal."""
    if not {"router_wrist_prompt", "static_multimodal"} <= set(results):
        return {}
    routed, static = results["router_wrist_prompt"], results["static_multimodal"]
    pr, ps = routed["pi0_flops"], static["pi0_flops"]
    checks = {
        "pi0_prefix_ratio_all_views": (pr["prefix_gflop"] / ps["prefix_gflop"], 0.45, "<="),
        "pi0_prefix_ratio_two_skipped": (pr["prefix_skip2_gflop"] / ps["prefix_gflop"], 0.35, "<="),
        "cpu_encoder_time_ratio_two_skipped": (
            routed["skip2_encoders_ms"] / routed["encoders_ms"], 2 / 4, "≈ (views encoded 2/4)"),
        "cpu_routed_over_static_latency": (routed["chunk_ms"] / static["chunk_ms"], 1.0, "<="),
        "cpu_routed_skip2_over_static_latency": (
            routed["skip2_chunk_ms"] / static["chunk_ms"], 1.0, "<="),
        "cpu_router_gating_share_of_chunk": (
            routed["router_gating_ms"] / routed["chunk_ms"], 0.03, "<="),
    }  # fmt: skip
    if "channel_concat" in results:  # same model minus the router: a hook-free estimate
        concat = results["channel_concat"]
        extra = routed["chunk_ms"] - concat["chunk_ms"] + concat["router_gating_ms"]
        checks["cpu_router_gating_share_by_difference"] = (extra / routed["chunk_ms"], 0.03, "<=")
    out, rows = {}, []
    for key, (value, limit, how) in checks.items():
        met = abs(value - limit) <= 0.15 if how.startswith("≈") else value <= limit
        out[key] = {"value": value, "limit": limit, "rule": how, "met": bool(met)}
        rows.append([key, value, f"{how} {limit:.3g}", "yes" if met else "NO"])
    return {"checks": out, "rows": rows}
