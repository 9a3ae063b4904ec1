"""Closed-loop evaluation through a policy server equals local evaluation (same noise seed)."""

import json
from dataclasses import replace

import pytest
import torch

from selvla.eval.protocol import ServerError
from selvla.eval.remote import PolicyClient, RemotePolicy, evaluate_remote
from selvla.eval.rollout import RolloutConfig, rollout_task
from selvla.model import Policy
from selvla.serve import PolicyServer, ServeSettings, server_metadata


class Recorder:
    """Passes every call on and keeps each chunk it returned."""

    def __init__(self, policy):
        self.policy, self.chunks = policy, []

    def reset(self):
        self.policy.reset()

    def predict_action_chunk(self, obs):
        actions, weights = self.policy.predict_action_chunk(obs)
        self.chunks.append((actions.clone(), None if weights is None else weights.clone()))
        return actions, weights


@pytest.fixture
def served(tiny_run):
    policy = Policy.from_pretrained(tiny_run / "policy").eval()
    settings = ServeSettings(port=0, api_key="k")
    server = PolicyServer(policy, settings, server_metadata(policy, settings, run=tiny_run.name))
    with server.running() as url:
        yield policy, url


def rollout(policy, faults=()):
    from selvla.sim import get_task_spec, make_env

    spec = get_task_spec("battery_sorting")
    config = RolloutConfig(
        trials=1, execute_steps=2, max_steps=8, image_size=32, record_trials=0,
        timeline_trials=0, faults=faults, watchdog=bool(faults),
    )  # fmt: skip
    recorder = Recorder(policy)
    results, _ = rollout_task(
        recorder, "battery_sorting", config, make_env=make_env, max_steps=spec.max_steps,
        prompt=spec.prompt, progress=False,
    )  # fmt: skip
    return recorder.chunks, results


@pytest.mark.parametrize("faults", [(), ("thermal:blackout@0", "tactile:dropped@0.2")])
def test_remote_actions_equal_local_actions(served, faults):
    policy, url = served
    local_chunks, local = rollout(policy, faults)
    with PolicyClient(url, api_key="k") as client:
        remote_chunks, remote = rollout(RemotePolicy(client), faults)
    assert len(local_chunks) == len(remote_chunks) == 4
    for (a, w), (b, v) in zip(local_chunks, remote_chunks, strict=True):
        assert torch.equal(a, b) and torch.equal(w, v)
    assert local[0].subtask_success == remote[0].subtask_success
    assert local[0].watchdog_flags == remote[0].watchdog_flags
    if faults:
        assert local[0].watchdog_flags == {"thermal": 4}
        assert (remote_chunks[-1][1][0, 1:] == 0).all()  # thermal and tactile weights forced to 0


def test_remote_sampling_follows_the_served_noise_temperature(tiny_run):
    policy = Policy.from_pretrained(tiny_run / "policy").eval()
    policy.config = replace(policy.config, noise_temperature=0.5)
    settings = ServeSettings(port=0)
    server = PolicyServer(policy, settings, server_metadata(policy, settings))
    local_chunks, _ = rollout(policy)
    with server.running() as url, PolicyClient(url) as client:
        assert client.metadata.noise_temperature == 0.5
        remote_chunks, _ = rollout(RemotePolicy(client))
    for (a, _), (b, _) in zip(local_chunks, remote_chunks, strict=True):
        assert torch.equal(a, b)


def test_selvla_eval_server_writes_the_usual_results(served, tiny_run, tmp_path):
    from selvla.cli import main

    _, url = served
    argv = ["eval", "--server", url, "--api-key", "k", "--run", str(tiny_run),
            "--task", "battery_sorting", "--trials", "1", "--max-steps", "4", "--videos", "0",
            "--timelines", "0", "--out", str(tmp_path), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["meta"]["server"] == url
    assert results["meta"]["server_metadata"]["run"] == tiny_run.name
    assert results["tasks"]["battery_sorting"]["episodes"][0]["steps"] == 4


def test_remote_eval_refuses_training_seeds_and_a_wrong_key(served, tiny_run, tmp_path):
    from selvla.core.errors import InvalidValueError

    _, url = served
    with pytest.raises(InvalidValueError, match="training seeds"):
        evaluate_remote(url, "battery_sorting", out_dir=tmp_path, api_key="k",
                        run_dir=tiny_run, trials=1, seed_start=0)  # fmt: skip
    with pytest.raises(ServerError, match="401"):
        evaluate_remote(url, "battery_sorting", out_dir=tmp_path, api_key="nope", trials=1)


class FakeClient:
    """Answers every request with zeros, and keeps what was sent."""

    def __init__(self, metadata):
        self.metadata, self.sent = metadata, []

    def send(self, obs):
        self.sent.append(obs)

    def receive(self):
        import numpy as np

        return {"actions": np.zeros((4, 7), np.float32), "router_weights": None}


def test_remote_policy_sends_the_noise_local_inference_would_draw(served):
    from selvla.core.constants import OBS_STATE, TASK, image_key, image_mask_key

    policy, url = served
    with PolicyClient(url, api_key="k") as client:
        fake = FakeClient(client.metadata)
    obs = {image_key(v): torch.zeros(2, 32, 32, 3, dtype=torch.uint8) for v in policy.config.views}
    obs[image_mask_key("thermal")] = torch.tensor([True, False])
    obs[OBS_STATE], obs[TASK] = torch.zeros(2, 7), ["a", "b"]
    torch.manual_seed(7)
    actions, weights = RemotePolicy(fake).predict_action_chunk(obs)
    torch.manual_seed(7)
    expected = torch.randn(2, 4, 7) * policy.config.noise_temperature  # the recipe's 0.5
    assert actions.shape == (2, 4, 7) and weights is None
    for row, request in enumerate(fake.sent):
        assert torch.equal(torch.from_numpy(request["noise"]), expected[row])
    assert image_key("thermal") in fake.sent[0] and image_key("thermal") not in fake.sent[1]


def test_eval_needs_a_run_or_a_server(capsys):
    from selvla.cli import main

    assert main(["eval", "--trials", "1"]) == 2
    assert "--run is required (or --server" in capsys.readouterr().err
    assert main(["eval", "--server", "ws://127.0.0.1:9", "--trials", "1"]) == 2
    assert "--server needs --out" in capsys.readouterr().err
