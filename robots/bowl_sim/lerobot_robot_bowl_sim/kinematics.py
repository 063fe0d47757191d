"""The simulated Panda's forward kinematics from its MuJoCo model: where a joint target puts the grip
site, which is how the robot turns joint targets into the scene's end-effector weld target."""

import mujoco
import numpy as np

ARM_JOINTS = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))


class MujocoArmKinematics:
    """Kinematics of `model`'s arm on a scratch `MjData`, so the simulation's own state is never touched."""

    def __init__(self, model: mujoco.MjModel, site: str = "grip"):
        self.model = model
        self.data = mujoco.MjData(model)
        self.site = model.site(site).id
        joints = [model.joint(name).id for name in ARM_JOINTS]
        self.qpos_adr = np.array([model.jnt_qposadr[j] for j in joints])
        self.low, self.high = model.jnt_range[joints, 0].copy(), model.jnt_range[joints, 1].copy()

    def pose(self, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(grip site position (3,), its rotation matrix (3, 3)) at `joints`."""
        self.data.qpos[self.qpos_adr] = joints
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site].copy(), self.data.site_xmat[self.site].reshape(3, 3).copy()
