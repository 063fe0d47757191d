"""AnomalyDetector: backbone + memory bank + threshold + debounce, saved and loaded as one directory.

Keeping the threshold, the bank statistics and the backbone together is the point: the paper's
code hard-coded a threshold far from the checkpoint and bank it had been calibrated on.
"""

import json
from abc import abstractmethod
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import save_file

from safety_layer.detector.artifact import (
    BACKBONE_FILE,
    BANK_FILE,
    CONFIG_FILE,
    FORMAT_VERSION,
    MULTI_CAMERA_FILE,
    RESTORE,
    check_bank,
    check_debounce,
    check_operating_points,
    check_parameters,
    check_patch_bank,
    fail,
    field,
    load_tensors,
    naming,
    positive_int,
    read_json,
)
from safety_layer.detector.backbone import (
    FEATURE_DIMS,
    FEATURE_LAYERS,
    ResNetTrunk,
    build_backbone,
    feature_dim,
)
from safety_layer.detector.backbone import feature_dim as stage_dim
from safety_layer.detector.bank import INDEX_TYPES, MemoryBank
from safety_layer.detector.debounce import NofMDebounce
from safety_layer.detector.patch_bank import PATCH_BANK_FILE, PatchBank
from safety_layer.detector.preprocess import crop_rows_cols, frames_to_tensor, validate_frames, validate_roi
from safety_layer.detector.scorer import CalibratedScorer


class _FeaturePass(torch.nn.Module):
    def __init__(self, trunk: ResNetTrunk):
        super().__init__()
        self.trunk = trunk

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.trunk.features(x)


class DetectorMember(CalibratedScorer):
    """What every member of a detector shares, whatever its scores describe: one camera, a threshold with
    the operating points stored beside it, a debounce window, and the views interface the safety layer
    calls. Subclasses set `kind` and `camera_key` and implement `score(frames)`."""

    kind: str
    camera_key: str

    @abstractmethod
    def score(self, frames: np.ndarray) -> np.ndarray:
        """Anomaly scores, float32 (B,), of uint8 (B, H, W, 3) frames: higher is more anomalous."""

    def is_anomalous(self, frames: np.ndarray) -> np.ndarray:
        """Per-frame decisions (no debounce), bool (B,)."""
        return self.score(frames) >= self.threshold

    @property
    def camera_keys(self) -> tuple[str, ...]:
        return (self.camera_key,)

    @property
    def state_keys(self) -> tuple[str, ...]:
        """Non-image observation keys `score_views` needs beside the cameras: none for a frame detector."""
        return ()

    @property
    def history_keys(self) -> tuple[str, ...]:
        """The views `observe` keeps a history of: none for a frame detector, so it need not be called."""
        return ()

    def score_views(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The safety layer's interface: {camera key: scores} for a dict of each camera's frames."""
        if self.camera_key not in views:
            raise KeyError(f"no frames of camera {self.camera_key!r} (got {sorted(views)})")
        return {self.camera_key: self.score(views[self.camera_key])}

    def reset(self) -> None:  # noqa: B027 - a no-op default that stateful members override
        """Starts a new episode. A frame detector keeps no state; a temporal one forgets its history."""

    def observe(self, views: dict[str, np.ndarray]) -> None:  # noqa: B027 - as reset
        """Takes in frames that are not scored (the safety layer's skipped frames); a no-op here."""


class AnomalyDetector(DetectorMember):
    """Scores uint8 camera frames by their distance to nominal features; anomalous iff score >= threshold."""

    # What a frame's features describe; saved with the artifact, so a loader cannot mix the kinds up.
    kind = "frame"
    # Constructor arguments of this kind beyond the common ones, saved in the config by name.
    kind_params: tuple[str, ...] = ()

    def __init__(
        self, backbone: ResNetTrunk, bank: MemoryBank, *, arch: str, camera_key: str, frame_hw: tuple[int, int],
        image_size: int, threshold: float = float("inf"), threshold_info: dict | None = None,
        debounce_n: int = 2, debounce_m: int = 3, batch_size: int = 64, device: str | torch.device = "cpu",
        roi: tuple[float, float, float, float] | None = None, extra: dict | None = None,
        patch_bank: PatchBank | None = None,
    ):
        image_dim = feature_dim(arch, backbone.feature_layer)
        if patch_bank is not None and patch_bank.dim != image_dim:
            raise ValueError(f"patch bank dim {patch_bank.dim} does not match {arch} {backbone.feature_layer}'s "
                             f"{image_dim} channels")
        state_dim = self._conditioning_dim({name: getattr(self, name) for name in self.kind_params})
        if image_dim + state_dim != bank.dim:
            raise ValueError(f"bank feature dim {bank.dim} does not match {arch} {backbone.feature_layer}'s "
                             f"{image_dim}" + (f" + {state_dim} state dims" if state_dim else ""))
        NofMDebounce(debounce_n, debounce_m)  # validates n, m
        self.device = torch.device(device)
        self.backbone = backbone.to(self.device).eval()
        self.bank = bank
        self.arch, self.camera_key = arch, camera_key
        self.frame_hw, self.image_size = tuple(frame_hw), image_size
        # The part of the frame that is looked at (top, left, bottom, right fractions); None = all of it.
        self.roi = validate_roi(roi)
        self.threshold = float(threshold)
        self.threshold_info = threshold_info or {}
        self.debounce_n, self.debounce_m = debounce_n, debounce_m
        self.batch_size = batch_size
        self.extra = extra or {}
        self.patch_bank = patch_bank
        self._traced: dict[tuple, torch.jit.ScriptModule] = {}
        # Trace now, so that the first frame at run time is not the one that pays for it.
        self._feature_pass(self._to_tensor(np.zeros((1, *self.frame_hw, 3), np.uint8)))

    @property
    def feature_dim(self) -> int:
        return self.bank.dim

    def __getstate__(self) -> dict:
        """Pickled without its traces (a cache TorchScript cannot pickle), e.g. from a training worker."""
        return {**self.__dict__, "_traced": {}}

    def _feature_pass(self, x: torch.Tensor) -> torch.Tensor:
        """The trunk's feature pass, run as a TorchScript trace of it. A trace executes without holding
        Python's GIL, so scoring on the safety layer's worker thread no longer stalls a policy whose step
        is many small ops on the other (octo's diffusion loop ran 1.7x slower beside eager scoring, 1.0x
        beside the trace; docs/decisions/0005-detector-worker-process.md). It shares the trunk's parameters
        and gives bit-identical features."""
        key = (tuple(x.shape[1:]), x.device)
        if key not in self._traced:
            with torch.inference_mode(False), torch.no_grad():
                self._traced[key] = torch.jit.trace(_FeaturePass(self.backbone), x.clone())
        with torch.no_grad():
            return self._traced[key](x)

    def _to_tensor(self, frames: np.ndarray) -> torch.Tensor:
        return frames_to_tensor(frames, self.image_size, self.device, self.roi)

    @torch.inference_mode()
    def features(self, frames: np.ndarray) -> torch.Tensor:
        """Raw (un-normalised) backbone features of uint8 (B, H, W, 3) frames: (B, feature_dim), on CPU."""
        frames = validate_frames(frames, self.frame_hw)
        out = [self._feature_pass(self._to_tensor(frames[i : i + self.batch_size])).cpu()
               for i in range(0, len(frames), self.batch_size)]
        return torch.cat(out)

    def score(self, frames: np.ndarray) -> np.ndarray:
        """Anomaly scores, float32 (B,): distance to the nearest nominal features in z-scored space."""
        return self.bank.score(self.features(frames)).numpy().astype(np.float32)

    @torch.inference_mode()
    def anomaly_map(self, frames: np.ndarray) -> np.ndarray:
        """Per-pixel anomaly, float32 (B, H, W) over the whole frame, of uint8 (B, H, W, 3) frames: each
        patch's distance to the nearest nominal patches (`PatchBank`, in its unit), upsampled bilinearly
        over the region of interest; 0 outside it. Eager and apart from `score`, which it leaves as it is:
        only alarmed frames are mapped (docs/decisions/0027-anomaly-maps.md)."""
        if self.patch_bank is None:
            raise ValueError(f"the {self.camera_key} member has no patch bank (trained before anomaly maps, or "
                             "with --patch_bank.enabled=false): retrain it to map anomalies")
        frames = validate_frames(frames, self.frame_hw)
        rows, cols = crop_rows_cols(self.frame_hw, self.roi)
        patches = self.patch_bank.distances(self.feature_maps(frames))
        out = np.zeros(frames.shape[:3], np.float32)
        out[:, rows, cols] = F.interpolate(patches[:, None], size=(rows.stop - rows.start, cols.stop - cols.start),
                                           mode="bilinear", align_corners=False)[:, 0].numpy()
        return out

    @torch.inference_mode()
    def feature_maps(self, frames: np.ndarray) -> torch.Tensor:
        """The trunk's spatial features before pooling of uint8 (B, H, W, 3) frames: (B, C, h, w), on CPU."""
        frames = validate_frames(frames, self.frame_hw)
        return torch.cat([self.backbone.feature_map(self._to_tensor(frames[i : i + self.batch_size])).cpu()
                          for i in range(0, len(frames), self.batch_size)])

    def anomaly_maps(self, views: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """{camera key: `anomaly_map`} of this member's camera; empty without a patch bank."""
        if self.patch_bank is None:
            return {}
        if self.camera_key not in views:
            raise KeyError(f"no frames of camera {self.camera_key!r} (got {sorted(views)})")
        return {self.camera_key: self.anomaly_map(views[self.camera_key])}

    def config_dict(self) -> dict:
        return {
            "format_version": FORMAT_VERSION,
            "kind": self.kind,
            **{name: getattr(self, name) for name in self.kind_params},
            "arch": self.arch,
            "feature_layer": self.backbone.feature_layer,
            "camera_key": self.camera_key,
            "frame_hw": list(self.frame_hw),
            "image_size": self.image_size,
            "roi": None if self.roi is None else list(self.roi),
            "feature_dim": self.feature_dim,
            "threshold": self.threshold,
            "threshold_info": self.threshold_info,
            "debounce": {"n": self.debounce_n, "m": self.debounce_m},
            "bank": self.bank.params(),
            **({} if self.patch_bank is None else {"patch_bank": self.patch_bank.params()}),
            **self.extra,
        }

    def save_pretrained(self, directory: str | Path) -> Path:
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().cpu().contiguous() for k, v in self.backbone.state_dict().items()}
        save_file(state, str(directory / BACKBONE_FILE))
        save_file({k: v.cpu().contiguous() for k, v in self.bank.tensors().items()}, str(directory / BANK_FILE))
        if self.patch_bank is not None:
            save_file({k: v.contiguous() for k, v in self.patch_bank.tensors().items()},
                      str(directory / PATCH_BANK_FILE))
        (directory / CONFIG_FILE).write_text(json.dumps(self.config_dict(), indent=2, default=float))
        return directory

    @classmethod
    def _conditioning_dim(cls, kind_params: dict) -> int:
        """Bank dimensions beyond the image features, for this kind's parameters (a state-conditioned
        temporal member's)."""
        return 0

    @classmethod
    def _checked_config(cls, path: Path, cfg: dict, kind_params: dict, as_member: bool) -> int:
        """Checks the config's fields (`artifact`); returns the bank's feature dimension they imply."""
        arch, layer = field(path, cfg, "arch"), cfg.get("feature_layer", "layer4")
        if arch not in FEATURE_DIMS:
            raise fail(path, "arch", f"is {arch!r}; known backbones: {sorted(FEATURE_DIMS)}")
        if layer not in FEATURE_LAYERS:
            raise fail(path, "feature_layer", f"is {layer!r}; choose one of {FEATURE_LAYERS}")
        frame_hw = field(path, cfg, "frame_hw")
        if not (isinstance(frame_hw, list) and len(frame_hw) == 2):
            raise fail(path, "frame_hw", f"is {frame_hw!r}, not [height, width]")
        for i, name in enumerate(("height", "width")):
            positive_int(path, {name: frame_hw[i]}, name, "frame_hw.")
        positive_int(path, cfg, "image_size")
        if not isinstance(field(path, cfg, "camera_key"), str):
            raise fail(path, "camera_key", f"is {cfg['camera_key']!r}, not an observation key")
        if not as_member:
            check_operating_points(path, cfg, positive=True)
        check_debounce(path, cfg)
        bank = field(path, cfg, "bank")
        if not isinstance(bank, dict) or bank.get("index") not in INDEX_TYPES:
            raise fail(path, "bank.index", f"is {bank.get('index') if isinstance(bank, dict) else bank!r}; "
                       f"choose one of {INDEX_TYPES}")
        positive_int(path, bank, "k", "bank.")
        dim = positive_int(path, cfg, "feature_dim")
        image_dim, state_dim = feature_dim(arch, layer), cls._conditioning_dim(kind_params)
        if image_dim + state_dim != dim:
            raise fail(path, "feature_dim", f"bank feature dim {dim} does not match {arch} {layer}'s {image_dim}"
                       + (f" + {state_dim} state dims" if state_dim else ""))
        return dim

    @classmethod
    def from_pretrained(
        cls, directory: str | Path, *, camera_key: str | None = None, frame_hw: tuple[int, int] | None = None,
        feature_dim: int | None = None, device: str | torch.device = "cpu", as_member: bool = False,
    ) -> "AnomalyDetector":
        """Loads a saved detector, its files checked first (`artifact`, which names the file and field at
        fault); the optional expectations fail loudly if the artifact does not match. `as_member`: loaded
        into a `MultiCameraDetector`, whose own threshold decides, so this one's is not checked."""
        directory = Path(directory)
        config_path = directory / CONFIG_FILE
        if not config_path.is_file():
            if (directory / MULTI_CAMERA_FILE).is_file():
                raise ValueError(f"{directory} holds a multi-camera detector: load it with "
                                 "safety_layer.detector.load_detector(path) or MultiCameraDetector.from_pretrained")
            raise FileNotFoundError(f"{directory} is not a detector directory (no {CONFIG_FILE})")
        cfg = read_json(config_path, "the detector's config")
        kind = cfg.get("kind", "frame")  # artifacts from before temporal detectors hold frame detectors
        if kind != cls.kind:
            raise ValueError(f"{directory} holds a {kind!r} detector, not a {cls.kind!r} one: load it with "
                             "safety_layer.detector.load_detector(path)")
        if camera_key is not None and camera_key != cfg.get("camera_key"):
            raise ValueError(f"detector {directory} was trained on camera {cfg.get('camera_key')!r}, not {camera_key!r}")
        if frame_hw is not None and tuple(frame_hw) != tuple(cfg.get("frame_hw", ())):
            raise ValueError(f"detector {directory} expects {tuple(cfg.get('frame_hw', ()))} frames, not {tuple(frame_hw)}")
        if feature_dim is not None and feature_dim != cfg.get("feature_dim"):
            raise ValueError(f"detector {directory} has feature dim {cfg.get('feature_dim')}, not {feature_dim}")
        bank_path, backbone_path = directory / BANK_FILE, directory / BACKBONE_FILE
        bank_tensors = load_tensors(bank_path, "the memory bank")
        check_bank(bank_path, bank_tensors, positive_int(config_path, cfg, "feature_dim"))
        kind_params = {k: cfg[k] for k in cls.kind_params if k in cfg}  # older artifacts: the defaults
        cls._checked_config(config_path, cfg, kind_params, as_member)
        patch_bank = None
        if "patch_bank" in cfg:  # detectors trained before anomaly maps have none
            patch_path = directory / PATCH_BANK_FILE
            patch_tensors = load_tensors(patch_path, "the patch bank of the anomaly maps")
            unit = check_patch_bank(patch_path, patch_tensors, config_path, cfg["patch_bank"],
                                    stage_dim(cfg["arch"], cfg.get("feature_layer", "layer4")))
            patch_bank = PatchBank(patch_tensors["features"], patch_tensors["mean"], patch_tensors["std"], unit)
        # Artifacts from before feature layers were selectable used the final stage.
        backbone = build_backbone(cfg["arch"], init="random", feature_layer=cfg.get("feature_layer", "layer4"))
        state = load_tensors(backbone_path, "the backbone's weights")
        check_parameters(backbone_path, state)
        try:
            missing, unexpected = backbone.load_state_dict(state, strict=False)
        except RuntimeError as err:  # shape mismatches
            raise fail(backbone_path, "", f"does not fit a {cfg['arch']} backbone ({err})", RESTORE) from err
        if missing or unexpected:
            raise fail(backbone_path, "", f"does not fit a {cfg['arch']} backbone: missing {missing[:3]}, "
                       f"unexpected {unexpected[:3]}", RESTORE)
        bank_params = cfg["bank"]
        # `release`: an older artifact's release check, removed (docs/decisions/0011-removed-options.md); it
        # and its release_bank.safetensors are ignored.
        known = {"format_version", "kind", "arch", "feature_layer", "camera_key", "frame_hw", "image_size", "roi",
                 "feature_dim", "threshold", "threshold_info", "debounce", "bank", "release", "patch_bank",
                 *kind_params}
        with naming(config_path):
            bank = MemoryBank(
                bank_tensors["features"], bank_tensors["mean"], bank_tensors["std"], index_type=bank_params["index"],
                k=bank_params["k"], ivf_nlist=bank_params.get("ivf_nlist"), ivf_nprobe=bank_params.get("ivf_nprobe", 8),
                hnsw_m=bank_params.get("hnsw_m", 32), sparse_scaling=bank_params.get("sparse_scaling", False),
                spacing=bank_tensors.get("spacing"),
            )
            return cls(
                backbone, bank, arch=cfg["arch"], camera_key=cfg["camera_key"], frame_hw=tuple(cfg["frame_hw"]),
                image_size=cfg["image_size"], threshold=cfg["threshold"], threshold_info=cfg["threshold_info"],
                debounce_n=cfg["debounce"]["n"], debounce_m=cfg["debounce"]["m"], device=device, roi=cfg.get("roi"),
                extra={k: v for k, v in cfg.items() if k not in known}, patch_bank=patch_bank, **kind_params,
            )
