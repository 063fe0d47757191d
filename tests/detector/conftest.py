import numpy as np
import pytest
from synth_data import make_synthetic_dataset


@pytest.fixture(scope="session")
def synth_video_datasets(tmp_path_factory):
    """A small nominal and a labelled anomalous dataset, video-encoded like the bowl recorder's."""
    root = tmp_path_factory.mktemp("detector_data")
    nominal = root / "nominal"
    val = root / "val"
    make_synthetic_dataset(nominal, n_episodes=4, episode_len=16, use_videos=True, seed=1, repo_id="local/nominal")
    make_synthetic_dataset(val, n_episodes=4, episode_len=16, anomalous=True, use_videos=True, seed=2, repo_id="local/val")
    return nominal, val


@pytest.fixture(scope="session")
def synth_frames():
    """Nominal frames from a few trajectories plus occluded copies of other nominal frames."""
    from synth_data import add_occluder, nominal_frame

    rng = np.random.default_rng(0)
    poses = [rng.uniform(-0.1, 0.1, 2) + t * rng.uniform(-0.005, 0.005, 2) for t in range(80)]
    bank = np.stack([nominal_frame(rng, p) for p in poses])
    test_poses = [rng.uniform(-0.1, 0.1, 2) for _ in range(12)]
    nominal = np.stack([nominal_frame(rng, p) for p in test_poses])
    occluded = np.stack([add_occluder(rng, f, 1 + i % 2, (30, 30, 50, 50)) for i, f in enumerate(nominal)])
    return bank, nominal, occluded
