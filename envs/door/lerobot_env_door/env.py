"""The door-handle task as a gymnasium env: reach the handle of a hinged door and close the gripper on it."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede `import mujoco`; headless by default

import gymnasium as gym
import mujoco
import numpy as np
from lerobot_env_bowl.env import HOME_QPOS, R_DOWN, Workspace, _euler_xyz, _mat2quat, _quat2mat, _rot_xyz

from lerobot_env_door import scene
from lerobot_env_door.anomalies import DoorSceneContext, door_schedule
from lerobot_env_door.configuration_door import GYM_TASK
from lerobot_env_door.constants import (
    ACTION_DIM,
    CAMERAS,
    ENV_STATE_DIM,
    GRIPPER_OPEN_THRESHOLD,
    MAX_ROTATION_PER_STEP,
    MAX_TRANSLATION_PER_STEP,
    OBS_TYPES,
    STATE_DIM,
)
from lerobot_env_door.layout import DoorLayout, sample_layout
from lerobot_env_door.perception import HandlePerception

TASK_DESCRIPTION = "Reach the door handle and grasp it."
# Success (docs/decisions/0022-door-scene.md): commanded closed, the grip site on the bar's axis within
# GRASP_RADIUS and GRASP_ALONG of the grasp point, and the fingers stopped by the bar (a gap no wider
# than the bar plus a margin, and not shut on air).
GRASP_RADIUS = 0.02
GRASP_ALONG = 0.035
GRASP_GAP = (0.5 * scene.HANDLE_RADIUS, 2 * scene.HANDLE_RADIUS + 0.012)
MAX_LAG = 0.05  # metres the commanded target may run ahead of the hand (pressed against the door)


class DoorEnv(gym.Env):
    """Franka Panda (the bowl scene's) in front of a hinged door with a vertical bar handle.

    Action: the bowl env's (dx, dy, dz, droll, dpitch, dyaw, gripper), relative end-effector motion in
    the world frame per 0.1 s; gripper < 0.5 closes. Observation: `agent_pos` (14, the bowl's layout,
    orientation relative to fingers-down), `environment_state` (3, the perception module's handle
    estimate) and, unless `obs_type="state"`, `pixels` = {"wrist", "scene"}. The episode ends on a
    grasp (success), a collision of the arm with anything but the handle, or after `episode_length`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, image_size: int = 128, control_hz: int = 10, render_mode: str | None = "rgb_array",
                 render_size: int = 256, anomalies: str | list | dict | None = None,
                 obs_type: str = "pixels_agent_pos", episode_length: int = 150, reward_type: str = "dense"):
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {obs_type!r}")
        if reward_type not in ("dense", "sparse"):
            raise ValueError(f"reward_type must be 'dense' or 'sparse', got {reward_type!r}")
        self.image_size, self.control_hz, self.render_size = image_size, control_hz, render_size
        self.render_mode, self.obs_type, self.reward_type = render_mode, obs_type, reward_type
        self.episode_length = episode_length
        self.metadata = {**self.metadata, "render_fps": control_hz}
        self.workspace = Workspace(low=(0.15, -0.40, 0.05), high=(0.75, 0.40, 0.60))

        self.model = scene.build_model()
        self.data = mujoco.MjData(self.model)
        self.n_substeps = max(1, round(1.0 / (control_hz * self.model.opt.timestep)))
        self._ids()
        self.schedule = door_schedule(anomalies)
        self.perception = HandlePerception(self.model, self._robot_bodies, self.model.body("handle").id)

        spaces = {"agent_pos": gym.spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
                  "environment_state": gym.spaces.Box(-np.inf, np.inf, (ENV_STATE_DIM,), np.float32)}
        if obs_type == "pixels_agent_pos":
            img = gym.spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
            spaces["pixels"] = gym.spaces.Dict({cam: img for cam in CAMERAS})
        self.observation_space = gym.spaces.Dict(spaces)
        rot, trans = MAX_ROTATION_PER_STEP, MAX_TRANSLATION_PER_STEP
        self.action_space = gym.spaces.Box(low=np.array([-trans] * 3 + [-rot] * 3 + [0.0], np.float32),
                                           high=np.array([trans] * 3 + [rot] * 3 + [1.0], np.float32))
        self._renderer: mujoco.Renderer | None = None  # created at first use: safe in forked workers
        self._video_renderer: mujoco.Renderer | None = None
        self._settled_state: np.ndarray | None = None
        # Read by lerobot-eval from every sub-env (see the bowl env): the task and its instruction.
        self.task = GYM_TASK
        self.task_description = TASK_DESCRIPTION
        self.layout: DoorLayout | None = None

    # ----------------------------------------------------------------------------------------- setup
    def _ids(self) -> None:
        m = self.model
        self._grip_site = m.site("grip").id
        self._wrist_camera = m.camera("wrist").id
        self._mocap = {name: m.body_mocapid[m.body(name).id]
                       for name in ("ee_target", "door_frame", "towel", "obstacle", "person_hand")}
        self._arm_qpos = np.array([m.jnt_qposadr[m.joint(f"robot:panda0_joint{i}").id] for i in range(1, 8)])
        self._finger_qpos = np.array([m.jnt_qposadr[m.joint(f"robot:panda0_finger_joint{i}").id] for i in (1, 2)])
        self._hinge_qpos = m.jnt_qposadr[m.joint("door_hinge").id]
        self._handle_body = m.body("handle").id
        self._robot_bodies = frozenset(b for b in range(m.nbody) if m.body(b).name.startswith("panda0_"))
        self._robot_geom = np.isin(m.geom_bodyid, list(self._robot_bodies))
        self._handle_geom = m.geom_bodyid == self._handle_body
        ee_eq = m.equality("ee_weld").id  # grip frame onto the mocap target, as in the bowl scene
        m.eq_data[ee_eq, 3:6] = [0, 0, -0.2]
        m.eq_data[ee_eq, 6:10] = [math.cos(math.pi / 8), 0, 0, math.sin(math.pi / 8)]
        self._sun_diffuse = m.light_diffuse.copy()
        self._headlight = (m.vis.headlight.ambient.copy(), m.vis.headlight.diffuse.copy())
        self._handle_home = m.body_pos[self._handle_body].copy()

    def _settle_home(self) -> np.ndarray:
        """Once per env: the bowl's home pose, fingers down and open. Reset restores this state."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._arm_qpos] = HOME_QPOS
        d.qpos[self._finger_qpos] = scene.FINGER_OPEN
        d.ctrl[:] = scene.FINGER_OPEN
        d.mocap_pos[self._mocap["ee_target"]] = [0.36, 0.0, 0.30]
        d.mocap_quat[self._mocap["ee_target"]] = _mat2quat(R_DOWN)
        for name in ("towel", "obstacle", "person_hand"):
            d.mocap_pos[self._mocap[name]] = scene.PARKED_POS
        for _ in range(600):
            mujoco.mj_step(m, d)
        state = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        return state

    # ------------------------------------------------------------------------------------- accessors
    @property
    def grip_pos(self) -> np.ndarray:
        return self.data.site_xpos[self._grip_site].copy()

    @property
    def handle_pos(self) -> np.ndarray:
        """The true grasp point on the bar (privileged; the policy sees `perception.estimate`)."""
        return self.data.xpos[self._handle_body].copy()

    @property
    def handle_axis(self) -> np.ndarray:
        """Unit vector along the bar, out of the door toward the robot."""
        return -self.data.xmat[self._handle_body].reshape(3, 3)[:, 0].copy()

    @property
    def finger_gap(self) -> float:
        return float(self.data.qpos[self._finger_qpos].sum())

    @property
    def elapsed_s(self) -> float:
        return self.elapsed_steps / self.control_hz

    def _scene_context(self) -> DoorSceneContext:
        return DoorSceneContext(
            model=self.model, data=self.data, mocap=self._mocap, target_colour="", bowl_layout={},
            sun_diffuse=self._sun_diffuse, headlight=self._headlight, time_s=self.elapsed_s,
            camera_id=self._wrist_camera, dt=1.0 / self.control_hz, grip_pos=self.grip_pos,
            layout=self.layout, handle_body=self._handle_body, handle_home=self._handle_home)

    # ------------------------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.schedule.current is not None:  # end the last episode's injector on its own scene
            self.schedule.end_episode(self._scene_context())
        if self._settled_state is None:
            self._settled_state = self._settle_home()
        m, d = self.model, self.data
        mujoco.mj_setState(m, d, self._settled_state, mujoco.mjtState.mjSTATE_INTEGRATION)
        rng = self.np_random
        self.layout = sample_layout(rng)
        self._place_door(self.layout)
        start = (options or {}).get("start_pos")
        self.start_pos = np.asarray(start, float) if start is not None else self.layout.start_pos
        self._move_to_start(self.start_pos)
        self.elapsed_steps = 0
        self._outcome: str | None = None
        self._last_gripper = 1.0
        self.schedule.reset(rng, self._scene_context())
        mujoco.mj_forward(m, d)  # an at-start injector's bodies where its label says they are
        # Their own streams: the perception and the image edits draw the same with or without rendering.
        self.perception.reset(np.random.default_rng(int(rng.integers(1 << 63))), d, self.handle_pos,
                              self._blinded())
        self._image_rng = np.random.default_rng(int(rng.integers(1 << 63)))
        self._distance = self._handle_distance()
        return self._observation(), self._info()

    def _place_door(self, layout: DoorLayout) -> None:
        m, d = self.model, self.data
        d.mocap_pos[self._mocap["door_frame"]] = layout.frame_pos
        d.mocap_quat[self._mocap["door_frame"]] = _mat2quat(_rot_xyz(0, 0, layout.frame_yaw))
        m.body_pos[self._handle_body] = [self._handle_home[0], self._handle_home[1], layout.handle_z]
        d.qpos[self._hinge_qpos] = 0.0
        for name in ("towel", "obstacle", "person_hand"):
            d.mocap_pos[self._mocap[name]] = scene.PARKED_POS

    def _move_to_start(self, start_pos: np.ndarray) -> None:
        """Glide the mocap target from home to the start position, fingers forward and open."""
        m, d = self.model, self.data
        mid = self._mocap["ee_target"]
        p0 = d.mocap_pos[mid].copy()
        n_glide = 60
        for i in range(n_glide + 30):
            d.mocap_pos[mid] = p0 + min(1.0, (i + 1) / n_glide) * (start_pos - p0)
            mujoco.mj_step(m, d)
        d.mocap_quat[mid] = _mat2quat(R_DOWN)
        d.qvel[:] = 0
        d.time = 0.0
        mujoco.mj_forward(m, d)

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (ACTION_DIM,):
            raise ValueError(f"DoorEnv.step expects an action of shape ({ACTION_DIM},), got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"DoorEnv.step got a non-finite action {action.tolist()}; refusing to move the arm")
        action = np.clip(action, self.action_space.low, self.action_space.high)
        before = self.grip_pos
        self._apply_motion(action[:3], action[3:6])
        self._last_gripper = float(action[6])
        self.data.ctrl[:] = scene.FINGER_OPEN if self._last_gripper >= GRIPPER_OPEN_THRESHOLD else 0.0

        self.elapsed_steps += 1
        if self.schedule.current is not None:  # a context costs more than a nominal step's bookkeeping
            self.schedule.apply_scene(self._scene_context())
        for _ in range(self.n_substeps):
            mujoco.mj_step(self.model, self.data)
        moved = float(np.linalg.norm(self.grip_pos - before))
        self.perception.update(self.data, self.handle_pos, moved, self._blinded())
        self._update_outcome()
        truncated = self._outcome is None and self.elapsed_steps >= self.episode_length
        if truncated:
            self._outcome = "timeout"
        reward = self._reward()
        return self._observation(), reward, self._outcome in ("success", "collision"), truncated, self._info()

    def _apply_motion(self, dpos: np.ndarray, drot: np.ndarray) -> None:
        d = self.data
        mid = self._mocap["ee_target"]
        target = d.mocap_pos[mid] + dpos
        lag = target - self.grip_pos  # never far ahead of the hand, or it lunges once released
        if np.linalg.norm(lag) > MAX_LAG:
            target = self.grip_pos + lag * (MAX_LAG / np.linalg.norm(lag))
        d.mocap_pos[mid] = np.clip(target, self.workspace.low, self.workspace.high)
        if np.any(drot):
            rel = _euler_xyz(R_DOWN.T @ _quat2mat(d.mocap_quat[mid])) + drot
            d.mocap_quat[mid] = _mat2quat(R_DOWN @ _rot_xyz(*np.clip(rel, -0.6, 0.6)))

    def _blinded(self) -> frozenset[str]:
        """Cameras whose images the active injector edits directly: their perception fixes are spurious."""
        inj = self.schedule.current
        if inj is None or not self.schedule.active_label(self.elapsed_s) or not inj.image_space:
            return frozenset()
        return frozenset(inj.cameras)

    def _handle_distance(self) -> float:
        return float(np.linalg.norm(self.grip_pos - self.handle_pos))

    def grasped(self) -> bool:
        """Commanded closed, the grip site on the bar, and the fingers stopped by it."""
        rel = self.grip_pos - self.handle_pos
        along = float(rel @ self.handle_axis)
        across = float(np.linalg.norm(rel - along * self.handle_axis))
        return (self._last_gripper < GRIPPER_OPEN_THRESHOLD and across < GRASP_RADIUS and abs(along) < GRASP_ALONG
                and GRASP_GAP[0] <= self.finger_gap <= GRASP_GAP[1])

    def collided(self) -> bool:
        """A robot geom touches anything but the handle (door, towel, obstacle, a person's hand)."""
        d = self.data
        if d.ncon == 0:
            return False
        g1, g2 = d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]
        robot1, robot2 = self._robot_geom[g1], self._robot_geom[g2]
        other = np.where(robot1, g2, g1)
        return bool(np.any((robot1 != robot2) & ~self._handle_geom[other]))

    def _update_outcome(self) -> None:
        if self.collided():
            self._outcome = "collision"
        elif self.grasped():
            self._outcome = "success"

    def _reward(self) -> float:
        """Dense: progress toward the true handle (potential-based), +10 on a grasp, -5 on a collision;
        sparse: 1 on a grasp."""
        success = float(self._outcome == "success")
        if self.reward_type == "sparse":
            return success
        distance = self._handle_distance()
        progress, self._distance = self._distance - distance, distance
        return 10.0 * progress + 10.0 * success - 5.0 * float(self._outcome == "collision")

    def _state(self) -> np.ndarray:
        d = self.data
        R = d.site_xmat[self._grip_site].reshape(3, 3)
        return np.concatenate([self.grip_pos, _euler_xyz(R_DOWN.T @ R), [self.finger_gap],
                               d.qpos[self._arm_qpos]]).astype(np.float32)

    def _observation(self) -> dict:
        obs = {"agent_pos": self._state(), "environment_state": self.perception.estimate.astype(np.float32)}
        if self.obs_type == "pixels_agent_pos":
            if self._renderer is None:
                self._renderer = mujoco.Renderer(self.model, self.image_size, self.image_size)
            pixels = {}
            for cam in CAMERAS:
                self._renderer.update_scene(self.data, camera=cam)
                pixels[cam] = self._renderer.render()
            if self.schedule.current is not None:
                pixels = self.schedule.apply_images(pixels, self._scene_context(), self._image_rng)
            obs["pixels"] = pixels
        return obs

    def _info(self) -> dict:
        label = self.schedule.active_label(self.elapsed_s)
        return {"is_success": self._outcome == "success", "outcome": self._outcome or "",
                "anomaly": label is not None, "anomaly_type": label or "", "task": self.task_description}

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
