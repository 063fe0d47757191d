import numpy as np
import pytest

from safety_layer.recovery.success_model import SuccessModel

LOW, HIGH = np.array([0.25, -0.30, 0.10]), np.array([0.70, 0.30, 0.45])


def _mixture(centres, n_per=150, sigma=0.01, seed=0):
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(c, sigma, size=(n_per, 3)) for c in centres])


@pytest.mark.parametrize("centres", [
    [[0.4, 0.0, 0.3]],
    [[0.3, -0.2, 0.2], [0.6, 0.2, 0.35]],
    [[0.3, -0.2, 0.2], [0.6, 0.2, 0.35], [0.45, 0.0, 0.15]],
])
def test_bic_picks_the_true_component_count(centres):
    model = SuccessModel.fit(_mixture(centres), max_components=6, seed=0)
    assert model.n_components == len(centres)


def test_no_sample_leaves_the_workspace_even_with_mass_outside():
    # centred on the x upper bound: about half of the raw draws fall outside
    model = SuccessModel.fit(_mixture([[0.70, 0.0, 0.3]], sigma=0.05), max_components=2)
    samples = model.sample(2000, np.random.default_rng(1), LOW, HIGH)
    assert samples.shape == (2000, 3)
    assert np.all(samples >= LOW) and np.all(samples <= HIGH)


def test_samples_stay_in_the_box_of_the_poses_it_was_fit_on():
    # One Gaussian fit to starts drawn uniformly from a box: its raw tails leave the box, its samples do not.
    starts = np.random.default_rng(0).uniform([0.30, -0.22, 0.20], [0.48, 0.22, 0.36], size=(100, 3))
    model = SuccessModel.fit(starts, max_components=1)
    unbounded = SuccessModel(model.weights, model.means, model.covariances)  # a file from before the support

    def outside(x):
        return np.any((x < starts.min(0)) | (x > starts.max(0)), axis=1)

    assert outside(unbounded.sample(2000, np.random.default_rng(1), LOW, HIGH)).mean() > 0.1
    assert not outside(model.sample(2000, np.random.default_rng(1), LOW, HIGH)).any()


def test_disjoint_workspace_raises_a_clear_error():
    model = SuccessModel.fit(_mixture([[2.0, 2.0, 2.0]]), max_components=1)
    with pytest.raises(RuntimeError, match="inside the workspace"):
        model.sample(1, np.random.default_rng(0), LOW, HIGH, max_draws_per_sample=50)


def test_json_round_trip(tmp_path):
    model = SuccessModel.fit(_mixture([[0.3, -0.2, 0.2], [0.6, 0.2, 0.35]]))
    path = model.save(tmp_path / "sm")
    assert path.name == "success_model.json" and "pickle" not in path.read_text()
    loaded = SuccessModel.load(tmp_path / "sm")
    np.testing.assert_allclose(loaded.means, model.means)
    np.testing.assert_allclose(loaded.covariances, model.covariances)
    np.testing.assert_allclose(loaded.support_low, model.support_low)
    np.testing.assert_allclose(loaded.support_high, model.support_high)
    a = model.sample(5, np.random.default_rng(3), LOW, HIGH)
    b = loaded.sample(5, np.random.default_rng(3), LOW, HIGH)
    np.testing.assert_allclose(a, b)


def test_few_poses_do_not_buy_extra_components():
    # 8 poses from one cluster: full-covariance k=2 would overfit on a degenerate likelihood
    model = SuccessModel.fit(_mixture([[0.45, 0.0, 0.3]], n_per=8), max_components=6)
    assert model.n_components == 1 and list(model.metadata["bic"]) == ["1"]
