"""`selvla bench serve`: request latency of the policy server on loopback against local inference.

An untrained `router_wrist_prompt` policy of `--size` (latency does not depend on training) is
served by `selvla.serve` in a subprocess on 127.0.0.1, once per server config; 1, 4 and 8
client threads (`selvla.eval.remote.PolicyClient`) send observations of all four views, each
waiting for its answer before sending the next, a bounded number of requests each. Local
`predict_action_chunk` of the same policy is measured in the same run, before and after.

Writes `results/serve_speed.json`: per server config (`--configs`: MAX_BATCH or
MAX_BATCH/WINDOW_MS) and client count, round-trip latency p50 / p99 (ms), the server's own
forward time p50, the overhead per request (round trip − the server's forward time),
throughput (requests / s) and the mean batch size; local p50 / p99 at batch 1 and 8. Targets
(issue 13): at 64 px and 1 client, ≤ 3 ms of overhead per request over local inference; p99 at
8 clients ≤ 3 × p50 at 1 client.
"""

import argparse
import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import torch

from selvla.core.bench import format_table, write_results
from selvla.core.constants import OBS_STATE, STATE_DIM, TASK, VIEWS, image_key, image_mask_key
from selvla.eval import protocol
from selvla.eval.remote import PolicyClient

SERVER = """
import json, sys, torch
torch.set_num_threads(1)
from selvla.model import Policy, policy_config
from selvla.model.profiling import synthetic_normalizer
from selvla.serve import PolicyServer, ServeSettings, server_metadata
args = json.loads(sys.argv[1])
torch.manual_seed(0)
policy = Policy(policy_config("router_wrist_prompt", size=args["size"]), synthetic_normalizer())
settings = ServeSettings(port=args["port"], max_batch=args["max_batch"],
                         batch_window_ms=args["window_ms"], watchdog=True)
PolicyServer(policy.eval(), settings, server_metadata(policy, settings)).serve_forever()
"""


def observation(size: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    obs = {image_key(v): rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for v in VIEWS}
    obs[OBS_STATE] = rng.normal(0, 0.3, STATE_DIM).astype(np.float32)
    obs[TASK] = "Sort the batteries: the hot one goes into the bin."
    return obs


def percentiles(values: list[float]) -> dict[str, float]:
    return {
        "p50": float(np.percentile(values, 50)),
        "p99": float(np.percentile(values, 99)),
        "mean": float(np.mean(values)),
    }


def local_latency(size: str, requests: int) -> dict[str, dict[str, float]]:
    """Milliseconds of local `predict_action_chunk` at batch 1 and 8 (same policy, one thread)."""
    from selvla.model import Policy, policy_config
    from selvla.model.profiling import synthetic_normalizer

    torch.manual_seed(0)
    policy = Policy(policy_config("router_wrist_prompt", size=size), synthetic_normalizer()).eval()
    side = policy.config.dims.image_size
    out = {}
    for batch_size in (1, 8):
        rows = [observation(side, i) for i in range(batch_size)]
        batch = {k: torch.from_numpy(np.stack([r[k] for r in rows])) for k in rows[0] if k != TASK}
        batch.update({image_mask_key(v): torch.ones(batch_size, dtype=torch.bool) for v in VIEWS})
        batch[TASK] = [r[TASK] for r in rows]
        times = []
        for i in range(requests + 5):
            start = time.perf_counter()
            policy.predict_action_chunk(batch)
            if i >= 5:  # warm-up
                times.append(1000 * (time.perf_counter() - start))
        out[f"batch{batch_size}"] = percentiles(times)
    return out


def parse_config(text: str) -> tuple[int, float]:
    """`B` or `B/W`: max_batch B, batch window W ms (default 0)."""
    batch, _, window = text.partition("/")
    return int(batch), float(window or 0)


def start_server(size: str, config: str, port: int) -> subprocess.Popen:
    max_batch, window = parse_config(config)
    args = json.dumps({"size": size, "max_batch": max_batch, "window_ms": window, "port": port})
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    process = subprocess.Popen([sys.executable, "-c", SERVER, args], env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            PolicyClient(f"ws://127.0.0.1:{port}", timeout=5).close()
            return process
        except protocol.ServerError:
            if process.poll() is not None:
                raise RuntimeError("the server process exited") from None
            time.sleep(0.5)
    process.kill()
    raise RuntimeError("the server did not start within 120 s")


def client_load(url: str, clients: int, requests: int, side: int, limit_s: float) -> dict:
    """`clients` threads, `requests` each (after 3 warm-up), all started together."""
    latencies: list[float] = []
    infer: list[float] = []
    batch_sizes: list[int] = []
    barrier = threading.Barrier(clients + 1)
    errors: list[BaseException] = []
    deadline = time.monotonic() + limit_s

    def run(index: int) -> None:
        try:
            with PolicyClient(url) as client:
                for i in range(3):
                    client.infer(observation(side, 10_000 * index + i))
                barrier.wait()
                for i in range(requests):
                    if time.monotonic() > deadline:  # bounded in time as well as count
                        break
                    obs = observation(side, 10_000 * index + 3 + i)
                    start = time.perf_counter()
                    reply = client.infer(obs)
                    latencies.append(1000 * (time.perf_counter() - start))
                    timing = reply[protocol.SERVER_TIMING]
                    infer.append(timing[protocol.INFER_MS])
                    batch_sizes.append(int(timing[protocol.BATCH_SIZE]))
        except BaseException as error:  # reported by the caller
            errors.append(error)
            barrier.abort()

    threads = [threading.Thread(target=run, args=(i,)) for i in range(clients)]
    for t in threads:
        t.start()
    barrier.wait()
    start = time.perf_counter()
    for t in threads:
        t.join()
    wall = time.perf_counter() - start
    if errors:
        raise errors[0]
    overhead = [rt - ms for rt, ms in zip(latencies, infer, strict=True)]
    return {
        "clients": clients,
        "requests": len(latencies),
        "latency_ms": percentiles(latencies),
        "server_infer_ms": percentiles(infer),
        "overhead_ms": percentiles(overhead),
        "throughput_rps": len(latencies) / wall,
        "mean_batch_size": float(np.mean(batch_sizes)),
    }


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="selvla bench serve", description=__doc__)
    parser.add_argument("--size", default="cpu", help="model size (cpu: 64 px)")
    parser.add_argument("--requests", type=int, default=200, help="requests at 1 client")
    parser.add_argument("--clients", type=int, nargs="+", default=[1, 4, 8])
    parser.add_argument(
        "--configs",
        nargs="+",
        default=["1", "8", "8/5"],
        help="server settings, each MAX_BATCH or MAX_BATCH/WINDOW_MS",
    )
    parser.add_argument("--port", type=int, default=18765)
    parser.add_argument("--limit-s", type=float, default=120, help="wall-clock cap per level")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    from selvla.model import SIZES

    side = SIZES[args.size].image_size
    before = local_latency(args.size, args.requests)
    runs = []
    for config in args.configs:
        server = start_server(args.size, config, args.port)
        try:
            for clients in args.clients:
                per_client = max(20, args.requests // clients)
                url = f"ws://127.0.0.1:{args.port}"
                result = client_load(url, clients, per_client, side, args.limit_s)
                max_batch, window = parse_config(config)
                runs.append({"config": config, "max_batch": max_batch, "window_ms": window,
                             **result})  # fmt: skip
        finally:
            server.terminate()
            server.wait(timeout=30)
    after = local_latency(args.size, args.requests)
    # Measured before and after the server runs, so a change of load shows as a difference.
    local: dict = {"before": before, "after": after}
    for key in ("batch1", "batch8"):
        local[f"{key}_p50"] = float(np.mean([before[key]["p50"], after[key]["p50"]]))
    report(args, side, local, runs)
    return 0


def report(args: argparse.Namespace, side: int, local: dict, runs: list[dict]) -> None:
    local_p50 = local["batch1_p50"]
    rows, verdicts = [], {}
    for r in runs:
        lat = r["latency_ms"]
        rows.append([r["config"], r["clients"], r["requests"], lat["p50"], lat["p99"],
                     r["server_infer_ms"]["p50"], r["overhead_ms"]["p50"], r["throughput_rps"],
                     r["mean_batch_size"], lat["p50"] / local_p50])  # fmt: skip
    for config in args.configs:
        level = {r["clients"]: r for r in runs if r["config"] == config}
        if 1 not in level:
            continue
        one = level[1]["latency_ms"]["p50"]
        verdicts[config] = {
            "overhead_ms_1_client": level[1]["overhead_ms"]["p50"],
            "p50_1_client_minus_local_p50_ms": one - local_p50,
            "overhead_target_ms": 3.0,
            "p99_8_clients_over_p50_1_client": (
                level[8]["latency_ms"]["p99"] / one if 8 in level else None
            ),
            "p99_ratio_target": 3.0,
        }
    header = ["max_batch/window", "clients", "requests", "p50 ms", "p99 ms", "server infer p50",
              "overhead p50", "req/s", "mean batch", "p50 / local p50"]  # fmt: skip
    b, a = local["before"], local["after"]
    print(f"local predict_action_chunk ({args.size}, {side} px, 1 thread), before / after: "
          f"batch 1 p50 {b['batch1']['p50']:.2f} / {a['batch1']['p50']:.2f} ms; "
          f"batch 8 p50 {b['batch8']['p50']:.2f} / {a['batch8']['p50']:.2f} ms")  # fmt: skip
    print(format_table(header, rows))
    print(json.dumps(verdicts, indent=2))
    payload = {
        "policy": f"router_wrist_prompt, size {args.size}, untrained (synthetic normaliser)",
        "image_px": side,
        "transport": "websocket on 127.0.0.1, server in a subprocess, clients as threads",
        "overhead": "per request: client round trip minus the server's forward time "
        "(serialisation, transport, validation, watchdog, queueing)",
        "load_average": os.getloadavg(),
        "local_ms": local,
        "runs": runs,
        "targets": verdicts,
    }
    path = write_results("serve_speed", payload)
    print(f"wrote {path}")
