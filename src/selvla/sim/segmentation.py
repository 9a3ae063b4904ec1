"""The wrist view's segmentation: which geom each pixel shows, and which scene region it is.

Owns the task-relevant regions of each task (the objects to handle, the valve handle, the
button, the destinations, the gripper's fingers) as MuJoCo body names, and a segmentation render
of the wrist camera at the pose the RGB render uses: the episode's mount error is applied, the
per-frame vibration (0.25° per axis, a fraction of a pixel at 64 px) is not, since its draw
belongs to the env's noise stream and must not be consumed here. The render has its own
`mujoco.Renderer`, so it leaves the env's renderer, noise streams and observations untouched.

Knows nothing of policies or saliency; `selvla.eval.attention` measures maps against these masks.
"""

import copy
import dataclasses

import mujoco
import numpy as np

from selvla.core.errors import check_name
from selvla.sim import robot
from selvla.sim.env import WorkCellEnv
from selvla.sim.tasks.battery_sorting import BATTERIES
from selvla.sim.tasks.valve_operation import VALVES
from selvla.sim.tasks.wire_selection import WIRES

GRIPPER = "gripper"
"""The region of the fingers (and their tactile pads): where the gripper meets an object."""

REGIONS: dict[str, dict[str, tuple[str, ...]]] = {
    "battery_sorting": {"batteries": BATTERIES, "destination": ("conveyor", "bin")},
    "wire_selection": {"wires": WIRES, "destination": ("front_bin", "rear_bin")},
    "valve_operation": {
        "valve": VALVES,
        "handle": tuple(f"{name}_lever" for name in VALVES),
        "button": ("button", "button_cap"),
    },
}
"""Task → region → the bodies whose own geoms make it (a child body is its own region)."""

OBJECT_REGIONS: dict[str, tuple[str, ...]] = {
    "battery_sorting": ("batteries",),
    "wire_selection": ("wires",),
    "valve_operation": ("valve", "handle", "button"),
}
"""The regions a task's expert handles or presses (its target objects): the task-relevant
geometry, with the gripper–object contact region that `selvla.eval.attention` derives."""

GRIPPER_BODIES = ("finger_left", "finger_right")

NO_GEOM = -1
"""Segmentation id of a pixel that shows no geom (the sky behind the scene)."""


def region_geoms(model: mujoco.MjModel, task: str) -> dict[str, np.ndarray]:
    """Region name → int64 ids of its geoms, for `task`'s regions and the gripper."""
    check_name("task", task, REGIONS)
    bodies = {**REGIONS[task], GRIPPER: GRIPPER_BODIES}
    out = {}
    for region, names in bodies.items():
        ids = {model.body(name).id for name in names}
        out[region] = np.flatnonzero(np.isin(model.geom_bodyid, list(ids))).astype(np.int64)
    return out


class WristSegmentation:
    """Renders the geom id of every wrist-view pixel of an env, int32[S, S] (`NO_GEOM` where
    no geom is seen), at the env's image size."""

    def __init__(self, env: WorkCellEnv) -> None:
        self.env = env
        self.camera_id = env.model.camera(robot.WRIST_CAMERA).id
        self.option = mujoco.MjvOption()
        self.option.geomgroup[robot.TACTILE_PAD_GROUP] = 1  # as the RGB render shows the pads
        self._renderer: mujoco.Renderer | None = None

    def render(self) -> np.ndarray:
        env, data = self.env, self.env.data
        if self._renderer is None:
            self._renderer = mujoco.Renderer(env.model, env.image_size, env.image_size)
            self._renderer.enable_segmentation_rendering()
        saved = data.cam_xpos[self.camera_id].copy(), data.cam_xmat[self.camera_id].copy()
        self._apply_mount_error()
        self._renderer.update_scene(data, camera=robot.WRIST_CAMERA, scene_option=self.option)
        data.cam_xpos[self.camera_id], data.cam_xmat[self.camera_id] = saved
        segmentation = self._renderer.render()
        ids, types = segmentation[..., 0], segmentation[..., 1]
        return np.where(types == mujoco.mjtObj.mjOBJ_GEOM, ids, NO_GEOM).astype(np.int32)

    def _apply_mount_error(self) -> None:
        """Move the wrist camera of the env's data by the episode's mount error, no jitter."""
        camera = getattr(self.env, "_rgb", {}).get(robot.WRIST_CAMERA)
        if camera is None:  # an env without camera imperfections: the nominal pose
            return
        still = copy.copy(camera)
        still.config = dataclasses.replace(camera.config, jitter_deg=0.0)
        still.perturb(self.env.data, np.random.default_rng(0))  # a zero-σ draw: no jitter

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
