"""A detector artifact's files and the checks every loader runs on them before a detector is built.

A detector that loads with a NaN or infinite threshold never alarms, so the layer would let every frame
pass: the load must fail instead, before an env or a policy is built. Each check raises `ArtifactError`
(or `FileNotFoundError` for a missing file) naming the file, the field and the fix, and never writes to
the artifact.
"""

import contextlib
import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

CONFIG_FILE = "config.json"
BACKBONE_FILE = "backbone.safetensors"
BANK_FILE = "bank.safetensors"
MULTI_CAMERA_FILE = "multi_camera.json"
FORMAT_VERSION = 1
RETRAIN = "retrain the detector with safety-train-detector, or restore the file from a good copy of the artifact"
RESTORE = "copy the whole detector directory again, or retrain it with safety-train-detector"


class ArtifactError(ValueError):
    """A detector artifact's file is unreadable or holds a value a detector cannot judge frames with."""


def fail(path: Path, field: str, problem: str, fix: str = RETRAIN) -> ArtifactError:
    """The error for `field` of `path`: what is wrong, and how to fix it."""
    where = f"{path}" if not field else f"{path}, field {field!r}"
    return ArtifactError(f"{where}: {problem}; {fix}")


@contextlib.contextmanager
def naming(path: Path, fix: str = RETRAIN):
    """Any other check a constructor makes of the loaded values, raised as an `ArtifactError` naming `path`."""
    try:
        yield
    except ArtifactError:
        raise
    except (ValueError, KeyError, TypeError) as err:
        raise fail(path, "", f"{type(err).__name__}: {err}", fix) from err


def require_file(path: Path, what: str) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing ({what}): {RESTORE}")
    return path


def read_json(path: Path, what: str) -> dict:
    """A config file's JSON object; a missing, truncated or malformed file is a clear error."""
    require_file(path, what)
    try:
        cfg = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise fail(path, "", f"not valid JSON ({err.msg} at line {err.lineno}, column {err.colno}: the file is "
                             "truncated or was edited by hand)") from err
    except UnicodeDecodeError as err:
        raise fail(path, "", "not a text file") from err
    if not isinstance(cfg, dict):
        raise fail(path, "", f"holds a JSON {type(cfg).__name__}, not the object a detector config is")
    check_format(path, cfg)
    return cfg


def check_format(path: Path, cfg: dict) -> None:
    version = cfg.get("format_version")
    if version != FORMAT_VERSION:
        raise fail(path, "format_version", f"is {version!r}; this version of safety_layer reads format "
                   f"{FORMAT_VERSION}", "retrain the detector with this version's safety-train-detector")


def field(path: Path, cfg: Mapping, name: str, prefix: str = ""):
    """`cfg[name]`, or a clear error naming the missing field."""
    if name not in cfg:
        raise fail(path, prefix + name, "is missing")
    return cfg[name]


def positive_int(path: Path, cfg: Mapping, name: str, prefix: str = "") -> int:
    value = field(path, cfg, name, prefix)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise fail(path, prefix + name, f"is {value!r}, not an integer >= 1")
    return value


def score_level(path: Path, name: str, value, positive: bool) -> float:
    """A threshold or normalizer as a float: finite, and > 0 where scores are distances or ratios."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise fail(path, name, f"is {value!r}, not a number")
    value = float(value)
    if not math.isfinite(value):
        raise fail(path, name, f"is {value}: a detector with it would never (inf) or never reliably (NaN) "
                   "raise an alarm")
    if positive and value <= 0:
        raise fail(path, name, f"is {value}, but scores here are distances or ratios (>= 0), so it must be > 0")
    return value


def check_operating_points(path: Path, cfg: dict, positive: bool) -> None:
    """The threshold in use and every stored operating point (`threshold_info`'s candidates, `start` among them)."""
    score_level(path, "threshold", field(path, cfg, "threshold"), positive)
    info = field(path, cfg, "threshold_info")
    if not isinstance(info, dict):
        raise fail(path, "threshold_info", f"is {info!r}, not an object")
    if "value" in info:
        score_level(path, "threshold_info.value", info["value"], positive)
    candidates = info.get("candidates", {})
    if not isinstance(candidates, dict):
        raise fail(path, "threshold_info.candidates", f"is {candidates!r}, not an object")
    for name, candidate in candidates.items():
        if not isinstance(candidate, dict):
            raise fail(path, f"threshold_info.candidates.{name}", f"is {candidate!r}, not an object")
        score_level(path, f"threshold_info.candidates.{name}.value", field(path, candidate, "value",
                                                                         f"threshold_info.candidates.{name}."), positive)


def check_debounce(path: Path, cfg: dict) -> tuple[int, int]:
    debounce = field(path, cfg, "debounce")
    if not isinstance(debounce, dict):
        raise fail(path, "debounce", f"is {debounce!r}, not an object with n and m")
    n, m = positive_int(path, debounce, "n", "debounce."), positive_int(path, debounce, "m", "debounce.")
    if n > m:
        raise fail(path, "debounce", f"n={n} of m={m} frames can never be reached: n must be <= m")
    return n, m


def load_tensors(path: Path, what: str, framework: str = "pt") -> dict:
    """A safetensors file's tensors; missing or corrupt is a clear error."""
    from safetensors import safe_open

    require_file(path, what)
    try:
        with safe_open(str(path), framework=framework) as f:
            return {key: f.get_tensor(key) for key in f.keys()}  # noqa: SIM118 - safe_open is not a dict
    except Exception as err:  # safetensors raises its own error types for a truncated or foreign file
        raise fail(path, "", f"cannot be read as safetensors ({type(err).__name__}: {err})", RESTORE) from err


def finite_array(path: Path, name: str, value, shape: tuple[int | None, ...], non_negative: bool = False) -> None:
    """`value` (a tensor or array) has `shape` (None: any length) and holds finite numbers only."""
    array = np.asarray(value.detach().cpu().numpy() if hasattr(value, "detach") else value, dtype=np.float64)
    if array.ndim != len(shape) or any(want is not None and got != want for got, want in zip(array.shape, shape,
                                                                                              strict=True)):
        raise fail(path, name, f"has shape {array.shape}, expected {tuple('N' if s is None else s for s in shape)}")
    bad = ~np.isfinite(array)
    if bad.any():
        raise fail(path, name, f"holds {int(bad.sum())} NaN or inf value(s) (first at index "
                   f"{tuple(int(i) for i in np.argwhere(bad)[0])})")
    if non_negative and (array < 0).any():
        raise fail(path, name, "holds negative values, which a standard deviation or a distance cannot be")


def check_bank(path: Path, tensors: dict, dim: int) -> None:
    """A memory bank's features (N, dim), mean and std (dim,) and optional spacing (N,), all finite."""
    for name in ("features", "mean", "std"):
        if name not in tensors:
            raise fail(path, name, "is missing", RESTORE)
    features = tensors["features"]
    if features.ndim == 2 and features.shape[1] != dim:
        raise fail(path, "features", f"holds {features.shape[1]}-d features but {CONFIG_FILE} says {dim}: the "
                   "files come from different detectors", RESTORE)
    finite_array(path, "features", features, (None, dim))
    if features.shape[0] == 0:
        raise fail(path, "features", "is empty: a bank needs at least one nominal entry")
    finite_array(path, "mean", tensors["mean"], (dim,))
    finite_array(path, "std", tensors["std"], (dim,), non_negative=True)
    if "spacing" in tensors:
        finite_array(path, "spacing", tensors["spacing"], (features.shape[0],), non_negative=True)


def check_patch_bank(path: Path, tensors: dict, cfg_path: Path, params, dim: int) -> float:
    """A patch bank's features (N, dim), mean and std (dim,), all finite, and its config entry's unit
    (finite, > 0); returns the unit."""
    if not isinstance(params, dict):
        raise fail(cfg_path, "patch_bank", f"is {params!r}, not an object with the patch bank's unit")
    unit = score_level(cfg_path, "patch_bank.unit", field(cfg_path, params, "unit", "patch_bank."), positive=True)
    for name in ("features", "mean", "std"):
        if name not in tensors:
            raise fail(path, name, "is missing", RESTORE)
    finite_array(path, "features", tensors["features"], (None, dim))
    if tensors["features"].shape[0] == 0:
        raise fail(path, "features", "is empty: a patch bank needs at least one nominal patch")
    finite_array(path, "mean", tensors["mean"], (dim,))
    finite_array(path, "std", tensors["std"], (dim,), non_negative=True)
    return unit


def check_parameters(path: Path, state: dict) -> None:
    """Every backbone weight is finite: a NaN weight makes every score NaN."""
    for name, value in state.items():
        if value.is_floating_point() and not bool(value.isfinite().all()):
            raise fail(path, name, "holds NaN or inf weights", RESTORE)


def member_directory(path: Path, directory: Path, name: str, subdir) -> Path:
    """The directory `multi_camera.json` lists member `name` in: a relative path inside the artifact."""
    field_name = f"members.{name}"
    if not isinstance(subdir, str) or not subdir:
        raise fail(path, field_name, f"is {subdir!r}, not a member directory name")
    relative = Path(subdir)
    if relative.is_absolute() or ".." in relative.parts:
        raise fail(path, field_name, f"is {subdir!r}, which points outside the detector directory {directory}; "
                   "members are read only from inside it", RETRAIN)
    resolved = (directory / relative).resolve()
    if not resolved.is_relative_to(directory.resolve()):
        raise fail(path, field_name, f"is {subdir!r}, which resolves to {resolved}, outside the detector "
                   f"directory {directory}; members are read only from inside it", RETRAIN)
    if not (directory / relative / CONFIG_FILE).is_file():
        raise FileNotFoundError(f"{path} lists member {name!r} in {directory / relative}, which holds no detector "
                                f"(no {CONFIG_FILE}): {RESTORE}")
    return directory / relative


def check_normalizers(path: Path, normalizers, members) -> dict[str, float]:
    if not isinstance(normalizers, dict) or set(normalizers) != set(members):
        names = sorted(normalizers) if isinstance(normalizers, dict) else normalizers
        raise fail(path, "normalizers", f"are for {names!r} but the members are {sorted(members)}")
    return {name: score_level(path, f"normalizers.{name}", value, positive=True) for name, value in normalizers.items()}


def check_calibration_scores(path: Path, scores: dict, members) -> None:
    if set(scores) != set(members):
        raise fail(path, "", f"holds calibration scores of {sorted(scores)} but the members are {sorted(members)}")
    for name, value in scores.items():
        finite_array(path, name, value, (None,))
        if len(value) == 0:
            raise fail(path, name, "is empty: a ranked combination needs each member's calibration scores")
