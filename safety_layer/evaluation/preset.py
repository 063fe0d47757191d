"""The layer preset a run uses: a YAML file given by path or name, else the shipped one for its env and
policy (`safety_layer/configs/safety/<env>_<policy>.yaml` over `<env>.yaml`), with any overrides."""

from collections.abc import Sequence
from pathlib import Path

import draccus
from draccus.utils import DecodingError, ParsingError

from safety_layer import configs
from safety_layer.layer_config import SafetyLayerConfig


def preset_path(env_type: str, preset: str | Path | None = None, policy_type: str | None = None) -> Path:
    """The preset's file: `preset` (a path, or the name of a shipped preset), else the shipped preset for
    this policy on this env, else the one for the env; a clear error naming the shipped ones otherwise."""
    if preset is not None:
        return configs.resolve_preset_path("safety", preset)
    names = ([f"{env_type}_{policy_type}"] if policy_type else []) + [env_type]
    for name in names:
        found = configs.find_preset("safety", name)
        if found is not None:
            return found
    raise FileNotFoundError(f"no safety-layer preset for env type {env_type!r}: none of {names} is shipped "
                            f"(the shipped ones are {configs.available('safety')}); pass --layer.preset=PATH "
                            f"to a YAML file with the fields of safety_layer.layer_config.SafetyLayerConfig")


def resolve_preset(env_type: str, preset: str | Path | None = None, policy_type: str | None = None,
                   overrides: Sequence[str] = ()) -> SafetyLayerConfig:
    """The layer config from `preset_path(...)`, with `overrides` (draccus arguments such as
    `--detection_stride=2` or `--recovery.er1_hold_s=2.5`) applied on top; draccus names a bad field."""
    path = preset_path(env_type, preset, policy_type)
    try:
        return draccus.parse(SafetyLayerConfig, config_path=path, args=list(overrides))
    except DecodingError as error:  # a value of the wrong type; the message names the field
        raise ValueError(f"safety-layer preset {path} with overrides {list(overrides)}: {error}") from error
    except ParsingError as error:  # values the config refuses (its __post_init__ says why)
        reason = error.__cause__ or error
        raise ValueError(f"safety-layer preset {path} with overrides {list(overrides)}: {reason}") from error
