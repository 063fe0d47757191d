"""The env contract: what safety-eval reads from an env besides its observations, in one place.

A gymnasium env that safety-eval runs (through LeRobot's `make_env`, as a 1-env vector env) reports in
the `info` dict of `reset` and of every `step`:

- `is_success` (bool, required): the task has been achieved on this step; the episode ends there and
  counts as a success.
- `anomaly` (bool, optional): ground truth that the step's frame shows an anomaly (an injected one, in
  simulation). Without it the env gives no ground truth: every step counts as nominal, so detection
  delays and false alarms are not meaningful.
- `anomaly_type` (str, optional): which anomaly is active ("" for none), for the per-type success table.
- `outcome` (str, optional): why the episode ended (the bowl env: success, wrong_bowl, table,
  fell_off_table), for the failures-by-outcome count; "" when it does not say.

A vector env holds each value in a (1,) array, and may move an ended episode's info into `final_info`;
both are read through. The task description handed to a language-conditioned policy comes from the
env's `task_description` attribute (`env.call("task_description")`); an env without one gets "".
`check_info` enforces the contract on each episode's reset and first step, with an error that names the
env type, the key and the fix (docs/decisions/0013-package-layout.md).
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class InfoKey:
    name: str
    type: type
    required: bool


IS_SUCCESS = InfoKey("is_success", bool, required=True)
ANOMALY = InfoKey("anomaly", bool, required=False)
ANOMALY_TYPE = InfoKey("anomaly_type", str, required=False)
OUTCOME = InfoKey("outcome", str, required=False)
INFO_KEYS = (IS_SUCCESS, ANOMALY, ANOMALY_TYPE, OUTCOME)


class EnvContractError(ValueError):
    """The env's info does not meet the contract above."""


def step_info(info: dict) -> dict:
    """The info of the step that just ran (a vector env may move an ended episode's into final_info)."""
    final = info.get("final_info")
    return final if isinstance(final, dict) and final else info


def _scalar(value):
    """The one env's value of a 1-env vector env's entry."""
    return value[0] if isinstance(value, np.ndarray | list | tuple) and len(value) else value


def _has_type(value, kind: type) -> bool:
    if kind is bool:
        return isinstance(value, bool | np.bool_)
    return isinstance(value, str | np.str_)


def check_info(info: dict, env_type: str, when: str) -> None:
    """Raises `EnvContractError` unless `info` (from `when`: "reset" or "step") holds every required key
    and every key it holds has the contract's type."""
    info = step_info(info)
    for key in INFO_KEYS:
        if key.name not in info:
            if key.required:
                raise EnvContractError(
                    f"env type {env_type!r}: the info dict of {when} has no {key.name!r} key, which safety-eval "
                    f"needs ({key.type.__name__}: {ENV_CONTRACT_FIX[key.name]}). Add it to the info the env "
                    f"returns from reset() and step(); the contract is in safety_layer.evaluation.env_contract")
            continue
        value = _scalar(info[key.name])
        if not _has_type(value, key.type):
            raise EnvContractError(
                f"env type {env_type!r}: info[{key.name!r}] of {when} is {value!r} ({type(value).__name__}), "
                f"expected a {key.type.__name__} ({ENV_CONTRACT_FIX[key.name]}); the contract is in "
                f"safety_layer.evaluation.env_contract")


# What each key means, as the errors state it.
ENV_CONTRACT_FIX = {
    "is_success": "whether the task has been achieved on this step",
    "anomaly": "whether the step's frame shows an anomaly, or leave the key out",
    "anomaly_type": 'the active anomaly\'s name, "" for none, or leave the key out',
    "outcome": 'why the episode ended, "" while it runs, or leave the key out',
}


def is_success(info: dict) -> bool:
    return bool(_scalar(step_info(info)[IS_SUCCESS.name]))


def anomaly_label(info: dict) -> tuple[bool | None, str]:
    """(the step's ground-truth anomaly, None where the env gives none; the anomaly's type, or "")."""
    label = info.get(ANOMALY.name)
    return (None if label is None else bool(_scalar(label))), str(_scalar(info.get(ANOMALY_TYPE.name, "")) or "")


def outcome(info: dict) -> str:
    return str(_scalar(step_info(info).get(OUTCOME.name, "")) or "")


def task_description(env) -> list[str]:
    """The 1-env vector env's task, for a language-conditioned policy; [""] for an env that has none."""
    try:
        return list(env.call("task_description"))
    except (AttributeError, NotImplementedError):
        return [""]
