"""`selvla serve --run RUN`: parse, load the run's policy, serve it until interrupted."""

import argparse
import logging
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from selvla.core.bench import provenance
from selvla.eval.protocol import API_KEY_ENV, ServerMetadata
from selvla.serve.server import PolicyServer, ServeSettings, server_metadata

if TYPE_CHECKING:
    from selvla.model.policy import LoadedPolicy

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="selvla serve",
        description="Serve a trained run's policy over websockets (openpi's protocol).",
    )
    p.add_argument("--run", required=True, help="run folder written by `selvla train`")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default: this machine)")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument(
        "--api-key",
        default=os.environ.get(API_KEY_ENV),
        help=f"require `Authorization: Api-Key KEY` at the handshake (default: ${API_KEY_ENV})",
    )
    p.add_argument("--max-batch", type=int, default=1, help="batch waiting requests, up to N")
    p.add_argument(
        "--batch-window-ms", type=float, default=0.0, help="wait for more requests to batch"
    )
    p.add_argument("--max-clients", type=int, default=32)
    p.add_argument(
        "--max-message-bytes", type=int, default=0, help="frame limit (0: from the policy)"
    )
    p.add_argument("--no-watchdog", action="store_true", help="do not mask failed sensors")
    p.add_argument(
        "--frozen-after",
        action="append",
        default=[],
        metavar="VIEW=N",
        help="the watchdog takes VIEW as frozen once a frame repeats N times in a row, not "
        "once (a sensor slower than the rate it is queried at repeats frames; repeatable)",
    )
    p.add_argument("--device", default="cpu")
    return p


def load_run(
    run: Path, settings: ServeSettings, device: str = "cpu"
) -> tuple["LoadedPolicy", ServerMetadata]:
    """A finished run's exported policy (SelVLA's own or a routed pi0) on `device`, and the
    metadata it is served with (images at the size the run was trained on)."""
    from selvla.eval.evaluator import run_image_size
    from selvla.model.policy import load_policy
    from selvla.train.run_folder import POLICY_DIR, read_run

    record = read_run(run)  # a clear error for a folder that is not a finished run
    policy = load_policy(run / POLICY_DIR, device=device)
    metadata = server_metadata(
        policy,
        settings,
        image_size=run_image_size(run, record, policy),
        run=run.name,
        commit=provenance()["commit"],
    )
    return policy, metadata


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    settings = ServeSettings(
        host=args.host,
        port=args.port,
        api_key=args.api_key or None,
        max_message_bytes=args.max_message_bytes,
        max_clients=args.max_clients,
        max_batch=args.max_batch,
        batch_window_ms=args.batch_window_ms,
        watchdog=not args.no_watchdog,
        frozen_after=tuple(args.frozen_after),
    )
    run = Path(args.run)
    policy, metadata = load_run(run, settings, args.device)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    if settings.host not in LOOPBACK and settings.api_key is None:
        print(
            f"selvla serve: warning: listening on {settings.host} without an API key",
            file=sys.stderr,
        )
    print(
        f"serving {metadata.preset} from {run} on ws://{settings.host}:{settings.port} "
        f"(health: http://{settings.host}:{settings.port}/healthz); Ctrl-C stops",
        flush=True,
    )
    PolicyServer(policy, settings, metadata).serve_forever()
    return 0
