"""Closed-loop evaluation: rollouts in vectorised sim envs, sub-task success with Wilson
intervals, router timelines, videos and reports.

Knows the policy only through `predict_action_chunk(obs) -> (actions, router_weights)` and
`reset()`, and the simulator only through `selvla.sim.make_env` / `get_task_spec`.
"""

from selvla.eval.wilson import wilson_interval

__all__ = ["wilson_interval"]
