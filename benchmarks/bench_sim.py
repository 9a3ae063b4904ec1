"""`selvla bench sim`: env step speed, expert success and the modality probe of the work cell.

Writes
- `results/sim_speed.json`: {"64": ms, "96": ms, "224": ms}, the median wall-clock milliseconds of
  one `env.step` with all four views rendered (expert actions, every task pooled). Target at
  64×64: ≤ 15 ms (≥ 4× real time at 15 Hz).
- `results/modality_probe.json`: {task: {view: accuracy}}. For each task's hidden variable, a small
  CNN is trained per single view on the frames of the deciding phase of training seeds and scored
  on the frames of held-out seeds. Target: the deciding auxiliary view ≥ 0.95, every RGB view
  ≤ 0.65 (chance 0.5). If RGB can decide, the task is wrong: change the task, not the probe.
- `results/sim_expert.json`: {task: {sub-task: success rate, "all": rate}} of the scripted expert
  over `--expert-seeds` seeds (target ≥ 0.95 for every sub-task).
- `results/sim_tolerance.json` (`--parts tolerance`, not in the default parts): the expert with its
  joint targets perturbed in normalised action units (`selvla.sim.tolerance`: iid σ 0.02, 0.05,
  0.08 and 16-step held draws of σ 0.05), `--tolerance-seeds` seeds per cell from seed 50000:
  {task: {"action_scale_rad": [6], "cells": {cell: {"sigma", "chunk", "rms_tool_mm",
  "subtasks": {name: {successes, trials, rate, ci95}}, "all": {...}}}}}. Target (issue 11): ≥ 0.9
  on every sub-task at iid σ 0.05 (≈ 2 cm RMS at the gripper). With `--expert recovering`, the
  same sweep of the expert that reads the world (`selvla.sim.recovering_expert`), written to
  `results/sim_tolerance_recovering.json`.
- `results/sim_grasp_window.json` (`--parts grasp_window`, not in the default parts): how far
  from its grasp point the expert may close (`selvla.sim.grasp_window`: the goal of every move
  onto a grasp displaced by `--window-offsets` mm along, across and up, one axis at a time),
  over `--window-seeds` layouts per task from seed 50000: {task: {"offset_0": cell, axis:
  {mm: cell}}}, each cell {"subtasks": {name: {successes, trials, rate, ci95}}, "all": {...}}.
- `results/sim_descent.json` (`--parts descent`, not in the default parts): how the expert ends
  its moves onto the grasps, without and with `--grasp-settle` steps of standing still there,
  over `--descent-seeds` layouts per task from seed 50000: {task: {"settle_<n>": {"success",
  "median_steps", "closes" (closes of a grasping stage counted), "height_mm_before_close": [the
  tool's median height above the grasp point DESCENT_STEPS, ..., 1, 0 control steps before
  each of them]}}}.
- `results/sim_imprint.json` (`--parts imprint`, not in the default parts): what the tactile view
  shows of a wire's thickness, and where. The expert carries both wires of `--imprint-seeds`
  layouts from `--imprint-seed-start` at `--probe-size` px; on every transporting step the band
  the carried wire presses into the gel (`selvla.eval.imprint`) is measured by that wire's
  thickness. With `--imprint-policy RUN`, the run's final policy carries them too (closed loop,
  as `selvla eval` runs it), once as it sees the gel and once with the band moved to the rows
  the expert shows it on; with `--imprint-noise σ`, the expert also carries them under DART
  noise (its executed joint targets perturbed as the demonstrations' are), and with
  `--imprint-close-hold STEPS` the noisy expert once more and the policy close as `selvla eval
  --close-hold` runs it: {"pixel_mm", "seeds", "expert": summary, "expert_noisy": {"noise",
  **summary}, "expert_noisy_held": {"noise", "close_hold", **summary}, "policy": {"run",
  "close_hold", "as_seen": summary, "moved": {"to_row", **summary}}}, each summary
  `Imprints.summary`: per thickness the band's rows, width across the wire, centre row, share
  clipped at the gel's edge, drift from where the jaw first held the wire and travel while it
  was carried; the places and
  the wrong-bin rate; `width_auc`, how well whole bands' widths tell the wires apart; and
  `by_place`, the carried wires split by the bin they ended in
  (`Imprints.summary`). `--imprint-results NAME` writes `results/NAME.json` instead, e.g. one
  file per policy. Choose the seeds of a policy's measurement among validation layouts
  (300000..).
"""

import argparse
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from selvla.core.bench import format_table, write_results
from selvla.core.constants import (
    GRASP_OFFSET,
    INFO_GRASP_OFFSET,
    INFO_GRIPPER_CLOSED,
    INFO_PHASE,
    INFO_SUBTASK_SUCCESS,
    PHASES,
    VIEWS,
)
from selvla.data.normalizer import JOINT_FLOOR_RAD
from selvla.eval import imprint
from selvla.eval.report import format_rate
from selvla.eval.wilson import rate_with_interval
from selvla.model import Policy
from selvla.sim import TASK_NAMES, get_task_spec, grasp_window, run_expert, tactile
from selvla.sim.env import EXPERTS, RGB_VIEWS, WorkCellEnv
from selvla.sim.tolerance import (
    PERTURBATIONS,
    SCALE_SEEDS,
    action_scale,
    run_cell,
    sweep_seeds,
)
from selvla.train.run_folder import policy_dir

DESCENT_STEPS = 6
"""`--parts descent` reports the tool's height at each of this many control steps before a close."""

TEST_SEED_OFFSET = 10_000
"""Held-out probe seeds start here, far from the training seeds."""


# --- speed ---------------------------------------------------------------------------------------
def step_times(task: str, size: int, seed: int) -> list[float]:
    """Milliseconds of every env.step of one expert episode with all four views."""
    env = WorkCellEnv(task, image_size=size, views=VIEWS)
    env.reset(seed=seed)
    times = []
    for _ in range(env.max_steps):
        action = env.expert_action()
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        times.append((time.perf_counter() - start) * 1e3)
        if terminated or truncated:
            break
    env.close()
    return times


def bench_speed(sizes: list[int]) -> dict:
    rows, result, per_task = [], {}, {}
    for size in sizes:
        pooled = []
        for task in TASK_NAMES:
            times = step_times(task, size, seed=0)
            pooled += times
            per_task.setdefault(str(size), {})[task] = statistics.median(times)
        result[str(size)] = statistics.median(pooled)
        rows.append([f"{size}x{size}", result[str(size)], *per_task[str(size)].values()])
    print(format_table(["size", "median ms/step", *TASK_NAMES], rows))
    if "64" in result:
        verdict = "meets" if result["64"] <= 15.0 else "MISSES"
        print(f"64x64: {result['64']:.2f} ms/step {verdict} the 15 ms target")
    return {**result, "_per_task": per_task}


# --- expert success ------------------------------------------------------------------------------
def bench_expert(seeds: int) -> dict:
    result, rows = {}, []
    for task in TASK_NAMES:
        env = WorkCellEnv(task, views=())
        spec = get_task_spec(task)
        counts = dict.fromkeys(spec.subtasks, 0)
        solved, lengths = 0, []
        for seed in tqdm(range(seeds), desc=f"expert {task}", leave=False):
            episode = run_expert(task, seed, views=(), env=env)
            for name, ok in episode.success.items():
                counts[name] += ok
            solved += all(episode.success.values())
            lengths.append(len(episode))
        env.close()
        result[task] = {name: n / seeds for name, n in counts.items()}
        result[task]["all"] = solved / seeds
        result[task]["episodes"] = seeds
        result[task]["median_steps"] = float(statistics.median(lengths))
        rows += [[task, name, n / seeds] for name, n in counts.items()]
        rows.append([task, "all", solved / seeds])
        rows.append([task, "median steps", float(statistics.median(lengths))])
    print(format_table(["task", "sub-task", "success"], rows))
    return result


def descent_before_closes(task: str, seeds: int, settle: int) -> dict:
    """The expert on `seeds` layouts from 50000 with `settle` (`ScriptedExpert.grasp_settle`):
    success, median episode length and the tool's height above the grasp point (mm, median over
    every close of a grasping stage) DESCENT_STEPS..0 control steps before each such close."""
    env = WorkCellEnv(task, views=(), grasp_settle=settle)
    heights, lengths, solved = [], [], 0
    for seed in range(50_000, 50_000 + seeds):
        env.reset(seed=seed)
        above: list[float] = []
        closed, info = False, {}
        for _ in range(env.max_steps):
            _, _, terminated, truncated, info = env.step(env.expert_action())
            above.append(float(info[INFO_GRASP_OFFSET][GRASP_OFFSET.index("up_mm")]))
            closes = info[INFO_GRIPPER_CLOSED] and not closed
            if closes and info[INFO_PHASE] == "grasping" and len(above) > DESCENT_STEPS:
                heights.append(above[-DESCENT_STEPS - 1 :])
            closed = info[INFO_GRIPPER_CLOSED]
            if terminated or truncated:
                break
        solved += all(info[INFO_SUBTASK_SUCCESS].values())
        lengths.append(len(above))
    env.close()
    return {
        "success": solved / seeds,
        "median_steps": float(statistics.median(lengths)),
        "closes": len(heights),
        "height_mm_before_close": np.median(heights, axis=0).round(1).tolist() if heights else [],
    }


def bench_imprint(
    seeds: range, size: int, run: Path | None, noise: float, close_hold: int = 0
) -> dict:
    """The wire's imprint on the tactile gel while it is carried, thin against thick: by the
    expert, clean and (`noise` > 0) under DART noise, also with a blocking close of
    `close_hold` steps if > 0, and by the policy of `run` (if any, executed with that close) as
    it sees the gel and with the band moved to the clean expert's rows
    (`selvla.eval.imprint`)."""
    result: dict = {"pixel_mm": tactile.pixel_mm(size), "seeds": f"{seeds[0]}..{seeds[-1]}"}
    expert = imprint.expert_imprints(seeds, size)
    result["expert"] = expert.summary()
    sections = {"expert": result["expert"]}
    if noise > 0:
        noisy = imprint.expert_imprints(seeds, size, noise)
        result["expert_noisy"] = {"noise": noise, **noisy.summary()}
        sections[f"expert, DART σ {noise}"] = result["expert_noisy"]
        if close_hold:
            held = imprint.expert_imprints(seeds, size, noise, close_hold).summary()
            result["expert_noisy_held"] = {"noise": noise, "close_hold": close_hold, **held}
            sections[f"expert, DART σ {noise}, close hold {close_hold}"] = held
    if run is not None:
        policy = Policy.from_pretrained(policy_dir(run)).eval()
        to_row = expert.centre_row()
        loop = {"close_hold": close_hold}
        moved = imprint.policy_imprints(policy, seeds, to_row, **loop).summary()
        result["policy"] = {
            "run": str(run),
            "close_hold": close_hold,
            "as_seen": imprint.policy_imprints(policy, seeds, **loop).summary(),
            "moved": {"to_row": to_row, **moved},
        }
        sections |= {
            "policy": result["policy"]["as_seen"],
            "policy, moved": result["policy"]["moved"],
        }
    rows = []
    for name, entry in sections.items():
        for kind in ("thin", "thick"):
            band, centre = entry[kind]["rows"], entry[kind]["centre"]
            rows.append(
                [
                    name,
                    kind,
                    entry[kind]["frames"],
                    band["mean"],
                    centre["median"],
                    f"[{_maybe(centre['p5'])}, {_maybe(centre['p95'])}]",
                    _maybe(entry[kind]["drift"]["median"]),
                    format_rate(entry["wrong_bin"]),
                ]
            )
    headers = [
        "carried by",
        "wire",
        "frames",
        "band rows",
        "centre row",
        "centre p5-p95",
        "drift",
        "wrong bin",
    ]
    print(format_table(headers, rows))
    print(
        f"expert, thick minus thin: {result['expert']['rows_difference']:+.2f} rows at "
        f"{result['pixel_mm']:.3f} mm per pixel; whole-band width AUC, thick against thin: "
        + ", ".join(f"{name} {_maybe(entry['width_auc'])}" for name, entry in sections.items())
    )
    rows = [
        [name, place, kind, *(_maybe(carries[k]) for k in CARRY_COLUMNS)]
        for name, entry in sections.items()
        for place, kinds in entry["by_place"].items()
        for kind, carries in kinds.items()
    ]
    headers = ["carried by", "ended in", "wire", *CARRY_COLUMNS]
    print(format_table(headers, rows))
    return result


CARRY_COLUMNS = ("carries", "clipped", "whole", "width", "width_says_other")


def _maybe(value: float | None) -> str:
    """A table cell: a count as is, a share or a mean to two decimals, '-' for none."""
    if value is None:
        return "-"
    return str(value) if isinstance(value, int) else f"{value:.2f}"


def bench_descent(seeds: int, settle: int) -> dict:
    result, rows = {}, []
    for task in TASK_NAMES:
        result[task] = {}
        for steps in sorted({0, settle}):
            cell = descent_before_closes(task, seeds, steps)
            result[task][f"settle_{steps}"] = cell
            rows.append([task, steps, cell["success"], cell["median_steps"],
                         " ".join(f"{h:g}" for h in cell["height_mm_before_close"])])  # fmt: skip
    header = ["task", "settle", "success", "median steps", f"mm above, {DESCENT_STEPS}..0 before"]
    print(format_table(header, rows))
    return result


# --- grasp window --------------------------------------------------------------------------------
def window_cell(env: WorkCellEnv, seeds: list[int], offset_m: np.ndarray) -> dict:
    """Sub-task success of the expert over `seeds` with its grasps displaced by `offset_m`."""
    outcomes = [grasp_window.window_episode(env, seed, offset_m) for seed in seeds]
    n = len(outcomes)
    return {
        "subtasks": {
            k: rate_with_interval(sum(o[k] for o in outcomes), n) for k in env.task_spec.subtasks
        },
        "all": rate_with_interval(sum(all(o.values()) for o in outcomes), n),
    }


def bench_grasp_window(seeds: int, tasks: list[str], offsets_mm: list[float]) -> dict:
    result: dict = {"seeds": sweep_seeds(seeds), "offsets_mm": offsets_mm}  # the sweep's seeds
    rows = []

    def row(task: str, axis: str, mm: float, cell: dict) -> list:
        rates = " ".join(f"{s['rate']:.2f}" for s in cell["subtasks"].values())
        return [task, axis, mm, rates]

    for task in tasks:
        env = WorkCellEnv(task, views=())
        zero = window_cell(env, result["seeds"], np.zeros(len(grasp_window.WINDOW_AXES)))
        cells: dict = {"offset_0": zero}
        rows.append(row(task, "-", 0.0, zero))
        for axis in tqdm(grasp_window.WINDOW_AXES, desc=f"grasp window {task}", leave=False):
            cells[axis] = {}
            for mm in offsets_mm:
                offset = grasp_window.axis_offset(axis, mm)
                cells[axis][f"{mm:g}"] = cell = window_cell(env, result["seeds"], offset)
                rows.append(row(task, axis, mm, cell))
        env.close()
        result[task] = cells
    print(format_table(["task", "axis", "mm", "per sub-task"], rows))
    return result


# --- tolerance sweep -----------------------------------------------------------------------------
def bench_tolerance(seeds: int, tasks: list[str], expert: str) -> dict:
    result: dict = {
        "expert": expert,
        "seeds": sweep_seeds(seeds),
        "scale_seeds": list(SCALE_SEEDS),
        "scale_floor_rad": JOINT_FLOOR_RAD,
        "perturbed": "the 6 joint targets; the gripper command is the expert's",
    }
    rows = []
    for task in tasks:
        env = WorkCellEnv(task, views=(), expert=expert)
        scale = action_scale(env, floor=JOINT_FLOOR_RAD)  # the policy normaliser's units
        cells = {}
        for perturbation in tqdm(PERTURBATIONS, desc=f"tolerance {task}", leave=False):
            cell = run_cell(env, perturbation, result["seeds"], scale)
            n = len(cell.outcomes)
            subtasks = {
                name: rate_with_interval(cell.successes(name), n) for name in env.task_spec.subtasks
            }
            cells[perturbation.name] = {
                "sigma": perturbation.sigma,
                "chunk": perturbation.chunk,
                "rms_tool_mm": cell.rms_tool_mm,
                "mean_steps": cell.steps / n,
                "subtasks": subtasks,
                "all": rate_with_interval(cell.complete(), n),
            }
            rates = [s["rate"] for s in subtasks.values()]
            worst = min(subtasks.values(), key=lambda s: s["rate"])
            rows.append(
                [
                    task,
                    perturbation.name,
                    cell.rms_tool_mm,
                    min(rates),
                    max(rates),
                    f"[{worst['ci95'][0]:.2f}, {worst['ci95'][1]:.2f}]",
                    " ".join(f"{s['rate']:.2f}" for s in subtasks.values()),
                ]
            )
        env.close()
        result[task] = {"action_scale_rad": scale.tolist(), "cells": cells}
    print(
        format_table(
            [
                "task",
                "cell",
                "RMS tool mm",
                "min sub-task",
                "max sub-task",
                "worst 95% CI",
                "per sub-task",
            ],
            rows,
        )
    )
    return result


# --- modality probe ------------------------------------------------------------------------------
def deciding_frames(task: str, seed: int, size: int, env: WorkCellEnv):
    """Frames (view → uint8[n, H, W, 3]) of the first run of the deciding phase, and the label."""
    episode = run_expert(task, seed, image_size=size, env=env)
    phase = PHASES.index(get_task_spec(task).probe_phase)
    hits = np.flatnonzero(episode.phase == phase)
    # The first run only: later runs (the second object) come after a revealing transport.
    breaks = np.flatnonzero(np.diff(hits) != 1)
    run = hits[: breaks[0] + 1] if len(breaks) else hits
    return {view: episode.images[view][run] for view in VIEWS}, env.hidden_value


class ProbeNet(nn.Module):
    """A small CNN: uint8[B, H, W, 3] → logits float32[B, 2]."""

    def __init__(self, size: int) -> None:
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(3, 16, 5, stride=2, padding=2),
            nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1),
            nn.ReLU(),
        )
        self.head = nn.Linear(32 * (size // 8) ** 2, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x).flatten(1))


def train_probe(
    x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, y_test: np.ndarray, epochs: int
) -> tuple[float, float]:
    """Train on one view's frames; return (train accuracy, held-out accuracy)."""
    torch.manual_seed(0)
    to_tensor = lambda x: torch.from_numpy(x).permute(0, 3, 1, 2).float() / 255.0  # noqa: E731
    xt, xv = to_tensor(x_train), to_tensor(x_test)
    mean, std = xt.mean((0, 2, 3), keepdim=True), xt.std((0, 2, 3), keepdim=True) + 1e-3
    xt, xv = (xt - mean) / std, (xv - mean) / std
    yt, yv = torch.from_numpy(y_train), torch.from_numpy(y_test)
    net = ProbeNet(x_train.shape[1])
    optimiser = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-3)
    for _ in range(epochs):
        order = torch.randperm(len(xt))
        for batch in order.split(64):
            loss = nn.functional.cross_entropy(net(xt[batch]), yt[batch])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    with torch.no_grad():
        train_acc = (net(xt).argmax(1) == yt).float().mean().item()
        test_acc = (net(xv).argmax(1) == yv).float().mean().item()
    return train_acc, test_acc


def bench_probe(
    train_seeds: int, test_seeds: int, size: int, epochs: int, tasks: list[str]
) -> dict:
    result, rows, ok = {}, [], True
    for task in tasks:
        spec = get_task_spec(task)
        env = WorkCellEnv(task, image_size=size, views=VIEWS)
        splits = {}
        for split, seeds in (
            ("train", range(train_seeds)),
            ("test", range(TEST_SEED_OFFSET, TEST_SEED_OFFSET + test_seeds)),
        ):
            frames: dict[str, list[np.ndarray]] = {view: [] for view in VIEWS}
            labels = []
            for seed in tqdm(seeds, desc=f"probe {task} {split}", leave=False):
                views, hidden = deciding_frames(task, seed, size, env)
                for view in VIEWS:
                    frames[view].append(views[view])
                labels += [hidden] * len(views[VIEWS[0]])
            splits[split] = ({v: np.concatenate(f) for v, f in frames.items()}, np.array(labels))
        env.close()
        (x_train, y_train), (x_test, y_test) = splits["train"], splits["test"]
        result[task] = {}
        for view in VIEWS:
            train_acc, test_acc = train_probe(x_train[view], y_train, x_test[view], y_test, epochs)
            result[task][view] = test_acc
            target = (
                "≥ 0.95" if view == spec.deciding_view else "≤ 0.65" if view in RGB_VIEWS else ""
            )
            met = (
                (test_acc >= 0.95)
                if view == spec.deciding_view
                else (test_acc <= 0.65 if view in RGB_VIEWS else True)
            )
            ok &= met
            rows.append(
                [task, spec.probe_phase, view, train_acc, test_acc, target, "ok" if met else "FAIL"]
            )
        print(
            f"{task}: {len(y_train)} train / {len(y_test)} held-out frames, "
            f"held-out positives {y_test.mean():.2f}"
        )
    print(format_table(["task", "phase", "view", "train acc", "held-out acc", "target", ""], rows))
    print("modality probe:", "all targets met" if ok else "SOME TARGETS MISSED")
    return result


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="selvla bench sim", description=__doc__)
    parser.add_argument("--parts", default="speed,probe,expert", help="comma-separated subset")
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 96, 224])
    parser.add_argument("--train-seeds", type=int, default=50)
    parser.add_argument("--test-seeds", type=int, default=50)
    parser.add_argument("--probe-size", type=int, default=64)
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--expert-seeds", type=int, default=100)
    parser.add_argument("--tolerance-seeds", type=int, default=20, help="seeds per sweep cell")
    parser.add_argument("--descent-seeds", type=int, default=10, help="layouts per task")
    parser.add_argument("--window-seeds", type=int, default=20, help="layouts per window cell")
    parser.add_argument(
        "--window-offsets",
        type=float,
        nargs="+",
        default=list(grasp_window.WINDOW_OFFSETS_MM),
        help="grasp displacements (mm) per axis of --parts grasp_window",
    )
    parser.add_argument("--imprint-seeds", type=int, default=10, help="wire layouts")
    parser.add_argument("--imprint-seed-start", type=int, default=50_000)
    parser.add_argument(
        "--imprint-policy", type=Path, help="a run folder whose final policy also carries wires"
    )
    parser.add_argument(
        "--imprint-noise",
        type=float,
        default=0.0,
        help="the expert also carries the wires under DART noise of this σ (normalised units)",
    )
    parser.add_argument(
        "--imprint-close-hold",
        type=int,
        default=0,
        metavar="STEPS",
        help="a blocking close (`selvla eval --close-hold`) for the policy and, with "
        "--imprint-noise, once more for the noisy expert",
    )
    parser.add_argument(
        "--imprint-results",
        default="sim_imprint",
        help="results file name under results/ of --parts imprint (e.g. one per policy)",
    )
    parser.add_argument(
        "--grasp-settle", type=int, default=5, help="the settled expert of --parts descent"
    )
    parser.add_argument(
        "--expert", default="scripted", choices=sorted(EXPERTS), help="the tolerance sweep's expert"
    )
    parser.add_argument(
        "--tasks", nargs="+", default=list(TASK_NAMES), help="probe, tolerance and window tasks"
    )
    parser.add_argument("--no-write", action="store_true", help="print, write no results")
    parser.add_argument("--threads", type=int, default=2, help="torch threads for the probe")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    parts = args.parts.split(",")

    def write(name: str, payload: dict) -> None:
        if not args.no_write:
            print(f"wrote {write_results(name, payload)}")

    if "speed" in parts:
        write("sim_speed", bench_speed(args.sizes))
    if "expert" in parts:
        write("sim_expert", bench_expert(args.expert_seeds))
    if "tolerance" in parts:
        name = "sim_tolerance" + ("" if args.expert == "scripted" else f"_{args.expert}")
        write(name, bench_tolerance(args.tolerance_seeds, args.tasks, args.expert))
    if "grasp_window" in parts:
        write(
            "sim_grasp_window",
            bench_grasp_window(args.window_seeds, args.tasks, args.window_offsets),
        )
    if "descent" in parts:
        write("sim_descent", bench_descent(args.descent_seeds, args.grasp_settle))
    if "imprint" in parts:
        seeds = range(args.imprint_seed_start, args.imprint_seed_start + args.imprint_seeds)
        write(
            args.imprint_results,
            bench_imprint(
                seeds,
                args.probe_size,
                args.imprint_policy,
                args.imprint_noise,
                args.imprint_close_hold,
            ),
        )
    if "probe" in parts:
        write(
            "modality_probe",
            bench_probe(
                args.train_seeds, args.test_seeds, args.probe_size, args.epochs, args.tasks
            ),
        )
    return 0
