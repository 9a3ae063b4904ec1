"""`selvla bench sampling`: how much of a policy's open-loop error is its sampler's?

A flow fitted to a deterministic expert maps every noise draw to one chunk. For each trained
policy (`--policy NAME=DIR`, repeatable) and each noise temperature (`--temperatures`,
`PolicyConfig.noise_temperature`), this measures on every `--stride`-th frame of `--data`
(by default the demonstrations the competence arms train on: a fit, not a generalisation test)
the tool-tip error of the sampled chunk against the expert's (mm, RMS over the chunk's steps),
the tool-tip spread between the chunks of two independent draws (mm: the error the sampler alone
adds), and the gripper error (`selvla.eval.offline.action_error_by_phase`). Closed-loop success
at a temperature is `selvla bench competence`'s `noise_*` arms. Writes `results/<--results>.json`
(default sampling), overall and per task.
"""

import argparse
import sys
from typing import Any

import torch

from selvla.core.bench import (
    format_table,
    parse_named_paths,
    results_stem_error,
    write_results,
)
from selvla.data.dataset import Dataset
from selvla.eval.evaluator import with_noise_temperature
from selvla.eval.offline import action_error_by_phase, select_metrics
from selvla.model.policy import Policy

ARMS = "runs/competence/arms"
DEFAULT_POLICIES = tuple(
    f"{arm}={ARMS}/{arm}/runs/router_wrist_prompt/policy"
    for arm in ("recipe", "finetune_2500", "ema_0.999")
)
DEFAULT_DATA = "runs/competence/data/50_h264-lossless"
METRICS = ("frames", "tool_tip_error_mm", "tool_tip_spread_mm", "gripper_error")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="selvla bench sampling", description=__doc__)
    p.add_argument(
        "--policy", action="append", help=f"NAME=POLICY_DIR (default: {' '.join(DEFAULT_POLICIES)})"
    )
    p.add_argument("--temperatures", type=float, nargs="+", default=[1.0, 0.5, 0.0])
    p.add_argument("--data", default=DEFAULT_DATA, help="dataset the chunks are compared with")
    p.add_argument("--stride", type=int, default=37, help="every this many frames")
    p.add_argument("--results", default="sampling", help="results file stem")
    return p


def measure(policy: Policy, dataset: Dataset, temperature: float, stride: int) -> dict[str, Any]:
    """`METRICS` of `policy` sampling at `temperature`, overall and per task."""
    errors = action_error_by_phase(
        with_noise_temperature(policy, temperature), dataset, stride=stride
    )
    return select_metrics(errors, METRICS)


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    if (why := results_stem_error(args.results)) is not None:
        parser().error(why)
    if args.stride < 1:
        parser().error(f"--stride {args.stride}: expected >= 1")
    if any(not 0 <= t <= 1 for t in args.temperatures):
        parser().error(f"--temperatures {args.temperatures}: each must lie in [0, 1]")
    try:
        policies = parse_named_paths(args.policy or list(DEFAULT_POLICIES), "--policy")
    except ValueError as error:
        parser().error(str(error))
    torch.set_num_threads(1)
    out: dict[str, dict[str, Any]] = {}
    rows = []
    for name, folder in policies.items():
        policy = Policy.from_pretrained(folder).eval()
        dataset = Dataset(args.data, policy.config.views, policy.config.horizon)
        out[name] = {}
        for temperature in args.temperatures:
            got = measure(policy, dataset, temperature, args.stride)
            out[name][f"{temperature:g}"] = got
            rows.append([name, temperature, *(got[k] for k in METRICS)])
            print(format_table(["policy", "temperature", *METRICS], rows[-1:]), flush=True)
    print(format_table(["policy", "temperature", *METRICS], rows))
    payload = {
        "what": "open-loop tool-tip error and draw-to-draw spread (mm) of each policy's sampled "
        f"chunks at each noise temperature, on every {args.stride}th frame of {args.data}",
        "data": args.data,
        "stride": args.stride,
        "policies": {name: str(folder) for name, folder in policies.items()},
        "results": out,
    }
    print(f"wrote {write_results(args.results, payload)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
