"""The Gymnasium environment of the work cell, one class for every task.

Owns the control loop (15 Hz control, 510 Hz physics), action validation, the observation
(LeRobot style: `{"pixels": {view: uint8[H, W, 3]}, "agent_pos": float32[7]}`) and the `info`
dict (prompt, phase, oracle labels, sub-task success, and the hidden variable for the privileged
skill ceiling only); their keys are the `ENV_OBS_*` and `INFO_*` constants of
`selvla.core.constants`. Sub-task success is scored as on the real cell
(`TaskSpec.events`: an event latched when it happens, an outcome read now), and an episode
terminates once all are achieved. The gripper is binary (`robot.binary_gripper`: a command
≥ 0.5 closes it at full force) and the state reports the binary value. One `mujoco.Renderer`
is switched between RGB, segmentation (thermal) and depth (tactile) so a step with four views
stays cheap.

Knows nothing of datasets or policies. The scripted expert lives inside as the phase tracker
(`expert_action()` asks it for the expert's action); under another policy its phase is an
estimate (stages advance on time and on reaching the expert's goals). `INFO_WORLD_PHASE` is read
from the world state instead (`selvla.sim.world_phase`: no clock, no timeouts), for scoring a
learned policy.

Vector envs: use `AsyncVectorEnv(..., context="forkserver")` or "spawn" once the parent process
has rendered anything; a forked child inherits the parent's EGL context and hangs.
"""

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from selvla.core.constants import (
    ACTION_DIM,
    ENV_OBS_AGENT_POS,
    ENV_OBS_PIXELS,
    FPS,
    GRIPPER,
    INFO_GRASP_OFFSET,
    INFO_GRIPPER_CLOSED,
    INFO_GRIPPING,
    INFO_HIDDEN_VALUE,
    INFO_IS_SUCCESS,
    INFO_ORACLE_CAMERAS,
    INFO_PHASE,
    INFO_PHASE_INDEX,
    INFO_PHYSICS_DIVERGED,
    INFO_PLACES,
    INFO_PRIVILEGED_SIGNAL,
    INFO_PROGRESS,
    INFO_STAGE_INDEX,
    INFO_SUBTASK_SUCCESS,
    INFO_TASK,
    INFO_WORLD_ORACLE_CAMERAS,
    INFO_WORLD_PHASE,
    INFO_WORLD_PHASE_INDEX,
    PHASES,
    STATE_DIM,
    VIEWS,
)
from selvla.core.errors import InvalidValueError, check_name
from selvla.sim import robot, workcell
from selvla.sim.expert import ScriptedExpert
from selvla.sim.grasp_offset import GraspGoals
from selvla.sim.recovering_expert import RecoveringExpert
from selvla.sim.rgb import RGBCamera, RGBConfig
from selvla.sim.tactile import TactileConfig, TactileSensor
from selvla.sim.tasks import make_task
from selvla.sim.thermal import ThermalConfig, ThermalSensor
from selvla.sim.world_phase import WorldPhase

MIN_IMAGE_SIZE, MAX_IMAGE_SIZE = 16, 224
SETTLE_SECONDS = 0.1
"""Physics time after placing the objects, so that they rest before the first frame."""

RGB_VIEWS = ("wrist", "external")


def check_views(views: Any) -> tuple[str, ...]:
    """Validate a sequence of view names: known, no repeats. Returns them as a tuple."""
    if isinstance(views, str):
        raise InvalidValueError(f"views must be a sequence of names, got the string {views!r}")
    views = tuple(views)
    for view in views:
        check_name("view", view, VIEWS)
    if len(set(views)) != len(views):
        raise InvalidValueError(f"views must not repeat, got {views}")
    return views


def check_image_size(image_size: Any) -> int:
    if isinstance(image_size, bool) or not isinstance(image_size, int | np.integer):
        raise InvalidValueError(f"image_size must be an int, got {image_size!r}")
    if not MIN_IMAGE_SIZE <= image_size <= MAX_IMAGE_SIZE:
        raise InvalidValueError(
            f"image_size must lie in [{MIN_IMAGE_SIZE}, {MAX_IMAGE_SIZE}], got {image_size}"
        )
    return int(image_size)


_ACTION_NAMES = (*robot.ARM_JOINTS, "gripper")
_ACTION_LOW = np.array([*robot.ARM_RANGES[:, 0], 0.0])
_ACTION_HIGH = np.array([*robot.ARM_RANGES[:, 1], 1.0])


def check_action(action: Any) -> np.ndarray:
    """float64[7] from an action, or `InvalidValueError` naming the problem."""
    try:
        array = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InvalidValueError(f"action must be numeric, got {type(action).__name__}") from error
    if array.shape != (ACTION_DIM,):
        raise InvalidValueError(
            f"action must have shape ({ACTION_DIM},) = 6 target joint angles + gripper command, "
            f"got shape {array.shape}"
        )
    for i, value in enumerate(array):
        if np.isnan(value):
            raise InvalidValueError(f"action[{i}] ({_ACTION_NAMES[i]}) is NaN")
        if np.isinf(value):
            raise InvalidValueError(f"action[{i}] ({_ACTION_NAMES[i]}) is {value}")
    slack = 1e-6
    for i, value in enumerate(array):
        if not _ACTION_LOW[i] - slack <= value <= _ACTION_HIGH[i] + slack:
            unit = "" if i == 6 else " rad"
            raise InvalidValueError(
                f"action[{i}] ({_ACTION_NAMES[i]}) = {value:.4g} is out of range "
                f"[{_ACTION_LOW[i]:.4g}, {_ACTION_HIGH[i]:.4g}]{unit}"
            )
    return np.clip(array, _ACTION_LOW, _ACTION_HIGH)


EXPERTS = {"scripted": ScriptedExpert, "recovering": RecoveringExpert}
"""The experts an env can run (`WorkCellEnv(expert=...)`): the scripted one that the
demonstrations come from, and the one that reads the world and resumes from any state
(`selvla.sim.recovering_expert`). The first is the default everywhere."""


def _hidden_option(options: dict[str, Any] | None) -> int | None:
    """`reset(options={"hidden_value": 0 | 1})` forces the hidden variable (for probes/tests)."""
    if not options:
        return None
    unknown = sorted(set(options) - {"hidden_value"})
    if unknown:
        raise InvalidValueError(f"unknown reset options {unknown}; valid: ['hidden_value']")
    value = options.get("hidden_value")
    if value is None:
        return None
    if value not in (0, 1):
        raise InvalidValueError(f"reset option hidden_value must be 0 or 1, got {value!r}")
    return int(value)


class WorkCellEnv(gym.Env):
    """One task of the work cell.

    Args:
        task: a name of `TASK_NAMES`.
        image_size: square image resolution of every view, in [16, 224].
        views: which views to render (any subset of `VIEWS`; empty renders nothing).
        render_mode: None or "rgb_array" (the views side by side).
        max_steps: truncation horizon; defaults to the task's `max_steps`.
        thermal, tactile, rgb: sensor models (rgb: mount error, vibration, noise).
        expert: which expert `expert_action` runs and the phase annotation follows, a key of
            `EXPERTS`.
        grasp_settle: control steps that expert stands still at each grasp pose before closing
            (`ScriptedExpert`'s `grasp_settle`).
    """

    # gymnasium declares `metadata` an instance attribute; a ClassVar would contradict it.
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": FPS}  # noqa: RUF012

    def __init__(
        self,
        task: str = "battery_sorting",
        image_size: int = 64,
        views: tuple[str, ...] = VIEWS,
        render_mode: str | None = None,
        max_steps: int | None = None,
        thermal: ThermalConfig | None = None,
        tactile: TactileConfig | None = None,
        rgb: RGBConfig | None = None,
        expert: str = "scripted",
        grasp_settle: int = 0,
    ) -> None:
        check_name("expert", expert, EXPERTS)
        self.task = make_task(task)
        self.task_spec = self.task.spec
        self.image_size = check_image_size(image_size)
        self.views = check_views(views)
        if render_mode is not None:
            check_name("render_mode", render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self.max_steps = self.task_spec.max_steps if max_steps is None else int(max_steps)
        if self.max_steps <= 0:
            raise InvalidValueError(f"max_steps must be > 0, got {max_steps}")
        self.model = workcell.build_model(self.task.objects_xml(), self.task_spec.name)
        self.data = mujoco.MjData(self.model)
        self.task.bind(self.model)
        self.expert = EXPERTS[expert](self.task, grasp_settle=grasp_settle)
        self.world_phase = WorldPhase(self.task)
        self._rgb = {view: RGBCamera(self.model, view, rgb or RGBConfig()) for view in RGB_VIEWS}
        self.thermal = ThermalSensor(thermal or ThermalConfig())
        self.tactile = TactileSensor(tactile or TactileConfig())
        self._renderer: mujoco.Renderer | None = None
        self._pad_geom = self.model.geom("pad_left").id
        self._arm_qpos = np.array([self.model.joint(j).qposadr[0] for j in robot.ARM_JOINTS])
        self._finger_qpos = np.array([self.model.joint(j).qposadr[0] for j in robot.FINGER_JOINTS])
        size = self.image_size
        pixels: dict[str, gym.Space[Any]] = {
            view: gym.spaces.Box(0, 255, (size, size, 3), dtype=np.uint8) for view in self.views
        }
        self.observation_space = gym.spaces.Dict(
            {
                ENV_OBS_PIXELS: gym.spaces.Dict(pixels),
                ENV_OBS_AGENT_POS: gym.spaces.Box(-np.inf, np.inf, (STATE_DIM,), dtype=np.float32),
            }
        )
        self.action_space = gym.spaces.Box(
            _ACTION_LOW.astype(np.float32), _ACTION_HIGH.astype(np.float32), dtype=np.float32
        )
        self._gripper_command = 0.0
        self._grasp_goals = GraspGoals([])  # the episode's, from reset on
        self._steps = 0
        self._noise_rng = np.random.default_rng(0)
        self._last_pixels: dict[str, np.ndarray] = {}

    # --- gymnasium API -------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        # Layout and sensor noise draw from separate streams, so rendering fewer views never
        # changes the layout of a seed.
        layout_seed, noise_seed = self.np_random.integers(0, 2**63 - 1, size=2)
        layout_rng = np.random.default_rng(int(layout_seed))
        self._noise_rng = np.random.default_rng(int(noise_seed))
        for camera in self._rgb.values():
            camera.new_episode(self._noise_rng)
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        home = robot.HOME_QPOS + layout_rng.uniform(-0.03, 0.03, size=6)
        data.qpos[self._arm_qpos] = home
        data.qpos[self._finger_qpos] = robot.FINGER_OPEN
        data.ctrl[:6] = home
        data.ctrl[6:8] = robot.gripper_target(0.0)
        self.task.initialize_episode(model, data, layout_rng, hidden=_hidden_option(options))
        self._temperature = self.task.geom_temperature(model)
        mujoco.mj_forward(model, data)
        for _ in range(round(SETTLE_SECONDS / model.opt.timestep)):
            mujoco.mj_step(model, data)
        self.expert.reset(model, data)
        self._grasp_goals = GraspGoals(self.expert.stages)  # the plan the expert just built
        self.world_phase.reset(model, data)
        self._gripper_command = 0.0
        self._steps = 0
        self.task.reset_score()
        return self._observation(), self._info(self.task.score(model, data))

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        action = check_action(action)
        model, data = self.model, self.data
        data.ctrl[:6] = action[:6]
        self._gripper_command = robot.binary_gripper(action[GRIPPER])
        data.ctrl[6:8] = robot.gripper_target(self._gripper_command)
        for _ in range(workcell.SUBSTEPS):
            mujoco.mj_step(model, data)
        diverged = not np.isfinite(data.qpos).all() or bool(
            data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number
        )
        self.task.after_step(model, data)
        self.expert.observe(model, data)
        self.world_phase.observe(model, data, self._gripper_command)
        self._steps += 1
        # Events are latched, outcomes read now (TaskSpec.events): the episode ends once every
        # sub-task is achieved, as an evaluator on the real cell would stop it.
        success = self.task.score(model, data)
        terminated = all(success.values())
        truncated = self._steps >= self.max_steps or diverged
        reward = float(np.mean(list(success.values())))
        info = self._info(success)
        if diverged:
            info[INFO_PHYSICS_DIVERGED] = True
        return self._observation(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The views side by side, uint8[H, V·H, 3] (None without a render mode)."""
        if self.render_mode is None:
            return None
        pixels = self._last_pixels or self._render_views(VIEWS)
        return np.concatenate([pixels[view] for view in pixels], axis=1)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --- the expert ----------------------------------------------------------------------------
    def expert_action(self) -> np.ndarray:
        """float32[7]: what the scripted expert does now (it reads privileged state)."""
        return self.expert.action()

    @property
    def hidden_value(self) -> int:
        """The episode's hidden variable (privileged; for probes and tests, not policies)."""
        return self.task.hidden_value

    @property
    def privileged_signal(self) -> int:
        """The hidden variable as sensed now (`Task.privileged_signal`): the skill ceiling's
        input, as the step's info reports it."""
        return int(self.task.privileged_signal(self.model, self.data))

    # --- observation and info ------------------------------------------------------------------
    def _observation(self) -> dict[str, Any]:
        state = np.empty(STATE_DIM, dtype=np.float32)
        state[:6] = self.data.qpos[self._arm_qpos]
        # The binary command, not the measured opening: a measurement would leak the wire
        # diameter. The expert's demonstrations record the same 0 or 1.
        state[GRIPPER] = self._gripper_command
        self._last_pixels = self._render_views(self.views)
        return {ENV_OBS_PIXELS: dict(self._last_pixels), ENV_OBS_AGENT_POS: state}

    def _info(self, success: dict[str, bool]) -> dict[str, Any]:
        phase, world = self.expert.phase, self.world_phase.phase
        return {
            INFO_TASK: self.task_spec.prompt,
            INFO_PHASE: phase,
            INFO_PHASE_INDEX: PHASES.index(phase),
            INFO_STAGE_INDEX: self.expert.index,
            INFO_ORACLE_CAMERAS: self.task_spec.oracle_labels(phase),
            # The phase read from the world (closed-loop router agreement is scored on it).
            INFO_WORLD_PHASE: world,
            INFO_WORLD_PHASE_INDEX: PHASES.index(world),
            INFO_WORLD_ORACLE_CAMERAS: self.task_spec.oracle_labels(world),
            INFO_SUBTASK_SUCCESS: dict(success),
            INFO_IS_SUCCESS: all(success.values()),
            # Whether a close holds something (`selvla.eval.report.grasps`).
            INFO_GRIPPER_CLOSED: self._gripper_command > 0.5,
            INFO_GRIPPING: self.task.gripping(self.model, self.data),
            INFO_GRASP_OFFSET: self._grasp_goals.offset(self.model, self.data),
            INFO_PROGRESS: self.task.progress(self.model, self.data),
            INFO_PLACES: self.task.places(self.model, self.data),
            # Privileged: the episode's bit, and what the skill ceiling reads (`OBS_PRIVILEGED`).
            INFO_HIDDEN_VALUE: int(self.task.hidden_value),
            INFO_PRIVILEGED_SIGNAL: self.privileged_signal,
        }

    def _gel_in_contact(self) -> bool:
        """Whether any geom lies within the gel of the tactile pad (its margin contacts)."""
        contact = self.data.contact
        pad = self._pad_geom
        return bool(np.any((contact.geom1 == pad) | (contact.geom2 == pad)))

    def tactile_indentation(self) -> np.ndarray:
        """float32[H, W] indentation of the tactile gel now, in [0, 1] of its thickness
        (`TactileSensor.indentation`; zeros when nothing is within the gel): the field the
        tactile image shades, for measuring what that view can show."""
        if not self._gel_in_contact():
            return np.zeros((self.image_size, self.image_size), dtype=np.float32)
        return self.tactile.indentation(self._tactile_depth())

    def _ensure_renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            # Created lazily, in the process that renders (AsyncVectorEnv workers fork first).
            self._renderer = mujoco.Renderer(self.model, self.image_size, self.image_size)
            self._rgb_option = mujoco.MjvOption()
            self._rgb_option.geomgroup[robot.TACTILE_PAD_GROUP] = 1
            self._pad_option = mujoco.MjvOption()
            self._pad_option.geomgroup[robot.TACTILE_PAD_GROUP] = 0
        return self._renderer

    def _tactile_depth(self) -> np.ndarray:
        """float32[H, W] depth render (m) of the pad camera, the pad's own geoms hidden."""
        renderer = self._ensure_renderer()
        renderer.enable_depth_rendering()
        renderer.update_scene(self.data, camera=robot.TACTILE_CAMERA, scene_option=self._pad_option)
        depth = renderer.render()
        renderer.disable_depth_rendering()
        return depth

    def _render_views(self, views: tuple[str, ...]) -> dict[str, np.ndarray]:
        if not views:
            return {}
        renderer, data = self._ensure_renderer(), self.data
        out: dict[str, np.ndarray] = {}
        for view in views:
            if view in RGB_VIEWS:
                camera = self._rgb[view]
                saved = data.cam_xpos[camera.id].copy(), data.cam_xmat[camera.id].copy()
                camera.perturb(data, self._noise_rng)
                renderer.update_scene(data, camera=view, scene_option=self._rgb_option)
                data.cam_xpos[camera.id], data.cam_xmat[camera.id] = saved
                out[view] = camera.finish(renderer.render(), self._noise_rng)
            elif view == "thermal":
                renderer.enable_segmentation_rendering()
                renderer.update_scene(
                    data, camera=workcell.THERMAL_CAMERA, scene_option=self._rgb_option
                )
                segmentation = renderer.render()
                renderer.disable_segmentation_rendering()
                out[view] = self.thermal.image(segmentation, self._temperature, self._noise_rng)
            elif not self._gel_in_contact():
                out[view] = self.tactile.untouched(
                    self.image_size, self.image_size, self._noise_rng
                )
            else:
                out[view] = self.tactile.image(self._tactile_depth(), self._noise_rng)
        return out


def make_env(
    task: str, image_size: int = 64, views: tuple[str, ...] = VIEWS, **kwargs: Any
) -> WorkCellEnv:
    """A work-cell env for `task` (see `WorkCellEnv` for the keyword arguments)."""
    return WorkCellEnv(task, image_size=image_size, views=views, **kwargs)
