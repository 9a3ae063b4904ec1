"""The policy server over a real socket on 127.0.0.1: round trip, health, API key, bad
requests, size limit, several clients at once."""

import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
import torch
import websockets
from serve_fakes import CountingPolicy, observation
from websockets.sync.client import connect

from selvla.core.constants import OBS_STATE, TASK, image_key, image_mask_key
from selvla.core.errors import InvalidValueError
from selvla.eval import protocol
from selvla.eval.protocol import ServerError
from selvla.eval.remote import PolicyClient
from selvla.serve import PolicyServer, ServeSettings, server_metadata


def local_chunk(policy, obs, noise, missing=()):
    """What local inference gives for one observation and noise [H, A]."""
    batch = {}
    for view in policy.config.views:
        pixels = obs.get(image_key(view), np.zeros_like(obs[image_key("wrist")]))
        batch[image_key(view)] = torch.from_numpy(pixels[None].copy())
        batch[image_mask_key(view)] = torch.tensor([view not in missing])
    batch[OBS_STATE] = torch.from_numpy(obs[OBS_STATE][None].copy())
    batch[TASK] = [obs[TASK]]
    actions, weights = policy.predict_action_chunk(batch, noise=torch.from_numpy(noise[None]))
    return actions[0].numpy(), weights[0].numpy()


def test_round_trip_equals_local_inference(start_server, tiny_policy):
    _, url = start_server()
    with PolicyClient(url) as client:
        meta = client.metadata
        assert meta.views == tiny_policy.config.views and meta.horizon == 4
        assert (meta.image_size, meta.action_dim, meta.fps) == (32, 7, 15)
        obs = observation(meta.image_size)
        noise = np.random.default_rng(1).normal(size=(4, 7)).astype(np.float32)
        reply = client.infer({**obs, protocol.NOISE: noise})
    actions, weights = local_chunk(tiny_policy, obs, noise)
    assert reply[protocol.ACTIONS].dtype == np.float32 and reply[protocol.ACTIONS].shape == (4, 7)
    np.testing.assert_array_equal(reply[protocol.ACTIONS], actions)
    np.testing.assert_array_equal(reply[protocol.ROUTER_WEIGHTS], weights)
    assert reply[protocol.SENSOR_MASK] == dict.fromkeys(meta.views, True)
    assert reply[protocol.WATCHDOG] == {}
    assert reply[protocol.SERVER_TIMING][protocol.INFER_MS] > 0


def test_an_absent_routed_view_is_a_missing_sensor(start_server, tiny_policy):
    _, url = start_server()
    obs = observation(32)
    del obs[image_key("thermal")]
    noise = np.zeros((4, 7), np.float32)
    with PolicyClient(url) as client:
        reply = client.infer({**obs, protocol.NOISE: noise})
    assert reply[protocol.SENSOR_MASK]["thermal"] is False
    actions, weights = local_chunk(tiny_policy, obs, noise, missing=("thermal",))
    np.testing.assert_array_equal(reply[protocol.ACTIONS], actions)
    assert weights[1] == 0 and reply[protocol.ROUTER_WEIGHTS][1] == 0  # forced to 0


def test_health_check_answers_200_without_a_key(start_server):
    _, url = start_server(api_key="secret")
    with urllib.request.urlopen(url.replace("ws://", "http://") + "/healthz", timeout=10) as r:
        assert r.status == 200 and r.read() == b"OK\n"


def test_api_key_is_enforced_at_the_handshake_without_touching_the_model(start_server):
    _, url = start_server(api_key="secret")
    before = CountingPolicy.calls
    for key in (None, "wrong"):
        with pytest.raises(ServerError, match="HTTP 401"):
            PolicyClient(url, api_key=key)
    with pytest.raises(websockets.InvalidStatus) as refused:
        connect(url, additional_headers={"Authorization": "Bearer secret"}, open_timeout=10)
    assert refused.value.response.status_code == 401
    assert CountingPolicy.calls == before
    with PolicyClient(url, api_key="secret") as client:
        assert client.infer(observation(32))[protocol.ACTIONS].shape == (4, 7)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda o: o.pop(image_key("wrist")), "lacks 'observation.images.wrist' (the anchor"),
        (lambda o: o.pop(OBS_STATE), "lacks 'observation.state'"),
        (lambda o: o.update(bogus=1), "unknown observation key 'bogus'"),
        (lambda o: o.update({"observation.image.thermal": 1}), "did you mean"),
        (
            lambda o: o.update({image_key("thermal"): np.zeros((32, 32, 3), np.float32)}),
            "'observation.images.thermal': expected uint8[32, 32, 3], got float32[32, 32, 3]",
        ),
        (
            lambda o: o.update({image_key("tactile"): np.zeros((16, 16, 3), np.uint8)}),
            "expected uint8[32, 32, 3], got uint8[16, 16, 3]",
        ),
        (lambda o: o[OBS_STATE].__setitem__(2, np.nan), "'observation.state' contains NaN"),
        (lambda o: o.update(task=3), "expected the prompt string"),
        (lambda o: o.update(noise=np.zeros((3, 7), np.float32)), "'noise': expected float[4, 7]"),
    ],
)
def test_a_bad_request_gets_a_clear_error_and_the_connection_survives(
    start_server, change, message
):
    _, url = start_server()
    obs = observation(32)
    change(obs)
    with PolicyClient(url) as client:
        with pytest.raises(ServerError, match=message.replace("[", r"\[").replace("(", r"\(")):
            client.infer(obs)
        assert client.infer(observation(32))[protocol.ACTIONS].shape == (4, 7)


def test_frames_that_are_not_requests_get_errors(start_server):
    _, url = start_server()
    with connect(url, open_timeout=10) as ws:
        ws.recv(timeout=10)  # metadata
        for frame, why in (("hello", "text frame"), (b"\xc1\x00", "not a msgpack message"),
                           (protocol.pack([1, 2]), "must be a map")):  # fmt: skip
            ws.send(frame)
            answer = ws.recv(timeout=10)
            assert isinstance(answer, str) and why in answer
        # An array whose dtype would need pickle is refused, never decoded.
        bad = {b"__ndarray__": True, b"data": b"", b"dtype": "|O", b"shape": [0]}
        ws.send(protocol.msgpack.packb({image_key("wrist"): bad}))
        assert "refused" in ws.recv(timeout=10)


def test_an_oversized_frame_closes_that_connection_only(start_server):
    _, url = start_server(max_message_bytes=50_000)
    with PolicyClient(url) as other:
        with connect(url, open_timeout=10) as ws:
            ws.recv(timeout=10)
            ws.send(b"\x00" * 60_000)
            with pytest.raises(websockets.ConnectionClosed) as closed:
                ws.recv(timeout=10)
            assert closed.value.rcvd.code == 1009  # message too big
        assert other.infer(observation(32))[protocol.ACTIONS].shape == (4, 7)


def test_two_clients_at_once_and_an_idle_one_blocks_nobody(start_server):
    server, url = start_server(max_batch=4)
    errors, replies = [], []

    def client(seed):
        try:
            with PolicyClient(url) as c:
                for i in range(5):
                    replies.append(c.infer(observation(32, seed=10 * seed + i)))
        except Exception as error:  # reported below
            errors.append(error)

    with connect(url, open_timeout=10):  # connected, never reads nor sends
        threads = [threading.Thread(target=client, args=(s,)) for s in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=60)
    assert not errors and len(replies) == 10
    assert server.requests >= 10
    assert all(r[protocol.SERVER_TIMING][protocol.BATCH_SIZE] in (1, 2) for r in replies)


def test_batched_requests_agree_with_local_inference(start_server, tiny_policy):
    _, url = start_server(max_batch=8)
    noise = np.random.default_rng(3).normal(size=(4, 7)).astype(np.float32)
    clients = [PolicyClient(url) for _ in range(3)]
    for i, c in enumerate(clients):  # all three queued before any answer is read
        c.send({**observation(32, seed=i), protocol.NOISE: noise})
    replies = [c.receive() for c in clients]
    for c in clients:
        c.close()
    for i, reply in enumerate(replies):
        actions, _ = local_chunk(tiny_policy, observation(32, seed=i), noise)
        np.testing.assert_allclose(reply[protocol.ACTIONS], actions, rtol=1e-5, atol=1e-5)


def test_the_watchdog_masks_a_black_view(start_server):
    _, url = start_server()
    obs = observation(32)
    obs[image_key("thermal")] = np.zeros((32, 32, 3), np.uint8)
    with PolicyClient(url) as client:
        reply = client.infer(obs)
    assert reply[protocol.WATCHDOG] == {"thermal": "black"}
    assert reply[protocol.SENSOR_MASK]["thermal"] is False
    assert reply[protocol.ROUTER_WEIGHTS][1] == 0


def test_a_slow_view_is_frozen_only_after_its_own_count(start_server):
    _, url = start_server(frozen_after=("thermal=2",))
    obs = observation(32)
    with PolicyClient(url) as client:
        replies = [client.infer(obs) for _ in range(3)]  # the same frames three times
    assert [r[protocol.WATCHDOG].get("thermal") for r in replies] == [None, None, "frozen"]
    # The other views keep the default: frozen at their first repeat.
    assert replies[1][protocol.WATCHDOG].get("wrist") == "frozen"


def test_frozen_after_is_checked_against_the_served_views(tiny_policy):
    settings = ServeSettings(port=0, frozen_after=("sonar=2",))
    with pytest.raises(InvalidValueError, match="reads only"):
        PolicyServer(tiny_policy, settings, server_metadata(tiny_policy, settings))
    with pytest.raises(InvalidValueError, match="turn on watchdog"):
        ServeSettings(port=0, watchdog=False, frozen_after=("thermal=2",))


def test_a_refused_connection_is_a_clear_error():
    with pytest.raises(ServerError, match="cannot connect"):
        PolicyClient("ws://127.0.0.1:9", timeout=5)


def test_openpi_client_connects_unchanged(start_server):
    openpi = pytest.importorskip("openpi_client.websocket_client_policy")
    _, url = start_server(api_key="secret")
    host, port = url.removeprefix("ws://").split(":")
    client = openpi.WebsocketClientPolicy(host, int(port), api_key="secret")
    assert client.get_server_metadata()["horizon"] == 4
    assert client.infer(observation(32))["actions"].shape == (4, 7)
    with pytest.raises(RuntimeError, match="unknown observation key"):
        client.infer({**observation(32), "bogus": 1})


def test_a_batch_window_gathers_requests_that_arrive_a_little_apart(start_server):
    _, url = start_server(max_batch=2, batch_window_ms=500)
    first, second = PolicyClient(url), PolicyClient(url)
    first.send(observation(32, seed=1))
    time.sleep(0.05)  # well inside the window
    second.send(observation(32, seed=2))
    replies = [first.receive(), second.receive()]
    first.close()
    second.close()
    assert [r[protocol.SERVER_TIMING][protocol.BATCH_SIZE] for r in replies] == [2, 2]


def test_a_previous_action_policy_requires_the_previous_action(start_server):
    from selvla.core.constants import OBS_PREVIOUS_ACTION
    from selvla.model import Policy, policy_config
    from selvla.model.profiling import synthetic_normalizer
    from selvla.serve import PolicyServer, ServeSettings, server_metadata

    config = policy_config("router_wrist_prompt", size="tiny", horizon=4, previous_action=True)
    policy = Policy(config, synthetic_normalizer()).eval()
    settings = ServeSettings(port=0)
    server = PolicyServer(policy, settings, server_metadata(policy, settings))
    with server.running() as url, PolicyClient(url) as client:
        assert client.metadata.previous_action
        with pytest.raises(ServerError, match=r"lacks 'observation\.previous_action'"):
            client.infer(observation(32))
        previous = np.zeros(7, np.float32)
        reply = client.infer({**observation(32), OBS_PREVIOUS_ACTION: previous})
        assert reply[protocol.ACTIONS].shape == (4, 7)
