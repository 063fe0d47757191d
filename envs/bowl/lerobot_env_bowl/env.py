"""The bowl-placing task as a gymnasium env: hold an apple, put it in the bowl the instruction names."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede `import mujoco`; headless by default

import gymnasium as gym
import mujoco
import numpy as np

from lerobot_env_bowl import scene
from lerobot_env_bowl.anomalies import AnomalySchedule, SceneContext
from lerobot_env_bowl.configuration_bowl import GYM_TASK
from lerobot_env_bowl.constants import (
    ACTION_DIM,
    BOWL_COLOURS,
    CAMERAS,
    GRIPPER_OPEN_THRESHOLD,
    MAX_ROTATION_PER_STEP,
    MAX_TRANSLATION_PER_STEP,
    STATE_DIM,
)

TRAIN_PHRASINGS = (
    "Put the apple in the {colour} bowl.",
    "Place the apple into the {colour} bowl.",
    "Drop the apple in the {colour} bowl.",
    "Move the apple to the {colour} bowl and release it.",
)
# Never used for training data: they measure whether a policy generalises across phrasings.
HELDOUT_PHRASINGS = (
    "Could you set the apple inside the {colour} bowl?",
    "The apple belongs in the {colour} bowl.",
)

# Grip-frame orientation with the fingers pointing down and the palm facing forward (+x): the zero of
# the reported orientation, so roll/pitch/yaw stay near 0 instead of wrapping at +-pi.
R_DOWN = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])
HOME_QPOS = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785])
APPLE_IN_LINK7 = np.array([0.0, 0.0, 0.212])  # apple centre between the finger pads


@dataclass
class Workspace:
    """Where the grip site may go; actions that would leave it are clipped at its faces."""

    low: tuple[float, float, float] = (0.20, -0.40, 0.035)
    high: tuple[float, float, float] = (0.75, 0.40, 0.55)


def _euler_xyz(R: np.ndarray) -> np.ndarray:
    """XYZ (roll, pitch, yaw) angles of a rotation matrix, R = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = math.asin(-max(-1.0, min(1.0, R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def _rot_xyz(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _mat2quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).flatten())
    return q


class BowlEnv(gym.Env):
    """Franka Panda holding an apple above a table with a red, a green and a blue bowl.

    Action: (dx, dy, dz, droll, dpitch, dyaw, gripper) per control step, a relative end-effector motion
    in the world frame (metres, radians), clipped to +-0.03 m and +-0.15 rad; gripper >= 0.5 releases.
    Observation: `pixels` = {"wrist", "scene"} uint8 HWC and `agent_pos` (see constants.STATE_NAMES).
    The episode ends when the apple rests in the named bowl (success) or anywhere else (failure).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        image_size: int = 128,
        control_hz: int = 10,
        render_mode: str | None = "rgb_array",
        render_size: int = 256,
        anomalies: str | list | None = None,
        phrasings: str = "train",
        start_low: tuple[float, float, float] = (0.24, -0.22, 0.20),
        start_high: tuple[float, float, float] = (0.48, 0.22, 0.36),
        start_yaw_range: float = 0.25,
        target_colour: str | None = None,
    ):
        if phrasings not in ("train", "heldout"):
            raise ValueError(f"phrasings must be 'train' or 'heldout', got {phrasings!r}")
        if target_colour is not None and target_colour not in BOWL_COLOURS:
            raise ValueError(f"target_colour must be one of {BOWL_COLOURS} or None, got {target_colour!r}")
        # A fixed target (a single-task scene) for policies without a language input, e.g. LeRobot's ACT.
        self.fixed_target_colour = target_colour
        self.image_size = image_size
        self.control_hz = control_hz
        self.render_mode = render_mode
        self.render_size = render_size
        self.phrasings = TRAIN_PHRASINGS if phrasings == "train" else HELDOUT_PHRASINGS
        self.start_low, self.start_high = np.array(start_low), np.array(start_high)
        self.start_yaw_range = start_yaw_range
        self.workspace = Workspace()
        self.metadata = {**self.metadata, "render_fps": control_hz}

        self.model = scene.build_model()
        self.data = mujoco.MjData(self.model)
        self.n_substeps = max(1, round(1.0 / (control_hz * self.model.opt.timestep)))
        self._ids()
        self.schedule = AnomalySchedule.from_spec(anomalies)

        img = gym.spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
        self.observation_space = gym.spaces.Dict(
            {
                "pixels": gym.spaces.Dict({cam: img for cam in CAMERAS}),
                "agent_pos": gym.spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
            }
        )
        rot, trans = MAX_ROTATION_PER_STEP, MAX_TRANSLATION_PER_STEP
        self.action_space = gym.spaces.Box(
            low=np.array([-trans] * 3 + [-rot] * 3 + [0.0], np.float32),
            high=np.array([trans] * 3 + [rot] * 3 + [1.0], np.float32),
        )
        self._renderer: mujoco.Renderer | None = None  # created at first reset: safe in forked workers
        self._video_renderer: mujoco.Renderer | None = None
        self._settled_state: np.ndarray | None = None
        self._settled_grasp: np.ndarray | None = None  # the grasp weld's eq_data in that state
        # What lerobot-eval reads from every sub-env, by `env.call`/`get_attr`: `task` names the task and
        # `task_description` is the episode's instruction (LeRobot's LIBERO and Meta-World envs do the
        # same). A missing one kills an AsyncVectorEnv worker, so `--eval.batch_size>1` needs both.
        self.task = GYM_TASK
        self.task_description = ""
        self.target_colour = BOWL_COLOURS[0]

    # ----------------------------------------------------------------------------------------- setup
    def _ids(self) -> None:
        m = self.model
        self._grip_site = m.site("grip").id
        self._link7 = m.body("panda0_link7").id
        self._apple_body = m.body("apple").id
        self._apple_qpos = m.jnt_qposadr[m.joint("apple_free").id]
        self._apple_dof = m.jnt_dofadr[m.joint("apple_free").id]
        self._grasp_eq = m.equality("apple_grasp").id
        self._ee_eq = m.equality("ee_weld").id
        self._mocap = {name: m.body_mocapid[m.body(name).id] for name in
                       ["ee_target", "bowl_cover", "distractor", "obstruction"] + [f"bowl_{c}" for c in BOWL_COLOURS]}
        self._arm_qpos = np.array([m.jnt_qposadr[m.joint(f"robot:panda0_joint{i}").id] for i in range(1, 8)])
        self._finger_qpos = np.array([m.jnt_qposadr[m.joint(f"robot:panda0_finger_joint{i}").id] for i in (1, 2)])
        # Weld the grip frame onto the mocap target: link7 sits 0.2 m behind it, rotated 45 deg about z.
        self.model.eq_data[self._ee_eq, 3:6] = [0, 0, -0.2]
        self.model.eq_data[self._ee_eq, 6:10] = [math.cos(math.pi / 8), 0, 0, math.sin(math.pi / 8)]
        self._sun_diffuse = m.light_diffuse.copy()
        self._headlight = (m.vis.headlight.ambient.copy(), m.vis.headlight.diffuse.copy())

    def _ensure_renderer(self) -> None:
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.image_size, self.image_size)

    def _settle_home(self) -> np.ndarray:
        """Once per env: arm at home, gripper pointing down, apple in hand. Reset restores this state."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._arm_qpos] = HOME_QPOS
        d.qpos[self._finger_qpos] = scene.FINGER_HOLD
        d.ctrl[:] = scene.FINGER_HOLD
        d.mocap_pos[self._mocap["ee_target"]] = [0.36, 0.0, 0.30]
        d.mocap_quat[self._mocap["ee_target"]] = _mat2quat(R_DOWN)
        for name in ("bowl_cover", "distractor", "obstruction", *(f"bowl_{c}" for c in BOWL_COLOURS)):
            d.mocap_pos[self._mocap[name]] = scene.PARKED_POS
        d.eq_active[self._grasp_eq] = 0
        for _ in range(1500):
            self._hold_apple_kinematically()
            mujoco.mj_step(m, d)
        self._activate_grasp()
        state = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self._settled_grasp = m.eq_data[self._grasp_eq].copy()
        return state

    def _hold_apple_kinematically(self) -> None:
        d = self.data
        R7 = d.xmat[self._link7].reshape(3, 3)
        d.qpos[self._apple_qpos:self._apple_qpos + 3] = d.xpos[self._link7] + R7 @ APPLE_IN_LINK7
        d.qpos[self._apple_qpos + 3:self._apple_qpos + 7] = [1, 0, 0, 0]
        d.qvel[self._apple_dof:self._apple_dof + 6] = 0
        mujoco.mj_forward(self.model, d)

    def _activate_grasp(self) -> None:
        """Weld the apple to link7 at its current relative pose (a grasp that cannot slip)."""
        m, d = self.model, self.data
        R7 = d.xmat[self._link7].reshape(3, 3)
        rel_pos = R7.T @ (d.xpos[self._apple_body] - d.xpos[self._link7])
        q7_inv = np.zeros(4)
        mujoco.mju_negQuat(q7_inv, d.xquat[self._link7])
        rel_quat = np.zeros(4)
        mujoco.mju_mulQuat(rel_quat, q7_inv, d.xquat[self._apple_body])
        m.eq_data[self._grasp_eq, 3:6] = rel_pos
        m.eq_data[self._grasp_eq, 6:10] = rel_quat
        d.eq_active[self._grasp_eq] = 1

    # ------------------------------------------------------------------------------------- accessors
    @property
    def grip_pos(self) -> np.ndarray:
        return self.data.site_xpos[self._grip_site].copy()

    @property
    def apple_pos(self) -> np.ndarray:
        return self.data.xpos[self._apple_body].copy()

    @property
    def holding(self) -> bool:
        return bool(self.data.eq_active[self._grasp_eq])

    def bowl_pos(self, colour: str) -> np.ndarray:
        return self.data.mocap_pos[self._mocap[f"bowl_{colour}"]].copy()

    @property
    def target_bowl_pos(self) -> np.ndarray:
        return self.bowl_pos(self.target_colour)

    def _scene_context(self) -> SceneContext:
        return SceneContext(
            model=self.model, data=self.data, mocap=self._mocap, target_colour=self.target_colour,
            bowl_layout=self.bowl_layout, sun_diffuse=self._sun_diffuse, headlight=self._headlight,
            time_s=self.elapsed_s, camera_id=self.model.camera("wrist").id, dt=1.0 / self.control_hz,
            grip_pos=self.grip_pos,
        )

    # ------------------------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._ensure_renderer()
        if self.schedule.current is not None:  # the last episode's scene and layout, still in place
            self.schedule.end_episode(self._scene_context())
        if self._settled_state is None:
            self._settled_state = self._settle_home()
        m, d = self.model, self.data
        mujoco.mj_setState(m, d, self._settled_state, mujoco.mjtState.mjSTATE_INTEGRATION)
        # The grasp weld's relative pose lives in the model, which mj_setState leaves alone: a re-grasp
        # of a dropped apple would otherwise hold every later episode's apple where that one was caught.
        m.eq_data[self._grasp_eq] = self._settled_grasp
        mujoco.mj_forward(m, d)
        rng = self.np_random

        self.target_colour = BOWL_COLOURS[rng.integers(len(BOWL_COLOURS))]
        phrasing = self.phrasings[rng.integers(len(self.phrasings))]
        override = (options or {}).get("target_colour") or self.fixed_target_colour
        if override:  # same scene, another instruction (rng stream unchanged)
            if override not in BOWL_COLOURS:
                raise ValueError(f"target_colour must be one of {BOWL_COLOURS}, got {override!r}")
            self.target_colour = override
        self.task_description = phrasing.format(colour=self.target_colour)
        self.bowl_layout = self._sample_bowl_layout(rng)
        for colour, pos in self.bowl_layout.items():
            d.mocap_pos[self._mocap[f"bowl_{colour}"]] = pos
            d.mocap_quat[self._mocap[f"bowl_{colour}"]] = [1, 0, 0, 0]

        start = options.get("start_pos") if options else None  # options: start_pos, target_colour
        start_pos = np.asarray(start, float) if start is not None else rng.uniform(self.start_low, self.start_high)
        start_yaw = rng.uniform(-self.start_yaw_range, self.start_yaw_range)
        self._move_to_start(start_pos, start_yaw)
        self.start_pos, self.start_yaw = start_pos, start_yaw

        self.elapsed_steps = 0
        self._rest_steps = 0
        self._outcome: str | None = None
        self.schedule.reset(rng, self._scene_context())
        # Mocap bodies an at-start injector just moved render where mj_forward last put them: update
        # the kinematics, or the first frame shows the scene before the anomaly its label reports.
        mujoco.mj_forward(m, d)
        obs = self._observation()
        return obs, self._info()

    def _sample_bowl_layout(self, rng) -> dict[str, np.ndarray]:
        """Three non-overlapping bowls in the arm's reach; rejection sampling with a fixed budget."""
        for _ in range(1000):
            xy = rng.uniform(scene.BOWL_REGION_LOW, scene.BOWL_REGION_HIGH, size=(3, 2))
            gaps = [np.linalg.norm(xy[i] - xy[j]) for i in range(3) for j in range(i + 1, 3)]
            if min(gaps) >= scene.BOWL_MIN_GAP:
                return {c: np.array([*xy[i], scene.TABLE_TOP_Z]) for i, c in enumerate(BOWL_COLOURS)}
        raise RuntimeError("could not place three non-overlapping bowls; widen the bowl region")

    def _move_to_start(self, start_pos: np.ndarray, start_yaw: float) -> None:
        """Glide the mocap target from home to the start pose, the apple held by the weld."""
        m, d = self.model, self.data
        mid = self._mocap["ee_target"]
        p0 = d.mocap_pos[mid].copy()
        target_R = _rot_xyz(0, 0, start_yaw) @ R_DOWN
        n_glide = 200
        for i in range(n_glide + 100):
            alpha = min(1.0, (i + 1) / n_glide)
            d.mocap_pos[mid] = (1 - alpha) * p0 + alpha * start_pos
            d.mocap_quat[mid] = _mat2quat(_rot_xyz(0, 0, alpha * start_yaw) @ R_DOWN)
            mujoco.mj_step(m, d)
        d.mocap_quat[mid] = _mat2quat(target_R)
        d.qvel[:] = 0
        d.time = 0.0
        mujoco.mj_forward(m, d)

    @property
    def elapsed_s(self) -> float:
        return self.elapsed_steps / self.control_hz

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (ACTION_DIM,):
            raise ValueError(f"BowlEnv.step expects an action of shape ({ACTION_DIM},), got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"BowlEnv.step got a non-finite action {action.tolist()}; refusing to move the arm")
        action = np.clip(action, self.action_space.low, self.action_space.high)
        self._apply_motion(action[:3], action[3:6])
        self._apply_gripper(action[6])

        self.elapsed_steps += 1
        ctx = self._scene_context()
        self.schedule.apply_scene(ctx)
        for _ in range(self.n_substeps):
            mujoco.mj_step(self.model, self.data)
        obs = self._observation()
        self._update_outcome()
        success = self._outcome == "success"
        terminated = self._outcome is not None
        return obs, float(success), terminated, False, self._info()

    def _apply_motion(self, dpos: np.ndarray, drot: np.ndarray) -> None:
        d = self.data
        mid = self._mocap["ee_target"]
        # Accumulate on the commanded target, but never let it run more than 5 cm ahead of the hand
        # (e.g. pressed against a bowl): the arm would otherwise lunge when the obstacle goes away.
        target = d.mocap_pos[mid] + dpos
        lag = target - self.grip_pos
        if np.linalg.norm(lag) > 0.05:
            target = self.grip_pos + lag * (0.05 / np.linalg.norm(lag))
        d.mocap_pos[mid] = np.clip(target, self.workspace.low, self.workspace.high)
        if np.any(drot):
            R_rel = R_DOWN.T @ _quat2mat(d.mocap_quat[mid])
            rel = _euler_xyz(R_rel) + drot
            rel = np.clip(rel, [-0.6, -0.6, -1.5], [0.6, 0.6, 1.5])
            d.mocap_quat[mid] = _mat2quat(R_DOWN @ _rot_xyz(*rel))

    def _apply_gripper(self, command: float) -> None:
        d = self.data
        if command >= GRIPPER_OPEN_THRESHOLD:
            d.eq_active[self._grasp_eq] = 0
            d.ctrl[:] = scene.FINGER_OPEN
            return
        if not self.holding and np.linalg.norm(self.apple_pos - self.grip_pos) < 0.02:
            self._activate_grasp()
        d.ctrl[:] = scene.FINGER_HOLD if self.holding else 0.0

    def _update_outcome(self) -> None:
        if self.holding:
            self._rest_steps = 0
            return
        apple = self.apple_pos
        if apple[2] < scene.TABLE_TOP_Z - 0.2:
            self._outcome = "fell_off_table"
            return
        speed = np.linalg.norm(self.data.qvel[self._apple_dof:self._apple_dof + 3])
        self._rest_steps = self._rest_steps + 1 if speed < 0.02 else 0
        if self._rest_steps < 3:
            return
        self._outcome = "table"
        for colour in BOWL_COLOURS:
            bowl = self.bowl_pos(colour)
            upright_on_table = (abs(bowl[2] - scene.TABLE_TOP_Z) < 0.01
                                and self.data.mocap_quat[self._mocap[f"bowl_{colour}"]][0] > 0.9)
            inside = (upright_on_table and np.linalg.norm(apple[:2] - bowl[:2]) < scene.BOWL_RIM_RADIUS
                      and apple[2] < bowl[2] + scene.BOWL_HEIGHT)
            if inside:
                self._outcome = "success" if colour == self.target_colour else "wrong_bowl"

    def _state(self) -> np.ndarray:
        d = self.data
        R = d.site_xmat[self._grip_site].reshape(3, 3)
        finger_gap = float(d.qpos[self._finger_qpos].sum())
        return np.concatenate(
            [self.grip_pos, _euler_xyz(R_DOWN.T @ R), [finger_gap], d.qpos[self._arm_qpos]]
        ).astype(np.float32)

    def _render_camera(self, camera: str) -> np.ndarray:
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render()

    def _observation(self) -> dict:
        pixels = {cam: self._render_camera(cam) for cam in CAMERAS}
        pixels = self.schedule.apply_images(pixels, self._scene_context(), self.np_random)
        return {"pixels": pixels, "agent_pos": self._state()}

    def _info(self) -> dict:
        label = self.schedule.active_label(self.elapsed_s)
        return {
            "is_success": self._outcome == "success",
            "outcome": self._outcome or "",
            "anomaly": label is not None,
            "anomaly_type": label or "",
            "task": self.task_description,
        }

    def anomaly_masks(self) -> dict[str, np.ndarray] | None:
        """Per-camera bool (H, W) masks of the active anomaly's pixels in the last observation: all False
        while none is active; None while the active injector does not know its pixels (`masks`). Scene
        objects are read off a segmentation render of the same state, exact for what each camera sees
        (an arm in front of the lid hides that part of it)."""
        hw = (self.image_size, self.image_size)
        if self.schedule.active_label(self.elapsed_s) is None:
            return {cam: np.zeros(hw, bool) for cam in CAMERAS}
        return self.schedule.current.masks(self._scene_context(), CAMERAS, hw, self._segment)

    def _segment(self, camera: str) -> np.ndarray:
        """Root body id of every pixel of `camera`'s view (-1: no geom)."""
        self._renderer.enable_segmentation_rendering()
        try:
            self._renderer.update_scene(self.data, camera=camera)
            ids, types = np.moveaxis(self._renderer.render(), -1, 0)
        finally:
            self._renderer.disable_segmentation_rendering()
        geom = (types == mujoco.mjtObj.mjOBJ_GEOM) & (ids >= 0)
        out = np.full(ids.shape, -1, np.int64)
        out[geom] = self.model.body_rootid[self.model.geom_bodyid[ids[geom]]]
        return out

    def render(self):
        if self._video_renderer is None:
            self._video_renderer = mujoco.Renderer(self.model, self.render_size, self.render_size)
        self._video_renderer.update_scene(self.data, camera="scene")
        return self._video_renderer.render()

    def close(self):
        for attr in ("_renderer", "_video_renderer"):
            renderer = getattr(self, attr)
            if renderer is not None:
                renderer.close()
                setattr(self, attr, None)


def _quat2mat(q: np.ndarray) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)
