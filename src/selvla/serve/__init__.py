"""A policy server for a real robot: `selvla serve --run RUN`, openpi's websocket protocol.

The robot's computer runs openpi's `WebsocketClientPolicy` (or `selvla.eval.remote`) and sends
one observation per request; the server answers with an action chunk, the router's weights and
its timing. The protocol itself (encoding, keys, metadata) lives in `selvla.eval.protocol`, so
that the client in `selvla.eval` and this server share it. Serves the policy `selvla.model.policy.
load_policy` opens: SelVLA's own `Policy` or a routed pi0 (`selvla.model.pi0.Pi0Policy`).
"""

from selvla.serve.server import PolicyServer, ServeSettings, server_metadata

__all__ = ["PolicyServer", "ServeSettings", "server_metadata"]
