"""Joint-space demonstrations for the simulated robot, from a bowl dataset (`bowl-record`):

    python -m lerobot_robot_bowl_sim.joint_demos --src=datasets/bowl_expert --dst=datasets/bowl_sim_joint

Each frame keeps its images, task and `next.success`; its state becomes this robot's observation (the
7 measured joints, the gripper in command units) and its action the joints measured at the next frame
with the frame's gripper command, which is what `send_action` takes. The episode's last frame repeats its
own joints. The result is a LeRobot v3 dataset at the source's fps (run the robot at --robot.fps=FPS)."""

import argparse
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot_env_bowl.constants import CAMERAS, SUCCESS_KEY

from lerobot_robot_bowl_sim.bowl_sim import GAP_INDEX, GRIPPER_OPEN_FROM, JOINTS, MOTOR_KEYS, gripper_position


def features(source: LeRobotDataset) -> dict:
    names = list(MOTOR_KEYS)
    out = {f"observation.images.{cam}": dict(source.meta.features[f"observation.images.{cam}"]) for cam in CAMERAS}
    out |= {"observation.state": {"dtype": "float32", "shape": (len(names),), "names": names},
            "action": {"dtype": "float32", "shape": (len(names),), "names": names},
            SUCCESS_KEY: {"dtype": "bool", "shape": (1,), "names": None}}
    return out


def convert(src: Path, dst: Path, repo_id: str = "local/bowl_sim_joint") -> LeRobotDataset:
    source = LeRobotDataset("local/source", root=src)
    target = LeRobotDataset.create(repo_id, fps=source.fps, features=features(source), root=dst,
                                   robot_type="bowl_sim", use_videos=True)
    episodes = np.asarray(source.hf_dataset.with_format("numpy")["episode_index"]).reshape(-1)
    for episode in np.unique(episodes):
        rows = np.flatnonzero(episodes == episode)
        items = [source[int(i)] for i in rows]
        states = np.stack([item["observation.state"].numpy() for item in items])
        joints = states[:, JOINTS]
        next_joints = np.concatenate([joints[1:], joints[-1:]])
        for item, state, target_joints in zip(items, states, next_joints, strict=True):
            command = 1.0 if float(item["action"][-1]) >= GRIPPER_OPEN_FROM else 0.0
            frame = {f"observation.images.{cam}": (item[f"observation.images.{cam}"].permute(1, 2, 0).numpy() * 255)
                     .round().astype(np.uint8) for cam in CAMERAS}
            frame |= {"observation.state": np.append(state[JOINTS], gripper_position(state[GAP_INDEX])).astype(np.float32),
                      "action": np.append(target_joints, command).astype(np.float32),
                      SUCCESS_KEY: np.asarray(item[SUCCESS_KEY]).reshape(1).astype(bool), "task": item["task"]}
            target.add_frame(frame)
        target.save_episode()
    target.finalize()
    return target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--src", type=Path, required=True, help="a bowl dataset's root (bowl-record --root)")
    parser.add_argument("--dst", type=Path, required=True, help="a new directory for the joint-space dataset")
    parser.add_argument("--repo_id", default="local/bowl_sim_joint")
    args = parser.parse_args()
    if args.dst.exists():
        parser.error(f"--dst={args.dst} exists; give a new directory")
    dataset = convert(args.src, args.dst, args.repo_id)
    print(f"{dataset.num_episodes} episodes, {dataset.num_frames} frames -> {args.dst}")


if __name__ == "__main__":
    main()
