"""eval/door.sh: the door task's one command. Its dry run trains PPO, builds every artifact from that
checkpoint's own rollouts, and benchmarks the split it is told to on the door-v1 protocol."""

import os
import shlex
import subprocess

from eval_kit import EVAL

SCRIPT = EVAL / "door.sh"


def test_door_sh_is_valid_bash():
    subprocess.run(["bash", "-n", str(SCRIPT)], check=True)


def test_the_dry_run_builds_from_the_ppo_checkpoint_and_benchmarks_the_chosen_split(tmp_path):
    out = tmp_path / "door"
    env = {**os.environ, "DRY_RUN": "1", "OUT": str(out), "SPLIT": "test"}
    text = subprocess.run(["bash", str(SCRIPT)], env=env, capture_output=True, text=True, check=True).stdout
    commands = [shlex.split(line) for line in text.splitlines()]
    train = next(c for c in commands if "lerobot_policy_ppo.train" in c)
    assert "--config_path=safety_layer/configs/policy/ppo-door.yaml" in train
    ckpt = f"--policy.path={out / 'ppo/checkpoints/best/pretrained_model'}"
    records = {next(a for a in c if a.startswith("--repo_id=")): c for c in commands if "door-record" in c}
    assert sorted(records) == ["--repo_id=local/door_ppo_nominal", "--repo_id=local/door_ppo_paper_test",
                               "--repo_id=local/door_ppo_paper_val"]
    assert all(ckpt in c for c in records.values())
    seeds = {next(a for a in c if a.startswith("--seed=")) for c in records.values()}
    assert len(seeds) == 3  # three disjoint seed sets
    detector = next(c for c in commands if "safety-train-detector" in c)
    assert f"--dataset.root={out / 'datasets/door_ppo_nominal'}" in detector
    assert f"--test.root={out / 'datasets/door_ppo_paper_test'}" in detector
    bench = next(c for c in commands if "safety-bench" in c)
    assert "--protocol=door-v1" in bench and "--split=test" in bench and ckpt in bench
    assert f"--detector.path={out / 'detector'}" in bench and f"--success_model.path={out / 'success_model'}" in bench
