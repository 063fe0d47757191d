import copy

import numpy as np
import pytest
import torch
import torchvision
from PIL import Image
from safetensors.torch import save_file

from safety_layer.detector.backbone import build_backbone
from safety_layer.detector.dino import DinoConfig, make_transform, train_dino


def test_imagenet_init_fails_loudly_without_weights(monkeypatch):
    def offline(*args, **kwargs):
        raise OSError("network is unreachable")

    monkeypatch.setattr(torchvision.models.WeightsEnum, "get_state_dict", offline)
    with pytest.raises(RuntimeError, match="could not load ImageNet weights.*backbone.init=random"):
        build_backbone("resnet18", "imagenet")


def test_weights_file_init_round_trips(tmp_path):
    torch.manual_seed(0)
    source = build_backbone("resnet18", "random").eval()
    # The trunk keeps its convolutions channels_last; safetensors stores dense tensors.
    save_file({k: v.contiguous() for k, v in source.state_dict().items()}, str(tmp_path / "trunk.safetensors"))
    loaded = build_backbone("resnet18", "file", str(tmp_path / "trunk.safetensors")).eval()
    x = torch.randn(2, 3, 64, 64)
    torch.testing.assert_close(loaded(x), source(x))
    with pytest.raises(ValueError, match="does not fit"):
        save_file({"conv1.weight": torch.zeros(1)}, str(tmp_path / "bad.safetensors"))
        build_backbone("resnet18", "file", str(tmp_path / "bad.safetensors"))
    with pytest.raises(ValueError, match="unknown backbone arch"):
        build_backbone("vgg11")


def tiny_backbone() -> torch.nn.Module:
    return torch.nn.Sequential(
        torch.nn.Conv2d(3, 16, 3, stride=2), torch.nn.BatchNorm2d(16), torch.nn.ReLU(),
        torch.nn.Conv2d(16, 32, 3, stride=2), torch.nn.ReLU(), torch.nn.AdaptiveAvgPool2d(1), torch.nn.Flatten(),
    )


def run_tiny_dino(backbone, feature_dim, frames, image_size, epochs, lr=1e-3):
    cfg = DinoConfig(epochs=epochs, batch_size=16, n_local_views=2, output_dim=256, head_hidden_dim=64,
                     bottleneck_dim=32, warmup_teacher_temp=0.04, teacher_temp=0.06, warmup_teacher_temp_epochs=2,
                     lr=lr)
    torch.manual_seed(0)
    return train_dino(backbone, feature_dim, frames, image_size, cfg, torch.device("cpu"), progress=False)


def assert_training_lowers_loss(make_backbone, feature_dim, frames, image_size, epochs):
    """Compares against the same run with a frozen student (lr = 0): same seed, views and schedules.

    The raw DINO loss can rise early on while the centre absorbs the teacher's mean (the teacher's
    entropy grows towards log K), so "lower than at the start" is not what learning means here.
    """
    torch.manual_seed(0)
    backbone = make_backbone()
    before = next(backbone.parameters()).detach().clone()
    trained = run_tiny_dino(backbone, feature_dim, frames, image_size, epochs)["epoch_losses"]
    torch.manual_seed(0)
    frozen = run_tiny_dino(make_backbone(), feature_dim, frames, image_size, epochs, lr=0.0)["epoch_losses"]
    assert len(trained) == epochs and np.isfinite(trained).all()
    assert trained[-1] < frozen[-1] - 0.3, (trained, frozen)
    assert not torch.equal(next(backbone.parameters()), before)
    assert not backbone.training  # handed back in eval mode, ready for feature extraction


def test_tiny_dino_run_lowers_its_loss(synth_frames):
    assert_training_lowers_loss(tiny_backbone, 32, synth_frames[0][:48], 32, epochs=3)


@pytest.mark.slow
def test_dino_on_resnet18_lowers_its_loss(synth_frames):
    assert_training_lowers_loss(lambda: build_backbone("resnet18", "random"), 512, synth_frames[0][:64], 64, 4)


def test_dino_refuses_a_warmup_that_does_nothing():
    cfg = DinoConfig(warmup_teacher_temp=0.04, teacher_temp=0.04, warmup_teacher_temp_epochs=10)
    with pytest.raises(ValueError, match="warm-up would do nothing"):
        train_dino(build_backbone(), 512, np.zeros((4, 32, 32, 3), np.uint8), 32, cfg, torch.device("cpu"))


def test_dino_runs_through_accelerate(synth_frames):
    cfg = DinoConfig(epochs=1, batch_size=8, n_local_views=1, output_dim=64, head_hidden_dim=32, bottleneck_dim=16,
                     use_accelerate=True)
    history = train_dino(tiny_backbone(), 32, synth_frames[0][:16], 32, cfg, torch.device("cpu"), progress=False)
    assert history["steps"] == 2 and np.isfinite(history["epoch_losses"]).all()


def test_dino_with_the_same_seed_trains_the_same_backbone_whatever_the_global_rngs(synth_frames):
    import random

    start = tiny_backbone()
    weights = []
    for global_seed in (1, 2):  # lightly's blur and solarization draw from the global NumPy RNG
        np.random.seed(global_seed)
        random.seed(global_seed)
        backbone = copy.deepcopy(start)
        run_tiny_dino(backbone, 32, synth_frames[0][:32], 32, epochs=1)
        weights.append(torch.cat([p.detach().flatten() for p in backbone.parameters()]))
    assert not torch.equal(weights[0], torch.cat([p.detach().flatten() for p in start.parameters()]))
    assert torch.equal(weights[0], weights[1])


def _global_views(cfg: DinoConfig, image: np.ndarray, seeds=range(12)) -> list[torch.Tensor]:
    transform, views = make_transform(cfg, image.shape[0]), []
    for seed in seeds:
        torch.manual_seed(seed)
        np.random.seed(seed)
        views.append(transform(Image.fromarray(image))[0])
    return views


def test_dino_augmentations_that_imitate_anomalies_can_be_turned_off():
    """Blur off: the same crops come out no smoother; colour jitter, grey and solarization off: a uniform
    image keeps its colour. The defaults (lightly's) do change both."""
    plain = dict(cj_prob=0.0, random_gray_scale=0.0, solarization_prob=0.0, n_local_views=0)
    texture = np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8)

    def roughness(view: torch.Tensor) -> float:
        return float((view[:, 1:] - view[:, :-1]).abs().mean())

    sharp = [roughness(v) for v in _global_views(DinoConfig(gaussian_blur=(0.0, 0.0, 0.0), **plain), texture)]
    blurred = [roughness(v) for v in _global_views(DinoConfig(gaussian_blur=(1.0, 0.0, 0.0), **plain), texture)]
    assert all(b <= s + 1e-6 for b, s in zip(blurred, sharp, strict=True))
    assert sum(b < 0.8 * s for b, s in zip(blurred, sharp, strict=True)) >= 6

    uniform = np.full((64, 64, 3), (200, 60, 30), np.uint8)
    kept = _global_views(DinoConfig(gaussian_blur=(0.0, 0.0, 0.0), **plain), uniform)
    assert all(torch.allclose(v, kept[0], atol=1e-4) and float(v.std(dim=(1, 2)).max()) < 1e-4 for v in kept)
    jittered = _global_views(DinoConfig(n_local_views=0), uniform)
    assert any(not torch.allclose(v[:, 0, 0], kept[0][:, 0, 0], atol=1e-2) for v in jittered)
