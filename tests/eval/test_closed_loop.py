"""One closed-loop episode step by step: what the caller edits is what the policy sees."""

import numpy as np

from selvla.core.constants import ENV_OBS_PIXELS, INFO_SUBTASK_SUCCESS
from selvla.eval.closed_loop import ClosedLoop
from selvla.model import Policy
from selvla.sim import make_env
from selvla.train.run_folder import policy_dir


def test_an_edited_observation_is_what_the_policy_reads(tiny_run):
    policy = Policy.from_pretrained(policy_dir(tiny_run)).eval()
    seen = []
    predict = policy.predict_action_chunk

    def spy(batch, *args, **kwargs):
        seen.append(batch)
        return predict(batch, *args, **kwargs)

    policy.predict_action_chunk = spy  # type: ignore[method-assign]
    env = make_env("wire_selection", image_size=32, views=policy.config.views)
    loop = ClosedLoop(policy, env, seed=300_000, max_steps=4)
    try:
        for step in loop.steps():
            loop.obs[ENV_OBS_PIXELS]["tactile"][:] = step
    finally:
        env.close()
    assert loop.length == 4 and len(seen) == 4  # temporal ensembling: a query every step
    for step, batch in enumerate(seen):
        tactile = next(v for k, v in batch.items() if k.endswith("tactile"))
        assert np.all(np.asarray(tactile) == step)
    assert set(loop.info[INFO_SUBTASK_SUCCESS]) == {"left_wire_in_its_bin", "right_wire_in_its_bin"}
