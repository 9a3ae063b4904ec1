"""The paired comparison of two policies on the same evaluation seeds."""

import json

import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from selvla.eval.paired import paired_difference


def test_mean_is_the_per_trial_difference_and_the_interval_brackets_it():
    rng = np.random.default_rng(1)
    theirs = {f"t/{i}": float(rng.integers(0, 2)) for i in range(200)}
    ours = {k: min(1.0, v + float(rng.random() < 0.2)) for k, v in theirs.items()}
    got = paired_difference(ours, theirs)
    expected = np.mean([ours[k] - theirs[k] for k in ours])
    assert got["mean"] == pytest.approx(expected) and got["trials"] == 200
    low, high = got["ci95"]
    assert low < expected < high
    assert low > 0  # a 0.2 · P(theirs = 0) ≈ 0.1 gain over 200 trials is clearly above 0
    # the same scores give exactly zero, however they vary across trials
    assert paired_difference(theirs, theirs) == {"mean": 0.0, "ci95": [0.0, 0.0], "trials": 200}


def test_pairing_requires_the_same_trials():
    with pytest.raises(InvalidValueError, match=r"not in both: \['t/2'\]"):
        paired_difference({"t/1": 1.0, "t/2": 0.0}, {"t/1": 0.0})
    with pytest.raises(InvalidValueError, match="at least one"):
        paired_difference({}, {})


def test_table1_pairs_every_preset_with_static_fusion_by_seed(tmp_path):
    from test_table1_outputs import _bench

    bench = _bench()

    class Folders:
        def eval_dir(self, preset, task):
            return tmp_path / preset / task

    def write(preset, successes):
        episodes = [
            {"seed": 100000 + i, "subtask_success": {"a": s, "b": False}}
            for i, s in enumerate(successes)
        ]
        (tmp_path / preset / "t").mkdir(parents=True)
        (tmp_path / preset / "t" / "results.json").write_text(
            json.dumps({"tasks": {"t": {"episodes": episodes}}})
        )

    write("static_multimodal", [True, False, False, False])
    write("router_wrist_prompt", [True, True, True, False])
    paired = bench.paired_vs_static(Folders(), ["static_multimodal", "router_wrist_prompt"], ("t",))
    assert list(paired) == ["router_wrist_prompt"]
    assert paired["router_wrist_prompt"]["mean"] == pytest.approx(0.25)  # 2 trials x 1/2 of 4
    assert bench.paired_vs_static(Folders(), ["router_wrist_prompt"], ("t",)) == {}
