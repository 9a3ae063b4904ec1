"""`selvla serve --run RUN`: the verb loads a run folder and serves it on 127.0.0.1."""

import json
import socket
import urllib.request

import pytest
from serve_fakes import observation

from selvla.core.errors import CheckpointError
from selvla.eval import protocol
from selvla.eval.protocol import ServerError
from selvla.eval.remote import PolicyClient


@pytest.fixture
def run_folder(tiny_policy, tmp_path):
    """A run folder as `selvla train` leaves it, as far as `selvla serve` reads it."""
    tiny_policy.save_pretrained(tmp_path / "policy")
    record = {"format_version": 1, "train": {"policy": "router_wrist_prompt"}}
    (tmp_path / "config.json").write_text(json.dumps(record))
    return tmp_path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_selvla_serve_serves_a_run(run_folder, monkeypatch, capsys):
    """The verb as typed, with `serve_forever` replaced by one round trip while serving."""
    from selvla.cli import main
    from selvla.serve.server import PolicyServer

    port = free_port()
    seen = {}

    def one_round_trip(server):
        with server.running() as url:
            with urllib.request.urlopen(url.replace("ws", "http", 1) + "/healthz") as r:
                seen["health"] = r.status
            with PolicyClient(url, api_key="k") as client:
                seen["run"] = client.metadata.run
                seen["actions"] = client.infer(observation(32))[protocol.ACTIONS].shape
            with pytest.raises(ServerError, match="401"):
                PolicyClient(url)

    monkeypatch.setattr(PolicyServer, "serve_forever", one_round_trip)
    monkeypatch.setenv("SELVLA_API_KEY", "k")
    assert main(["serve", "--run", str(run_folder), "--port", str(port)]) == 0
    assert seen == {"health": 200, "run": run_folder.name, "actions": (4, 7)}
    assert f"ws://127.0.0.1:{port}" in capsys.readouterr().out


def test_a_folder_without_a_run_is_refused(tmp_path):
    from selvla.serve.cli import main

    with pytest.raises(CheckpointError, match=r"config\.json is missing"):
        main(["--run", str(tmp_path)])
