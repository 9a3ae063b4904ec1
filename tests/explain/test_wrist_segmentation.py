"""The wrist view's segmentation (`selvla.sim.segmentation`) lines up with the RGB wrist image
the policy sees, mount error included, and names every task's regions."""

import numpy as np
import pytest

from selvla.sim import TASK_NAMES, make_env
from selvla.sim.segmentation import (
    GRIPPER,
    OBJECT_REGIONS,
    REGIONS,
    WristSegmentation,
    region_geoms,
)


@pytest.mark.parametrize(("rgb_noise", "min_iou"), [(False, 0.88), (True, 0.8)])
def test_red_valve_parts_in_rgb_are_the_handle_and_button_in_the_segmentation(rgb_noise, min_iou):
    """The lever and the button cap are the only red geoms: red RGB pixels and their
    segmentation must coincide (the nominal camera pose, without the episode's mount error,
    gave an IoU of 0.37-0.54 on these seeds, this one 0.90-1.00; the per-frame vibration, not
    rendered here, costs a few points: 0.85-0.93)."""
    from selvla.sim.rgb import RGBConfig

    rgb = RGBConfig() if rgb_noise else RGBConfig(noise=0, jitter_deg=0)
    for seed in range(2):
        env = make_env("valve_operation", image_size=64, rgb=rgb)
        env.reset(seed=seed)
        segmentation = WristSegmentation(env)
        groups = region_geoms(env.model, "valve_operation")
        for _ in range(45):  # the expert reaches the lever: it fills part of the wrist view
            obs, *_ = env.step(env.expert_action())
        image = obs["pixels"]["wrist"].astype(float)
        red = (image[..., 0] > 1.8 * image[..., 1]) & (image[..., 0] > 1.8 * image[..., 2])
        red &= image[..., 0] > 60
        ids = segmentation.render()
        labelled = np.isin(ids, groups["handle"]) | np.isin(ids, groups["button"])
        assert labelled.sum() > 50
        iou = (red & labelled).sum() / (red | labelled).sum()
        assert iou > min_iou
        segmentation.close()
        env.close()


def test_every_task_names_its_regions_and_they_exist():
    for task in TASK_NAMES:
        env = make_env(task, image_size=16, views=())
        groups = region_geoms(env.model, task)
        assert set(groups) == {*REGIONS[task], GRIPPER}
        assert set(OBJECT_REGIONS[task]) <= set(groups)
        assert all(len(ids) > 0 for ids in groups.values())
        everything = np.concatenate(list(groups.values()))
        assert len(set(everything.tolist())) == len(everything), "regions do not overlap"
        env.close()
