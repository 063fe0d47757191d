"""Fixtures for the eval/ benchmarks' smoke tests: tiny artifacts built with the other test packages'
kits (a tiny octo checkpoint, a random-init detector, a success model), and eval/ on the import path."""

import sys
from pathlib import Path

import numpy as np
import pytest
from eval_kit import EVAL, NEVER_ALARMS

TESTS = Path(__file__).resolve().parents[1]
for folder in (EVAL, TESTS / "detector", TESTS / "policy"):
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))


@pytest.fixture(scope="session")
def octo_checkpoint(tmp_path_factory) -> Path:
    """A tiny octo policy with its processors, saved as lerobot-train saves `pretrained_model`."""
    pytest.importorskip("lerobot_policy_octo")
    import torch
    from lerobot_policy_octo import OctoPolicy, make_octo_pre_post_processors
    from octo_fixtures import bowl_stats, make_config

    torch.manual_seed(0)
    directory = tmp_path_factory.mktemp("octo") / "pretrained_model"
    config = make_config()
    policy = OctoPolicy(config).eval()
    preprocessor, postprocessor = make_octo_pre_post_processors(config, bowl_stats())
    for part in (policy, preprocessor, postprocessor):
        part.save_pretrained(directory)
    return directory


@pytest.fixture(scope="session")
def detector_dir(tmp_path_factory) -> Path:
    """A random-init wrist detector whose bank holds synthetic frames, at a threshold it never reaches."""
    from detector_kit import make_detector
    from synth_data import nominal_frame

    rng = np.random.default_rng(0)
    bank = np.stack([nominal_frame(rng, rng.uniform(-0.1, 0.1, 2)) for _ in range(8)])
    directory = tmp_path_factory.mktemp("detector") / "det"
    make_detector(bank, image_size=32, threshold=NEVER_ALARMS, feature_layer="layer2").save_pretrained(directory)
    return directory


@pytest.fixture(scope="session")
def success_model_path(tmp_path_factory) -> Path:
    """A success model of start poses around the bowl scene's home pose."""
    from safety_layer.recovery.success_model import SuccessModel

    rng = np.random.default_rng(0)
    model = SuccessModel.fit(rng.normal([0.45, 0.0, 0.3], 0.01, size=(30, 3)), max_components=1)
    return model.save(tmp_path_factory.mktemp("success_model"))
